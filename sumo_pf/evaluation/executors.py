"""Where the benchmark's work units run: this process, a pool of worker processes, or a
Dask cluster, with the same results in unit order whichever ran them.

Why a module of its own: keeping worker processes from outliving the benchmark (killed
with their parent, cancelled on Ctrl-C or a failed unit) is process plumbing, apart from
what a unit computes (:mod:`sumo_pf.evaluation.benchmark`).
"""
from __future__ import annotations

import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from typing import Any, Callable, Sequence

from sumo_pf.errors import InputError


def execute(units: Sequence[Any], fn: Callable[[Any], dict[str, Any]], workers: int = 1,
            dask: str | None = None, progress: bool = True) -> list[dict[str, Any]]:
    """``fn`` on every unit, locally (``workers`` processes; 1 = this process) or on Dask.

    Results come back in unit order whatever finished first, so the output is identical
    for any executor.
    """
    bar = _bar(len(units), progress)
    results: list[dict[str, Any] | None] = [None] * len(units)
    try:
        if dask:
            results = _execute_dask(units, dask, bar, fn)
        elif workers <= 1:
            for i, u in enumerate(units):
                results[i] = fn(u)
                bar.update(1) if bar else None
        else:
            ctx = get_context("spawn")  # libsumo must never be inherited across a fork
            pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                       initializer=_worker_init, initargs=(os.getpid(),))
            try:
                futs = {pool.submit(fn, u): i for i, u in enumerate(units)}
                for f in as_completed(futs):
                    results[futs[f]] = f.result()
                    bar.update(1) if bar else None
            except BaseException:  # Ctrl-C, SIGTERM, a failed unit: no worker outlives us
                _kill_workers(pool)
                raise
            pool.shutdown()
    finally:
        if bar:
            bar.close()
    return [r for r in results if r is not None]


def _worker_init(parent: int) -> None:
    """A worker dies with the bench process: on Linux the kernel sends it SIGKILL when the
    parent dies (PR_SET_PDEATHSIG); everywhere a watchdog thread exits when the parent is
    gone (the worker is re-parented), so killing bench never leaves orphans."""
    import threading

    os.environ["OMP_NUM_THREADS"] = "1"
    try:
        import ctypes
        import signal

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(0.5)
    os._exit(1)


def _kill_workers(pool: ProcessPoolExecutor) -> None:
    """Stop ``pool`` now: cancel what has not started and kill the running workers (a
    libsumo step cannot be interrupted any other way). Killed BEFORE the pool is shut
    down: shutting down closes the pipes, and a worker still starting (spawn_main reading
    its pickled preparation data) then printed "EOFError: Ran out of input" with a
    traceback (the fuzz corpus's bench SIGTERM at 4 s)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for proc in procs:
        if proc.is_alive():
            proc.kill()
    for proc in procs:
        proc.join(timeout=5)
    pool.shutdown(wait=False, cancel_futures=True)


def _execute_dask(units: Sequence[Any], address: Any, bar: Any, fn: Callable) -> list[dict[str, Any]]:
    try:
        from distributed import Client, as_completed as dask_completed
    except ImportError:
        raise InputError("--dask needs the 'distributed' package: pip install 'sumo-pf[dask]'") from None
    own = isinstance(address, str)
    try:
        client = Client(address, timeout="20s") if own else address
    except (OSError, TimeoutError) as exc:
        raise InputError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    try:
        futs = client.map(fn, list(units), pure=False)
        index = {f.key: i for i, f in enumerate(futs)}
        results: list[Any] = [None] * len(units)
        for f in dask_completed(futs):
            results[index[f.key]] = f.result()
            bar.update(1) if bar else None
        return results
    finally:
        if own:
            client.close()


def _bar(total: int, progress: bool):
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc="scenarios", unit="scn", leave=False)
