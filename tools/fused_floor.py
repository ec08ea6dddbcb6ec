"""A floor for the cost of the paper's filter: the whole paper algorithm in one numba call,
against which ``tools/perf_filter.py`` measures the shipped paper mode in the same run
(issue 13.5: paper mode >= 0.8x this floor).

What it does, vehicle by vehicle (all of a vehicle's steps, its N particles and every
scratch array in ~50 KB: L1/L2), per valid step - the work paper mode must do, no more:

* N standard normals (the acceleration noise), one per particle;
* the IDM update of every particle from the OBSERVED scene and the Gaussian log-density of
  the next observed position: the shipped ``kernels.paper.paper_row`` (structure of
  arrays, vectorised; the log of sigma dt^2 carried per particle, recomputed only for the
  dithered ones), then the largest log-density in four select chains;
* the weights: resampling every step leaves every log weight at -log N, so the new weights
  are exp(ll - max ll) (vmath.vexp, vectorised) and the evidence increment log(sum) + max -
  log N (the shipped filter adds -log N to each log-density first: the same law);
* multinomial resampling from N uniforms (drawn in a loop of their own): a cumulative sum,
  bucket starts from a branch-free histogram, per uniform a bucket and a short walk (an
  O(N) inverse CDF) that counts a copy of its ancestor;
* the paper's dithering of the top 20 % by ancestor weight: the distinct ancestors
  bucketed by log weight (64 buckets, O(A)), the copies of the best buckets written out
  first (only the boundary bucket's few ancestors sorted), so the top k = ceil(0.2 N) are
  the first k positions; one of the 9 offset pairs per dithered particle (k bounded
  integers, the offsets from two 9-entry tables), v_des and sigma floored.

The random-number cost model is the shipped one: numpy's Generator (PCG64) through numba,
N normals + N uniforms + k bounded integers per vehicle-step (the integers as one array
per step, as the shipped kernel draws them); only their ORDER differs (vehicle by vehicle
here, step-major over the vehicles there). exp and log are the shipped vmath ones (~0.5
ulp; a cruder exp would be cheaper, for both kernels alike).

What it omits, and why that does not matter for a floor: the bookkeeping paper mode owes
its callers (the final normalised weights and ESS, resampling counts, the log weights of
rows it keeps), the bit-for-bit contract (the rank key's grid, ties broken by particle
position, which needs the per-position ancestor array and a slot pass, the row offsets of
the numpy oracle's inverse CDF, the NaN guards), rows of absent vehicles, and the
step-major order that the per-block random stream imposes (the shipped kernel cannot
finish one vehicle before starting the next, so its working set is all the vehicles' rows,
~0.5 MB, not one vehicle's). Each is a cost the shipped kernel carries and this one does
not; its particles' order is free (copies of an ancestor are exchangeable), which is what
lets it write them out grouped instead of ranking positions. :func:`check` shows its
posterior means and evidence agree with paper mode's in law (same seeds, different
draws). Not part of the package: a measuring stick only.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from sumo_pf.estimation.pf.kernels.paper import paper_row
from sumo_pf.estimation.pf.vmath import vexp, vlog
from sumo_pf.models.idm import FREE_ROAD_GAP, NUMERICAL_EPS

_JIT = dict(cache=True, fastmath=False, error_model="numpy")


@njit(**_JIT)
def _max4(x):  # type: ignore[no-untyped-def]
    """The largest entry, in four chains (no fast-math: an FP max reduction stays scalar)."""
    N = x.shape[0]
    m0 = -np.inf
    m1 = -np.inf
    m2 = -np.inf
    m3 = -np.inf
    j = 0
    while j + 4 <= N:
        a = x[j]
        b = x[j + 1]
        c = x[j + 2]
        d = x[j + 3]
        m0 = a if a > m0 else m0
        m1 = b if b > m1 else m1
        m2 = c if c > m2 else m2
        m3 = d if d > m3 else m3
        j += 4
    while j < N:
        m0 = x[j] if x[j] > m0 else m0
        j += 1
    return max(max(m0, m1), max(m2, m3))


@njit(**_JIT)
def floor_run(theta, s, v, gap, lead_v, valid, rng, dt, tau, d_min, a_max, b_pref,
              dither_frac, v_set, s_set, sigma_floor, v_floor, log_ev):  # type: ignore[no-untyped-def]
    """Every vehicle of ``theta`` (V, N, 2: v_des, sigma) through its window, in place;
    ``log_ev`` (V,) out (the log evidence)."""
    V, N, _ = theta.shape
    T = s.shape[1]
    k = int(math.ceil(dither_frac * N))
    inv_2sab = 0.5 / math.sqrt(a_max * b_pref)
    half_dt2 = 0.5 * dt * dt
    dt2 = dt * dt
    log_n = math.log(N)
    ns = s_set.size
    nc = v_set.size * ns
    dv_tab = np.empty(nc)  # offset pair c = (v_set[c // ns], s_set[c % ns])
    ds_tab = np.empty(nc)
    for cc in range(nc):
        dv_tab[cc] = v_set[cc // ns]
        ds_tab[cc] = s_set[cc % ns]
    vd = np.empty(N)
    sg = np.empty(N)
    lsd = np.empty(N)
    vd2 = np.empty(N)
    sg2 = np.empty(N)
    lsd2 = np.empty(N)
    eps = np.empty(N)
    uu = np.empty(N)
    ll = np.empty(N)
    w = np.empty(N)
    c = np.empty(N + 1)
    c[N] = np.inf
    start = np.empty(N + 1, dtype=np.int64)
    cnt = np.zeros(N, dtype=np.int64)
    dist = np.empty(N, dtype=np.int64)
    cb = np.empty(N, dtype=np.int64)
    bk = np.empty(N, dtype=np.int64)
    B = 64
    hist = np.empty(B + 1, dtype=np.int64)
    for i in range(V):
        for j in range(N):
            vd[j] = theta[i, j, 0]
            sg[j] = theta[i, j, 1]
            lsd[j] = vlog(sg[j] * dt2)
        ev = 0.0
        for t in range(T - 1):
            if not valid[i, t]:
                continue
            for j in range(N):
                eps[j] = rng.standard_normal()
            vi = v[i, t]
            fr = not math.isfinite(gap[i, t])
            g = max(FREE_ROAD_GAP if fr else gap[i, t], NUMERICAL_EPS)
            paper_row(vd, sg, lsd, eps, ll, fr, False, vi, g, lead_v[i, t], s[i, t + 1], -vi / dt,
                      s[i, t] + vi * dt, inv_2sab, tau, d_min, a_max, half_dt2, dt2)
            m = _max4(ll)
            acc = 0.0
            for j in range(N):  # vectorised
                w[j] = vexp(ll[j] - m)
            for j in range(N):  # the cumulative sum (a serial chain)
                acc += w[j]
                c[j] = acc
            ev += math.log(acc) + m - log_n
            # inverse CDF of N uniforms: bucket starts of the CDF on a grid of N cells
            # (branch-free histogram), a short walk per query; each query counts a copy
            inv = N / acc
            for b in range(N + 1):
                start[b] = 0
            for j in range(N):
                b = int(c[j] * inv)
                start[b if b < N else N] += 1
            run = 0
            for b in range(N + 1):
                h = start[b]
                start[b] = run
                run += h
            for j in range(N):  # the draws in a loop of their own (call-only, no branches)
                uu[j] = rng.random()
            for j in range(N):
                u = uu[j]
                q = u * acc
                b = int(u * N)
                lo = start[b if b < N else N - 1]
                while lo > 0 and c[lo - 1] > q:  # rare: the bucket rounded the other way
                    lo -= 1
                lo += 1 if c[lo] <= q else 0  # mostly 0-2 entries on: two branch-free steps
                lo += 1 if c[lo] <= q else 0
                while c[lo] <= q:
                    lo += 1
                cnt[lo if lo < N else N - 1] += 1
            # the top k copies by ancestor weight: the distinct ancestors bucketed by log
            # weight below the best (B buckets over the finite range), the buckets that
            # first cover k copies written out first, the boundary bucket's few ancestors
            # insertion-sorted; which copies of the boundary ancestor and which dithered
            # particle gets which offset do not matter (exchangeable), so nothing else is
            # ranked and the top k are the first k positions
            A = 0
            for j in range(N):  # branch-free compaction
                dist[A] = j
                A += 1 if cnt[j] > 0 else 0
            lo_ll = m
            for h in range(A):
                x = ll[dist[h]]
                lo_ll = x if x < lo_ll else lo_ll
            bscale = B / (m - lo_ll) if m > lo_ll else 0.0
            for b in range(B + 1):
                hist[b] = 0
            for h in range(A):
                a = dist[h]
                b = min(int((m - ll[a]) * bscale), B - 1)
                bk[h] = b
                hist[b] += cnt[a]
            cut = 0
            cum = 0
            for b in range(B):
                cum += hist[b]
                cut = b
                if cum >= k:
                    break
            p = 0
            C = 0
            for h in range(A):  # the buckets above the cut, all their copies
                a = dist[h]
                b = bk[h]
                if b < cut:
                    for r in range(cnt[a]):
                        vd2[p] = vd[a]
                        sg2[p] = sg[a]
                        lsd2[p] = lsd[a]
                        p += 1
                elif b == cut:
                    cb[C] = a
                    C += 1
            for h in range(1, C):  # the boundary bucket by weight
                a = cb[h]
                q = h
                while q > 0 and ll[cb[q - 1]] < ll[a]:
                    cb[q] = cb[q - 1]
                    q -= 1
                cb[q] = a
            for h in range(C):
                a = cb[h]
                for r in range(cnt[a]):
                    vd2[p] = vd[a]
                    sg2[p] = sg[a]
                    lsd2[p] = lsd[a]
                    p += 1
            for h in range(A):  # the rest
                a = dist[h]
                if bk[h] > cut:
                    for r in range(cnt[a]):
                        vd2[p] = vd[a]
                        sg2[p] = sg[a]
                        lsd2[p] = lsd[a]
                        p += 1
                cnt[a] = 0
            vd, vd2 = vd2, vd
            sg, sg2 = sg2, sg
            lsd, lsd2 = lsd2, lsd
            combo = rng.integers(0, nc, size=k)
            for j in range(k):
                cc = combo[j]
                vd[j] = max(vd[j] + dv_tab[cc], v_floor)
                sg[j] = max(sg[j] + ds_tab[cc], sigma_floor)
            for j in range(k):  # vectorised
                lsd[j] = vlog(sg[j] * dt2)
        for j in range(N):
            theta[i, j, 0] = vd[j]
            theta[i, j, 1] = sg[j]
        log_ev[i] = ev


def run_floor(obs, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The floor on ``obs`` from paper mode's own initial particles; (theta, log_ev)."""
    from sumo_pf.estimation.pf.paper_model import PAPER_FIXED, PaperModel

    mdl = PaperModel()
    theta = mdl.initial(obs, n, rng).theta
    log_ev = np.empty(obs.n_vehicles)
    floor_run(theta, obs.s, obs.v, obs.gap, obs.lead_v, obs.step_valid, rng, obs.dt,
              PAPER_FIXED["tau"], PAPER_FIXED["d_min"], PAPER_FIXED["a_max"], PAPER_FIXED["b_pref"],
              mdl.dither_frac, np.asarray(mdl.dither_v, dtype=float), np.asarray(mdl.dither_sigma, dtype=float),
              mdl.sigma_floor, mdl.v_des_floor, log_ev)
    return theta, log_ev


