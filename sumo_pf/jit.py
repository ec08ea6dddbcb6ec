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

import hashlib
from pathlib import Path

try:
    from numba import njit
except ImportError as exc:  # pragma: no cover - exercised in a subprocess by tests/test_jit.py
    raise ImportError(f"sumo-pf needs numba (pip install numba): {exc}") from exc

__all__ = ["njit", "nan_max", "nan_min", "drop_stale_caches"]

#: the package whose kernels numba caches beside their sources (``__pycache__``)
PACKAGE = Path(__file__).resolve().parent
#: the digest of every kernel source, kept beside the cache it vouches for
DIGEST_FILE = "sumo_pf-kernels.sha256"


def drop_stale_caches(package: Path = PACKAGE) -> bool:
    """Delete numba's on-disk caches of sumo-pf's kernels when any kernel source changed
    since they were written; True if it deleted any.

    Why: numba keys a cached function by its own file's time stamp only, yet a cached
    kernel holds the compiled code of the kernels it calls from other files. After an edit
    (a ``git pull``, a merge) that changes a callee but not its caller, numba loads the
    caller's stale machine code and computes with the old callee: silently wrong numbers
    (seen: a new per-particle clamp indicator ignored by a cached Metropolis move). One
    digest over every source that defines kernels (the files that use this module's
    ``njit``) invalidates them all together. Caches elsewhere (``NUMBA_CACHE_DIR``, a
    read-only install) are numba's to manage and are left alone."""
    try:
        sources = sorted(p for p in package.rglob("*.py")
                         if "@njit" in p.read_text(encoding="utf-8"))
        digest = hashlib.sha256(b"".join(p.read_bytes() for p in sources)).hexdigest()
        stamp = package / "__pycache__" / DIGEST_FILE
        if stamp.exists() and stamp.read_text(encoding="utf-8").strip() == digest:
            return False
        dropped = False
        for cache in {p.parent / "__pycache__" for p in sources}:
            for f in (*cache.glob("*.nbi"), *cache.glob("*.nbc")):
                f.unlink(missing_ok=True)
                dropped = True
        stamp.parent.mkdir(exist_ok=True)
        tmp = stamp.with_name(f".{DIGEST_FILE}.{id(digest)}.tmp")
        tmp.write_text(digest + "\n", encoding="utf-8")
        tmp.replace(stamp)
        return dropped
    except OSError:  # a read-only or vanished package folder: nothing of ours to keep fresh
        return False


drop_stale_caches()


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
