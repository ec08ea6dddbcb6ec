"""A fused-kernel floor for the paper's filter: the fastest plain way to run the whole paper
algorithm, against which ``tools/perf_filter.py`` measures the shipped paper mode in the same
run (issue 13: paper mode >= 0.8x this floor).

One numba call does every vehicle's whole window, vehicle by vehicle, with its particles,
weights and scratch in a few KB (L1): per step the sampled-acceleration update and the
Gaussian position log-density (the shipped kernel's own row arithmetic,
``sumo_pf.estimation.pf.kernels.paper._paper_row``), the log-weight update and normalisation,
multinomial resampling by an O(N) merge of ordered uniforms (from cumulated exponential
spacings) with the CDF, and the paper's dithering of the top 20 % of the resampled particles
by ancestor weight (the distinct ancestors sorted by weight, ties by index). It is not bit-identical to
the shipped filter (different order of random draws, unstable ties, sorted copies): it is a
floor for the cost, and ``check`` shows its estimates agree with the shipped ones in law.
Not part of the package: a measuring stick only. As written it is SLOWER than the shipped
whole-window kernel (measured: ~14 vs ~17 M updates/s on an AVX2 EPYC), so it is not yet the
floor the goal needs; perf_filter.py says so when it happens.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from sumo_pf.estimation.pf.kernels.paper import _paper_row
from sumo_pf.estimation.pf.kernels.sums import sum4
from sumo_pf.estimation.pf.vmath import vexp, vlog
from sumo_pf.models.idm import FREE_ROAD_GAP, NUMERICAL_EPS

LOG_2PI = math.log(2.0 * math.pi)


@njit(cache=True, fastmath=False, error_model="numpy")
def floor_run(theta, s, v, gap, lead_v, valid, rng, dt, tau, d_min, a_max, b_pref,
              dither_frac, v_set, s_set, sigma_floor, v_floor, log_ev):  # type: ignore[no-untyped-def]
    """Every vehicle of ``theta`` (V, N, 2) through its window; ``log_ev`` (V,) out."""
    V, N, _ = theta.shape
    T = s.shape[1]
    k = int(math.ceil(dither_frac * N))
    inv_2sab = 0.5 / math.sqrt(a_max * b_pref)
    half_dt2 = 0.5 * dt * dt
    dt2 = dt * dt
    eps = np.empty(N)
    sdv = np.empty(N)
    ll = np.empty(N)
    logw = np.empty(N)
    w = np.empty(N)
    e = np.empty(N + 1)
    anc = np.empty(N, dtype=np.int64)
    key = np.empty(N)
    first = np.empty(N + 1, dtype=np.int64)
    tmp = np.empty((N, 2))
    ns = s_set.size
    nc = v_set.size * ns
    for i in range(V):
        th = theta[i]
        for j in range(N):
            logw[j] = -math.log(N)
        ev = 0.0
        for t in range(T - 1):
            if not valid[i, t]:
                continue
            for j in range(N):
                eps[j] = rng.standard_normal()
            vi = v[i, t]
            fr = not math.isfinite(gap[i, t])
            g = max(FREE_ROAD_GAP if fr else gap[i, t], NUMERICAL_EPS)
            _paper_row(th, eps, ll, sdv, fr, False, vi, g, lead_v[i, t], s[i, t + 1], -vi / dt,
                       s[i, t] + vi * dt, inv_2sab, tau, d_min, a_max, half_dt2, dt2)
            for j in range(N):  # vectorised
                ll[j] = ll[j] - vlog(sdv[j]) - 0.5 * LOG_2PI
            m = -np.inf
            for j in range(N):
                x = logw[j] + ll[j]
                logw[j] = x
                m = x if x > m else m
            for j in range(N):  # vectorised
                d = logw[j] - m
                w[j] = vexp(d) if d > -700.0 else 0.0
            tot = sum4(w)
            ev += math.log(tot) + m
            # multinomial: N ordered uniforms (cumulated exponential spacings), one merge
            acc = 0.0
            for j in range(N + 1):
                e[j] = rng.random()
            for j in range(N + 1):  # vectorised
                e[j] = -vlog(1.0 - e[j])
            for j in range(N + 1):
                acc += e[j]
                e[j] = acc
            scale = tot / acc
            cum = 0.0
            a = 0
            A = 0  # distinct ancestors, in index order, with their first copy
            for j in range(N):
                q = e[j] * scale
                while a < N - 1 and cum + w[a] <= q:
                    cum += w[a]
                    a += 1
                anc[j] = a
                if j == 0 or a != anc[j - 1]:
                    first[A] = j
                    key[A] = -w[a]
                    A += 1
            first[A] = N
            for j in range(N):
                tmp[j, 0] = th[anc[j], 0]
                tmp[j, 1] = th[anc[j], 1]
            for j in range(N):
                th[j, 0] = tmp[j, 0]
                th[j, 1] = tmp[j, 1]
                logw[j] = -math.log(N)
            # dither the top k by ancestor weight: the few distinct ancestors by weight,
            # their copies until k are moved
            order = np.argsort(key[:A])
            left = k
            for h in range(A):
                g = order[h]
                for j in range(first[g], first[g + 1]):
                    if left == 0:
                        break
                    left -= 1
                    cc = rng.integers(0, nc)
                    th[j, 0] = max(th[j, 0] + v_set[cc // ns], v_floor)
                    th[j, 1] = max(th[j, 1] + s_set[cc % ns], sigma_floor)
                if left == 0:
                    break
        log_ev[i] = ev
