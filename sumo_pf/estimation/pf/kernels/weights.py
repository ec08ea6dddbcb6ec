"""Weights.add fused: one exponential per particle gives the new log weights, the
normalised weights and the ESS."""
from __future__ import annotations

import math

import numpy as np

from sumo_pf.jit import njit
from sumo_pf.estimation.pf.kernels.sums import dot4, sum4
from sumo_pf.estimation.pf.vmath import vexp


@njit(cache=True, fastmath=False, error_model="numpy")
def weights_add(logw, loglik, inc, W, ess, todo):  # type: ignore[no-untyped-def]
    """Weights.add: multiply by exp(loglik), renormalise rows, write the log increments;
    also the normalised weights ``W`` and ``ess`` of the result from the same
    exponentials (one exp per particle instead of three). Rows not in ``todo`` keep
    everything (their loglik is 0) and get an increment of 0."""
    V, N = logw.shape
    new = np.empty(N)
    for i in range(V):
        if not todo[i]:
            inc[i] = 0.0
            continue
        inc[i], ess[i] = weights_row(logw[i], loglik[i], W[i], new)


@njit(cache=True, fastmath=False, error_model="numpy")
def weights_row(logw, loglik, Wi, new):  # type: ignore[no-untyped-def]
    """:func:`weights_add` for one row (N,): updates ``logw`` and ``Wi`` in place, returns
    (log increment, ESS); ``new`` is (N,) scratch. A row whose particles all get
    -inf/NaN keeps its log weights (its W and ESS are then those of the old ones). A function
    of its own so that the paper model's window kernel runs it row by row (same bits)."""
    N = logw.shape[0]
    m = -np.inf
    for j in range(N):
        ll = loglik[j]
        if ll != ll:
            ll = -np.inf
        x = logw[j] + ll
        new[j] = x
        if x > m or x != x:
            m = x
    ms = m if math.isfinite(m) else 0.0
    for j in range(N):  # vectorised (vmath.vexp); exp(-inf) = 0 exactly
        d = new[j] - ms
        Wi[j] = vexp(d) if d > -745.0 else 0.0
    tot = sum4(Wi)
    out = math.log(tot) + ms if tot > 0.0 else -np.inf
    if math.isfinite(out):
        inv = 1.0 / tot
        for j in range(N):  # vectorised
            logw[j] = new[j] - out
            Wi[j] = Wi[j] * inv
        return out, 1.0 / dot4(Wi, Wi)
    # weights kept: W and ESS of the old ones (rare)
    m = -np.inf
    for j in range(N):
        if logw[j] > m:
            m = logw[j]
    tot = 0.0
    for j in range(N):
        e = math.exp(logw[j] - m)
        Wi[j] = e
        tot += e
    s2 = 0.0
    for j in range(N):
        w = Wi[j] / tot
        Wi[j] = w
        s2 += w * w
    return out, 1.0 / s2
