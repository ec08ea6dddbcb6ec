"""The paper model's step (PaperModel.loglik) and its dithering of the top particles
(PaperModel.rejuvenate)."""
from __future__ import annotations

import math

import numpy as np

from sumo_pf.jit import nan_max as _max, njit
from sumo_pf.estimation.pf.kernels.ekf import LOG_2PI
from sumo_pf.estimation.pf.kernels.resampling import inverse_cdf_row
from sumo_pf.estimation.pf.kernels.weights import weights_row
from sumo_pf.estimation.pf.vmath import vlog
from sumo_pf.models.idm import EMERGENCY_DECEL, FREE_ROAD_GAP, NUMERICAL_EPS

HALF_LOG_2PI = 0.5 * LOG_2PI  # exact (a power-of-two scaling), as the expression it replaces


@njit(cache=True, fastmath=False, error_model="numpy")
def paper_row(vd, sg, lsd, eps, row, fr, lin_fr, vi, g, vl, sn, back, base, inv_2sab, tau, d_min,
              a_max, half_dt2, dt2):  # type: ignore[no-untyped-def]
    """The arithmetic of :func:`paper_step` for one vehicle's N particles (v_des ``vd``,
    sigma ``sg``, and ``lsd`` = vlog(sigma dt^2), the log of the density's std, which the
    window kernel carries with each particle: it changes only when sigma does): the
    Gaussian log-density of the next position to ``row``. A function of its own so that
    LLVM vectorises it (inside paper_step's loop, next to the random draws, it stayed
    scalar); plain min/max, whose NaN handling differs from np.clip's only for NaN input,
    which the invalid rows that carry it overwrite. The fused form of
    :func:`sumo_pf.models.idm.idm_accel_grad` (value only: delta = 4, the free road as a
    flag) followed by the paper's clamps to [-EMERGENCY_DECEL, a_max] and v' >= 0. Also
    the fused floor's (tools/fused_floor.py) update."""
    N = row.shape[0]
    for j in range(N):
        vd_raw = vd[j]
        sigma = sg[j]
        v_des = max(NUMERICAL_EPS, vd_raw)
        v_pred = v_des if fr else vl
        dyn = (vi - v_pred) * inv_2sab
        dyn += tau
        dyn *= vi
        dyn = max(dyn, 0.0)
        s_star = dyn + (0.0 if fr else d_min)
        ratio = s_star / g
        rv = vi / v_des
        rv2 = rv * rv
        acc = rv2 * rv2
        acc += ratio * ratio
        acc = (1.0 - acc) * a_max
        acc = (vd_raw - vi) if lin_fr else acc
        acc += sigma * eps[j]
        acc = min(max(acc, -EMERGENCY_DECEL), a_max)
        acc = max(acc, back)
        x_next = base + half_dt2 * acc
        z = (sn - x_next) / (sigma * dt2)
        row[j] = -0.5 * z * z - lsd[j] - HALF_LOG_2PI


@njit(cache=True, fastmath=False, error_model="numpy")
def paper_step(theta, s, v, gap, lead_v, s_next, valid, rng, dt, tau, d_min, a_max, b_pref,
               linear, out):  # type: ignore[no-untyped-def]
    """PaperModel.loglik for all particles (theta = v_des, sigma). The acceleration noise
    is drawn here from ``rng`` (numba's Generator runs numpy's own algorithms on the same
    bit generator: the same numbers, in the same C order, as
    ``rng.standard_normal((n_valid, N))`` for the valid rows, at ~3 instead of ~11 ns
    each), a row at a time into a buffer, then the arithmetic (:func:`paper_row`) runs
    as a vectorised loop."""
    V, N = out.shape
    inv_2sab = 0.5 / math.sqrt(a_max * b_pref)
    half_dt2 = 0.5 * dt * dt
    dt2 = dt * dt
    eps = np.empty(N)
    lsd = np.empty(N)
    for i in range(V):
        if not valid[i]:  # no draws: only the valid rows draw
            for j in range(N):
                out[i, j] = 0.0
            continue
        for j in range(N):
            eps[j] = rng.standard_normal()
        for j in range(N):  # vectorised
            lsd[j] = vlog(theta[i, j, 1] * dt2)
        fr = not math.isfinite(gap[i])
        vi = v[i]
        paper_row(theta[i, :, 0], theta[i, :, 1], lsd, eps, out[i], fr, linear and fr, vi,
                  _max(FREE_ROAD_GAP if fr else gap[i], NUMERICAL_EPS), lead_v[i], s_next[i], -vi / dt,
                  s[i] + vi * dt, inv_2sab, tau, d_min, a_max, half_dt2, dt2)