def check(obs, n: int = 500, seeds: int = 8) -> str:
    """The floor and paper mode agree in law: per vehicle, the seed-averaged posterior means
    of v_des and sigma and the log evidence, with the spread over seeds (one line each)."""
    from sumo_pf.estimation.pf import filter as pf_filter
    from sumo_pf.estimation.pf.paper_model import PaperModel

    f, p = [], []
    for sd in range(seeds):
        th, ev = run_floor(obs, n, np.random.default_rng(sd))
        f.append(np.c_[th.mean(axis=1), ev])
        res = pf_filter.run(PaperModel(), obs, n, np.random.default_rng(sd), scheme="multinomial",
                            resample_every_step=True)
        p.append(np.c_[np.einsum("vn,vnp->vp", res.weights.W, res.state.theta), res.log_evidence])
    f, p = np.array(f), np.array(p)  # (seeds, V, 3)
    se = np.sqrt((f.var(axis=0, ddof=1) + p.var(axis=0, ddof=1)) / seeds)  # (V, 3)
    z = np.abs(f.mean(axis=0) - p.mean(axis=0)) / np.maximum(se, 1e-12)
    names = ("v_des", "sigma", "log evidence")
    return "\n".join(
        f"  floor vs paper mode, {nm:12s}: mean |diff| {np.abs(f.mean(0) - p.mean(0))[:, q].mean():.4f}, "
        f"median |z| over vehicles {np.median(z[:, q]):.2f} ({seeds} seeds each)"
        for q, nm in enumerate(names))
