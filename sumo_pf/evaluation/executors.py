"""Where the benchmark's work units run: this process, a pool of worker processes, or a
Dask cluster, with the same results in unit order whichever ran them.

Why a module of its own: where a unit runs is plumbing, apart from what a unit computes
(:mod:`sumo_pf.evaluation.benchmark`). The local pool is :func:`sumo_pf.workers.map_processes`,
the one pool of every command (workers killed on Ctrl-C, SIGTERM or a failed unit, and
with their parent).
"""
from __future__ import annotations

from typing import Any, Callable, Sequence

from sumo_pf.errors import InputError
from sumo_pf.workers import map_processes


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
        else:  # spawned: libsumo must never be inherited across a fork
            results = map_processes(fn, units, workers, method="spawn",
                                    on_result=(lambda i: bar.update(1)) if bar else None)
    finally:
        if bar:
            bar.close()
    return [r for r in results if r is not None]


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
