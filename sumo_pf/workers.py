"""Worker processes that neither outlive nor outwait their parent: the one process pool of
``estimate --workers`` (forked filter blocks), ``bench --workers`` and the folder form of
``estimate`` (spawned units), and the calibration table's chunks.

Why one mechanism: a worker is usually inside a numba kernel or a libsumo step, which no
signal interrupts, and ``ProcessPoolExecutor``'s own shutdown WAITS for the running calls.
So on Ctrl-C / SIGTERM (the parent's :class:`KeyboardInterrupt` / ``Terminated``) or a
failed item the parent kills its workers (SIGKILL) before it lets the exception go on:
the command then exits at once with its one line (130 / 143) and its atomic outputs
uncommitted, instead of after the workers' current items (~3 s for an estimate block).
A worker ignores SIGINT, SIGTERM and SIGHUP (a terminal's Ctrl-C reaches the whole process
group: a worker must neither print a traceback nor break the pool before the parent has
seen the signal) and dies with its parent (PR_SET_PDEATHSIG on Linux, a watchdog thread
everywhere), so a SIGKILLed parent leaves no orphan either.
"""
from __future__ import annotations

import os
import signal
import threading
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from typing import Any, Callable, Sequence

#: the signals a worker leaves to its parent
PARENT_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))


def map_processes(fn: Callable[[Any], Any], items: Sequence[Any], workers: int,
                  method: str = "spawn", initializer: Callable[..., None] | None = None,
                  initargs: tuple = (), on_result: Callable[[int], None] | None = None
                  ) -> list[Any]:
    """``[fn(x) for x in items]`` in ``workers`` processes started by ``method`` ("spawn":
    nothing inherited, e.g. libsumo; "fork": the caller's state inherited, not pickled),
    in item order whichever finished first. ``initializer(*initargs)`` runs once in each
    worker; ``on_result(i)`` in the parent as item ``i`` completes (a progress bar).
    Any exception, interrupts included, kills the workers first (module docstring)."""
    results: list[Any] = [None] * len(items)
    pool = ProcessPoolExecutor(max_workers=max(1, int(workers)), mp_context=get_context(method),
                               initializer=_init, initargs=(os.getpid(), initializer, initargs))
    try:
        # the workers start inside submit: with the parent's signals blocked meanwhile, none
        # can reach a worker before _init has made it ignore them (delivered here after)
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, PARENT_SIGNALS)
        try:
            futs = {pool.submit(fn, x): i for i, x in enumerate(items)}
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        for f in as_completed(futs):
            results[futs[f]] = f.result()
            if on_result is not None:
                on_result(futs[f])
    except BaseException:
        kill(pool)
        raise
    pool.shutdown()
    return results


def _init(parent: int, initializer: Callable[..., None] | None, initargs: tuple) -> None:
    """A worker's start: signals left to the parent, death with the parent, one thread of
    OpenMP (the pool is the parallelism), then the caller's initializer."""
    for s in PARENT_SIGNALS:
        signal.signal(s, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, PARENT_SIGNALS)
    os.environ["OMP_NUM_THREADS"] = "1"
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    if initializer is not None:
        initializer(*initargs)


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(0.5)
    os._exit(1)


def kill(pool: ProcessPoolExecutor) -> None:
    """Stop ``pool`` now: kill the running workers, then drop what has not started. Killed
    BEFORE the pool is shut down: shutting down closes the pipes, and a worker still
    starting (spawn_main reading its pickled preparation data) then printed "EOFError: Ran
    out of input" with a traceback (the fuzz corpus's bench SIGTERM at 4 s)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for proc in procs:
        if proc.is_alive():
            proc.kill()
    for proc in procs:
        proc.join(timeout=5)
    pool.shutdown(wait=False, cancel_futures=True)