@njit(cache=True, fastmath=False, error_model="numpy")
def _top_k_by_selection(neg, k, cand, top):  # type: ignore[no-untyped-def]
    """``top`` = the first k of a stable argsort of ``neg``: the k-th smallest by selection,
    the k winners in index order (ties by index), then a stable sort of only those k."""
    N = neg.size
    thr = np.partition(neg.copy(), k - 1)[k - 1]
    n_less = 0
    for j in range(N):
        if neg[j] < thr:
            n_less += 1
    n_eq = k - n_less
    m = 0
    for j in range(N):
        x = neg[j]
        if x < thr:
            cand[m] = j
            m += 1
        elif x == thr and n_eq > 0:
            cand[m] = j
            m += 1
            n_eq -= 1
    order = np.argsort(neg[cand], kind="mergesort")
    for m in range(k):
        top[m] = cand[order[m]]


@njit(cache=True, fastmath=False, error_model="numpy")
def paper_dither(theta, rows, anc_logw, k, dv, dsig, floor, v_floor):  # type: ignore[no-untyped-def]
    """PaperModel.rejuvenate: the top ``k`` particles of each row by ancestor weight (stable
    ties) get the offsets ``dv``/``dsig`` (R, k), v_des and sigma floored (the other
    particles are copies of floored ones)."""
    cand = np.empty(k, dtype=np.int64)
    top = np.empty(k, dtype=np.int64)
    for r in range(rows.size):
        i = rows[r]
        _top_k_by_selection(-anc_logw[r], k, cand, top)
        for m in range(k):
            j = top[m]
            theta[i, j, 0] = _max(theta[i, j, 0] + dv[r, m], v_floor)
            theta[i, j, 1] = _max(theta[i, j, 1] + dsig[r, m], floor)


@njit(cache=True, fastmath=False, error_model="numpy")
def rank_scratch(N, k):  # type: ignore[no-untyped-def]
    """The scratch arrays of :func:`ancestry_top` for N particles and the top k (allocated
    once per call of the kernels that use it; ancestry_top leaves them ready for reuse)."""
    B = 64
    return (np.zeros(N, dtype=np.int64), np.full(N, -1, dtype=np.int64), np.zeros(N + 2, dtype=np.int64),
            np.empty(N), np.empty(N, dtype=np.int64), np.empty(N), np.empty(N, dtype=np.int64),
            np.zeros(B + 1, dtype=np.int64), np.zeros(B + 1, dtype=np.int64), np.zeros(B + 1, dtype=np.int64),
            np.empty(N, dtype=np.int64), np.empty(k + 1, dtype=np.int64), np.empty(N, dtype=np.int64))


