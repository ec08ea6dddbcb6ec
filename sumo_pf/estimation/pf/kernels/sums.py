"""Sums and dot products with four partial sums, shared by the weight and move kernels."""
from __future__ import annotations

from sumo_pf.jit import njit


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def dot4(x, y):  # type: ignore[no-untyped-def]
    """Dot product with four partial sums (see :func:`sum4`)."""
    n = x.shape[0]
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    a3 = 0.0
    j = 0
    while j + 4 <= n:
        a0 += x[j] * y[j]
        a1 += x[j + 1] * y[j + 1]
        a2 += x[j + 2] * y[j + 2]
        a3 += x[j + 3] * y[j + 3]
        j += 4
    while j < n:
        a0 += x[j] * y[j]
        j += 1
    return (a0 + a1) + (a2 + a3)


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def sum4(x):  # type: ignore[no-untyped-def]
    """Sum with four partial sums (four independent add chains instead of one; numpy's
    own sum is pairwise, so neither order is "the" reference)."""
    n = x.shape[0]
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    a3 = 0.0
    j = 0
    while j + 4 <= n:
        a0 += x[j]
        a1 += x[j + 1]
        a2 += x[j + 2]
        a3 += x[j + 3]
        j += 4
    while j < n:
        a0 += x[j]
        j += 1
    return (a0 + a1) + (a2 + a3)
