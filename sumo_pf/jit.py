"""What the numba kernels share: the optional import, the vector width, and NaN-propagating
scalar min/max.

numba is a dependency, but every kernel module keeps a pure-numpy path (used where numba
is missing or ``SUMO_PF_NUMBA=0``), so ``njit`` degrades to the identity decorator here.
"""
from __future__ import annotations

import contextlib
import os
import sys
from typing import Callable, ContextManager


def _wide_vectors() -> None:
    """Let LLVM use 512-bit vectors on AVX-512 hosts: its default tuning for these CPUs
    prefers 256-bit ones, and the filter's vectorised loops ran ~15 % faster at full width
    (tools/bench_filter.py) with bit-identical results (no fast-math: the same operations,
    more lanes). Only when the user has not set NUMBA_CPU_FEATURES, numba is not imported
    yet (it reads the variable once) and SUMO_PF_WIDE_VECTORS is not 0."""
    if ("NUMBA_CPU_FEATURES" in os.environ or "numba" in sys.modules
            or os.environ.get("SUMO_PF_WIDE_VECTORS", "1") == "0"):
        return
    try:
        import llvmlite.binding as llvm
        features = llvm.get_host_cpu_features().flatten()
    except Exception:  # pragma: no cover - no llvmlite, or an unusual host: keep defaults
        return
    if "+avx512f" in features.split(","):
        os.environ["NUMBA_CPU_FEATURES"] = features + ",-prefer-256-bit"


_wide_vectors()

try:  # numba is optional: without it every caller takes its numpy path
    from numba import njit
    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only where numba is absent
    HAVE_NUMBA = False

    def njit(*args, **kwargs):  # type: ignore[no-redef]
        def wrap(f):
            return f
        return wrap(args[0]) if args and callable(args[0]) else wrap

#: the default of each kernel module's ``ENABLED`` switch
WANTED: bool = HAVE_NUMBA and os.environ.get("SUMO_PF_NUMBA", "1") != "0"


def switch(module_name: str) -> tuple[Callable[[], str], Callable[[bool], ContextManager[None]]]:
    """``path()`` and ``use_numba(flag)`` for a kernel module whose callers read its
    module-level ``ENABLED`` flag at call time."""

    def path() -> str:
        """Which implementation runs now: ``"numba"`` or ``"numpy"``."""
        return "numba" if sys.modules[module_name].ENABLED else "numpy"

    @contextlib.contextmanager
    def use_numba(flag: bool):
        """Temporarily force the numba (if available) or the numpy path."""
        mod = sys.modules[module_name]
        old = mod.ENABLED
        mod.ENABLED = bool(flag) and HAVE_NUMBA
        try:
            yield
        finally:
            mod.ENABLED = old

    return path, use_numba


@njit(cache=True, fastmath=False, inline="always")
def nan_max(a: float, b: float) -> float:
    """np.maximum for scalars: NaN wins."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a >= b else b


@njit(cache=True, fastmath=False, inline="always")
def nan_min(a: float, b: float) -> float:
    """np.minimum for scalars: NaN wins."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a <= b else b