@njit(cache=True, fastmath=False, error_model="numpy")
def ancestry_top(idx, parent_logw, inv_quantum, k, scratch):  # type: ignore[no-untyped-def]
    """The positions of the top ``k`` particles of one row after resampling, in rank
    order (the first k of a stable argsort of -key over the positions), where position
    m's key is ``rint(parent_logw[idx[m]] * inv_quantum)`` (model.rank_key, computed for
    the distinct ancestors only): only the distinct ancestors need ranking, and only
    the best few of them: the A ancestors are bucketed linearly by key (64 buckets between
    the best key and the worst finite one, -inf in a bucket of its own; a bucket holds only
    keys below those of every earlier bucket), the buckets whose copies first cover k
    particles are sorted, their key groups handed out in order, then one pass over the N
    positions gives out the slots (ties by position). O(N + A) but for an insertion sort
    within the C ancestors of those buckets; the same top-k in the same order as a stable
    argsort of -key (tested). (A heap of the ancestors did the same at ~2.5x the cost: its
    pops are unpredictable branches.) Returns ``top`` (k + 1,; the first k). One function
    (~100 lines) because it is one fused pass over scratch arrays (:func:`rank_scratch`)
    allocated once for all rows."""
    counts, grp, start, hk, ha, ck, ca, hist, nb, off_b, hb, top, sel = scratch
    N = idx.shape[0]
    B = 64
    for m in range(N):
        counts[idx[m]] += 1
    A = 0
    for a in range(N):  # branch-free compaction of the distinct ancestors
        hk[A] = np.rint(parent_logw[a] * inv_quantum)
        ha[A] = a
        A += 1 if counts[a] > 0 else 0
    kmax = -np.inf
    kmin = np.inf
    for h in range(A):  # selects, not branches (these mispredicted half the time)
        key = hk[h]
        kmax = key if key > kmax else kmax
        kmin = key if (key < kmin and key > -np.inf) else kmin
    width = (kmax - kmin) / B if kmax > kmin else 1.0
    inv_w = 1.0 / width
    for b in range(B + 1):
        hist[b] = 0
        nb[b] = 0
    for h in range(A):
        key = hk[h]
        b = B if key == -np.inf else min(int((kmax - key) * inv_w), B - 1)
        hb[h] = b
        hist[b] += counts[ha[h]]
        nb[b] += 1
    cut = 0
    cum = 0
    for b in range(B + 1):
        cum += hist[b]
        cut = b
        if cum >= k:
            break
    # the ancestors of buckets <= cut, placed in bucket order (a counting sort: the
    # buckets are ordered by key), then an insertion sort, which on this nearly
    # sorted array moves only within buckets (np.argsort cost 3x this whole pass)
    C = 0
    for b in range(cut + 1):
        off_b[b] = C
        C += nb[b]
    for h in range(A):
        b = hb[h]
        if b <= cut:
            p = off_b[b]
            ck[p] = -hk[h]
            ca[p] = ha[h]
            off_b[b] = p + 1
    for h in range(1, C):
        key = ck[h]
        a = ca[h]
        p = h
        while p > 0 and ck[p - 1] > key:
            ck[p] = ck[p - 1]
            ca[p] = ca[p - 1]
            p -= 1
        ck[p] = key
        ca[p] = a
    covered = 0
    g = -1
    prev = 0.0
    for h in range(C):
        key = ck[h]
        if g >= 0 and key != prev and covered >= k:
            break  # the last group is complete
        a = ca[h]
        if g < 0 or key != prev:
            g += 1
            start[g] = covered
            prev = key
        grp[a] = g
        covered += counts[a]
    # the positions held by the top groups, in order (branch-free compaction), then
    # their slots in (group, position) order
    M = 0
    for m in range(N):
        sel[M] = m
        M += 1 if grp[idx[m]] >= 0 else 0
    for h in range(M):
        m = sel[h]
        gg = grp[idx[m]]
        p = start[gg]
        start[gg] = p + 1
        top[p if p < k else k] = m
    for h in range(A):
        counts[ha[h]] = 0
    for h in range(C):
        grp[ca[h]] = -1
    return top


