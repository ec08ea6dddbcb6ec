"""What the numba kernels share: numba itself and NaN-propagating scalar min/max.

numba is required: the filter's and the follower simulation's hot loops exist only as
fused kernels (their numpy twins live on as test oracles in ``tests/reference``), so a
missing numba is an ImportError here, at import, naming the fix.

Vector width: importing sumo-pf never touches the environment. On AVX-512 hosts LLVM's
default tuning prefers 256-bit vectors; the filter's vectorised loops ran ~15 % faster at
full width with bit-identical results (no fast-math: the same operations, more lanes).
Users of AVX-512 machines may set ``NUMBA_CPU_FEATURES`` themselves before numba is first
imported, to the host's features plus ``,-prefer-256-bit``, i.e. the value of
``llvmlite.binding.get_host_cpu_features().flatten() + ",-prefer-256-bit"``.
"""
from __future__ import annotations

try:
    from numba import njit
except ImportError as exc:  # pragma: no cover - exercised in a subprocess by tests/test_jit.py
    raise ImportError(f"sumo-pf needs numba (pip install numba): {exc}") from exc

__all__ = ["njit", "nan_max", "nan_min"]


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
