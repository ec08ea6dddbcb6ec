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
    for j in range(N):  # vectorised (selects)
        ll = loglik[j]
        new[j] = logw[j] + (-np.inf if ll != ll else ll)
    # the largest entry, NaN if any: four select chains (no fast-math, so an FP max
    # reduction stays scalar; one chain waited on each compare); only its finiteness and
    # finite value are used, which do not depend on the order
    m0 = -np.inf
    m1 = -np.inf
    m2 = -np.inf
    m3 = -np.inf
    j = 0
    while j + 4 <= N:
        a = new[j]
        b = new[j + 1]
        c = new[j + 2]
        d = new[j + 3]
        m0 = a if (a > m0 or a != a) else m0
        m1 = b if (b > m1 or b != b) else m1
        m2 = c if (c > m2 or c != c) else m2
        m3 = d if (d > m3 or d != d) else m3
        j += 4
    while j < N:
        a = new[j]
        m0 = a if (a > m0 or a != a) else m0
        j += 1
    m = m0 if (m0 > m1 or m0 != m0) else m1
    m2 = m2 if (m2 > m3 or m2 != m2) else m3
    m = m if (m > m2 or m != m) else m2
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