@njit(cache=True, fastmath=False, error_model="numpy")
def paper_dither_ancestry(theta, rows, idx, parent_logw, inv_quantum, k, v_set, s_set, combo, floor,
                          v_floor):  # type: ignore[no-untyped-def]
    """:func:`paper_dither` when the resampling is known (``idx`` (R, N) the resampled
    indices, ``parent_logw`` (R, N) the log weights before it): the top k of each row by
    :func:`ancestry_top`. ``combo`` (R, k) indexes the product of ``v_set`` and ``s_set``
    (the m-th top particle of row r gets offsets ``combo[r, m]``)."""
    N = idx.shape[1]
    scratch = rank_scratch(N, k)
    ns = s_set.size
    for r in range(rows.size):
        i = rows[r]
        top = ancestry_top(idx[r], parent_logw[r], inv_quantum, k, scratch)
        for m in range(k):
            j = top[m]
            c = combo[r, m]
            theta[i, j, 0] = _max(theta[i, j, 0] + v_set[c // ns], v_floor)
            theta[i, j, 1] = _max(theta[i, j, 1] + s_set[c % ns], floor)


@njit(cache=True, fastmath=False, error_model="numpy")
def paper_window(theta, s, v, gap, lead_v, valid, rng, dt, tau, d_min, a_max, b_pref, linear,
                 every_step, ess_min, neg_log_n, k, v_set, s_set, inv_quantum, floor, v_floor,
                 logw, W, ess, log_ev, n_res):  # type: ignore[no-untyped-def]
    """The whole window of the paper's filter in one call (PaperModel.run_window): the
    arithmetic and random draws of filter.run's step loop with this model, in the same
    order (numba's Generator runs numpy's algorithms on the same bit generator), so the
    same bits, without the ~8 Python-level calls and temporaries per step.

    The draws fix the order of work within a step: every valid row's normals, then the
    uniforms of every resampled row, then their dithering integers. So a step runs in
    three passes, each fused per row (a row's N particles stay in L1): (1) per row its
    normals, the update and log-density (:func:`paper_row`) and the weight update
    (kernels.weights.weights_row); (2) the uniforms of the resampled rows into one buffer;
    (3) per resampled row its inverse CDF (kernels.resampling.inverse_cdf_row, with the row
    offset of the step loop's compacted rows), the gather, its integers and the top-k
    dithering (:func:`ancestry_top` on the log weights before the reset), then the reset.
    The particles live in structure-of-arrays form (v_des, sigma and vlog(sigma dt^2),
    the last gathered and updated with them instead of recomputed every step) and go
    back to ``theta`` at the end. ``every_step``: resample every valid row (the paper),
    else those whose ESS fell below ``ess_min``. The first step updates every row, as
    Weights.add does while its caches are empty."""
    V, N, _ = theta.shape
    T = s.shape[1]
    inv_2sab = 0.5 / math.sqrt(a_max * b_pref)
    half_dt2 = 0.5 * dt * dt
    dt2 = dt * dt
    ns = s_set.size
    n_combo = v_set.size * ns
    dv_tab = np.empty(n_combo)  # offset pair c = (v_set[c // ns], s_set[c % ns])
    ds_tab = np.empty(n_combo)
    for cc in range(n_combo):
        dv_tab[cc] = v_set[cc // ns]
        ds_tab[cc] = s_set[cc % ns]
    inv_n = 1.0 / N
    vd = np.empty((V, N))
    sg = np.empty((V, N))
    lsd = np.empty((V, N))
    for i in range(V):
        for j in range(N):
            vd[i, j] = theta[i, j, 0]
            sg[i, j] = theta[i, j, 1]
        for j in range(N):  # vectorised
            lsd[i, j] = vlog(sg[i, j] * dt2)
    eps = np.empty(N)
    ll = np.empty(N)
    new = np.empty(N)
    rows = np.empty(V, dtype=np.int64)
    u = np.empty((V, N))
    idx = np.empty(N, dtype=np.int64)
    t_vd = np.empty(N)
    t_sg = np.empty(N)
    t_lsd = np.empty(N)
    c = np.empty(N + 1)
    c[N] = np.inf  # the sentinel of inverse_cdf_row's walks
    start = np.empty(N, dtype=np.int64)
    hist = np.empty(N + 1, dtype=np.int64)
    scratch = rank_scratch(N, k)
    for t in range(T - 1):
        R = 0
        for i in range(V):  # pass 1: update and weigh, row by row
            ok = valid[i, t]
            if not ok and t > 0:
                log_ev[i] += 0.0  # keeps everything (the first step renormalises every row)
                continue
            if ok:
                for j in range(N):
                    eps[j] = rng.standard_normal()
                fr = not math.isfinite(gap[i, t])
                vi = v[i, t]
                paper_row(vd[i], sg[i], lsd[i], eps, ll, fr, linear and fr, vi,
                          _max(FREE_ROAD_GAP if fr else gap[i, t], NUMERICAL_EPS), lead_v[i, t],
                          s[i, t + 1], -vi / dt, s[i, t] + vi * dt, inv_2sab, tau, d_min, a_max,
                          half_dt2, dt2)
            else:
                for j in range(N):
                    ll[j] = 0.0
            inc, ess[i] = weights_row(logw[i], ll, W[i], new)
            log_ev[i] += inc
            if ok and (every_step or ess[i] < ess_min):
                rows[R] = i
                R += 1
        for r in range(R):  # pass 2: the resampled rows' uniforms, in the step loop's order
            for j in range(N):
                u[r, j] = rng.random()
        for r in range(R):  # pass 3: resample and dither, row by row
            i = rows[r]
            inverse_cdf_row(W[i], u[r], idx, float(r), c, start, hist)
            vdi, sgi, lsdi = vd[i], sg[i], lsd[i]
            for j in range(N):
                a = idx[j]
                t_vd[j] = vdi[a]
                t_sg[j] = sgi[a]
                t_lsd[j] = lsdi[a]
            for j in range(N):
                vdi[j] = t_vd[j]
                sgi[j] = t_sg[j]
                lsdi[j] = t_lsd[j]
            combo = rng.integers(0, n_combo, size=k)  # one array: numba's scalar draw allocates
            top = ancestry_top(idx, logw[i], inv_quantum, k, scratch)
            for m in range(k):  # the offsets from tables (no integer division)
                j = top[m]
                cc = combo[m]
                vdi[j] = _max(vdi[j] + dv_tab[cc], v_floor)
                x = _max(sgi[j] + ds_tab[cc], floor)
                sgi[j] = x
                t_sg[m] = x
            for m in range(k):  # vectorised
                t_lsd[m] = vlog(t_sg[m] * dt2)
            for m in range(k):
                lsdi[top[m]] = t_lsd[m]
            for j in range(N):
                logw[i, j] = neg_log_n
                W[i, j] = inv_n
            ess[i] = float(N)
            n_res[i] += 1
    for i in range(V):
        for j in range(N):
            theta[i, j, 0] = vd[i, j]
            theta[i, j, 1] = sg[i, j]
