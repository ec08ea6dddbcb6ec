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
        m = -np.inf
        for j in range(N):
            ll = loglik[i, j]
            if ll != ll:
                ll = -np.inf
            x = logw[i, j] + ll
            new[j] = x
            if x > m or x != x:
                m = x
        ms = m if math.isfinite(m) else 0.0
        Wi = W[i]
        for j in range(N):  # vectorised (vmath.vexp); exp(-inf) = 0 exactly
            d = new[j] - ms
            Wi[j] = vexp(d) if d > -745.0 else 0.0
        tot = sum4(Wi)
        out = math.log(tot) + ms if tot > 0.0 else -np.inf
        inc[i] = out
        if math.isfinite(out):
            inv = 1.0 / tot
            for j in range(N):  # vectorised
                logw[i, j] = new[j] - out
                Wi[j] = Wi[j] * inv
            ess[i] = 1.0 / dot4(Wi, Wi)
        else:  # weights kept: W and ESS of the old ones (rare)
            m = -np.inf
            for j in range(N):
                if logw[i, j] > m:
                    m = logw[i, j]
            tot = 0.0
            for j in range(N):
                e = math.exp(logw[i, j] - m)
                W[i, j] = e
                tot += e
            s2 = 0.0
            for j in range(N):
                w = W[i, j] / tot
                W[i, j] = w
                s2 += w * w
            ess[i] = 1.0 / s2
