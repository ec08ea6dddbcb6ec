"""The paper model's step (PaperModel.loglik) and its dithering of the top particles
(PaperModel.rejuvenate)."""
from __future__ import annotations

import math

import numpy as np

from sumo_pf.jit import nan_max as _max, njit
from sumo_pf.estimation.pf.kernels.ekf import LOG_2PI
from sumo_pf.estimation.pf.kernels.resampling import inverse_cdf, take_rows
from sumo_pf.estimation.pf.kernels.weights import weights_add
from sumo_pf.estimation.pf.vmath import vlog
from sumo_pf.models.idm import EMERGENCY_DECEL, FREE_ROAD_GAP, NUMERICAL_EPS


@njit(cache=True, fastmath=False, error_model="numpy")
def _paper_row(th, eps, row, sdv, fr, lin_fr, vi, g, vl, sn, back, base, inv_2sab, tau, d_min,
               a_max, half_dt2, dt2):  # type: ignore[no-untyped-def]
    """The arithmetic of :func:`paper_step` for one vehicle's N particles ``th`` (N, 2):
    the Gaussian log-density of the next position without its log term to ``row``, the
    density's std to ``sdv``. A function of its own so that LLVM vectorises it (inside
    paper_step's loop, next to the random draws, it stayed scalar); plain min/max, whose
    NaN handling differs from np.clip's only for NaN input, which the invalid rows that
    carry it overwrite. The fused form of :func:`sumo_pf.models.idm.idm_accel_grad`
    (value only: delta = 4, the free road as a flag) followed by the paper's clamps to
    [-EMERGENCY_DECEL, a_max] and v' >= 0."""
    N = row.shape[0]
    for j in range(N):
        vd_raw = th[j, 0]
        sigma = th[j, 1]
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
        sd = sigma * dt2
        z = (sn - x_next) / sd
        row[j] = -0.5 * z * z
        sdv[j] = sd


@njit(cache=True, fastmath=False, error_model="numpy")
def paper_step(theta, s, v, gap, lead_v, s_next, valid, rng, dt, tau, d_min, a_max, b_pref,
               linear, out):  # type: ignore[no-untyped-def]
    """PaperModel.loglik for all particles (theta = v_des, sigma). The acceleration noise
    is drawn here from ``rng`` (numba's Generator runs numpy's own algorithms on the same
    bit generator: the same numbers, in the same C order, as
    ``rng.standard_normal((n_valid, N))`` for the valid rows, at ~3 instead of ~11 ns
    each), a row at a time into a buffer, then the arithmetic (:func:`_paper_row`) and the
    log run as vectorised loops."""
    V, N = out.shape
    inv_2sab = 0.5 / math.sqrt(a_max * b_pref)
    half_dt2 = 0.5 * dt * dt
    dt2 = dt * dt
    eps = np.empty(N)
    sdv = np.empty(N)
    for i in range(V):
        if not valid[i]:  # no draws: only the valid rows draw
            for j in range(N):
                out[i, j] = 0.0
            continue
        for j in range(N):
            eps[j] = rng.standard_normal()
        fr = not math.isfinite(gap[i])
        vi = v[i]
        row = out[i]
        _paper_row(theta[i], eps, row, sdv, fr, linear and fr, vi, _max(FREE_ROAD_GAP if fr else gap[i], NUMERICAL_EPS),
                   lead_v[i], s_next[i], -vi / dt, s[i] + vi * dt, inv_2sab, tau, d_min, a_max,
                   half_dt2, dt2)
        for j in range(N):
            row[j] = row[j] - vlog(sdv[j]) - 0.5 * LOG_2PI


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
def paper_dither_ancestry(theta, rows, idx, parent_logw, inv_quantum, k, v_set, s_set, combo, floor,
                          v_floor):  # type: ignore[no-untyped-def]
    """:func:`paper_dither` when the resampling is known: particle m's ranking key is
    ``rint(parent_logw[r, idx[r, m]] * inv_quantum)`` (model.rank_key, computed here for
    the distinct ancestors only), so only the distinct ancestors need ranking, and only
    the best few of them: the A ancestors are bucketed linearly by key (64 buckets between
    the best key and the worst finite one, -inf in a bucket of its own; a bucket holds only
    keys below those of every earlier bucket), the buckets whose copies first cover k
    particles are sorted, their key groups handed out in order, then one pass over the N
    positions gives out the slots (ties by position). O(N + A) but for an insertion sort
    within the C ancestors of those buckets; the same top-k in the same order as a stable
    argsort of -key (tested). (A heap of the ancestors did the same at ~2.5x the cost: its
    pops are unpredictable branches.) ``combo`` (R, k) indexes the product of ``v_set``
    and ``s_set`` (the m-th top particle of row r gets offsets ``combo[r, m]``).
    One function (~120 lines) because it is one fused pass per row over scratch arrays
    allocated once for all rows."""
    N = idx.shape[1]
    B = 64
    counts = np.zeros(N, dtype=np.int64)
    grp = np.full(N, -1, dtype=np.int64)
    start = np.zeros(N + 2, dtype=np.int64)
    hk = np.empty(N)
    ha = np.empty(N, dtype=np.int64)
    ck = np.empty(N)
    ca = np.empty(N, dtype=np.int64)
    hist = np.zeros(B + 1, dtype=np.int64)
    nb = np.zeros(B + 1, dtype=np.int64)
    off_b = np.zeros(B + 1, dtype=np.int64)
    hb = np.empty(N, dtype=np.int64)
    top = np.empty(k + 1, dtype=np.int64)  # top[k]: the sink of the slot pass
    sel = np.empty(N, dtype=np.int64)
    R = rows.size
    ns = s_set.size
    for r in range(R):
        i = rows[r]
        for m in range(N):
            counts[idx[r, m]] += 1
        A = 0
        for a in range(N):  # branch-free compaction of the distinct ancestors
            hk[A] = np.rint(parent_logw[r, a] * inv_quantum)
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
            M += 1 if grp[idx[r, m]] >= 0 else 0
        for h in range(M):
            m = sel[h]
            gg = grp[idx[r, m]]
            p = start[gg]
            start[gg] = p + 1
            top[p if p < k else k] = m
        for h in range(A):
            counts[ha[h]] = 0
        for h in range(C):
            grp[ca[h]] = -1
        for m in range(k):
            j = top[m]
            c = combo[r, m]
            theta[i, j, 0] = _max(theta[i, j, 0] + v_set[c // ns], v_floor)
            theta[i, j, 1] = _max(theta[i, j, 1] + s_set[c % ns], floor)


@njit(cache=True, fastmath=False, error_model="numpy")
def paper_window(theta, s, v, gap, lead_v, valid, rng, dt, tau, d_min, a_max, b_pref, linear,
                 every_step, ess_min, neg_log_n, k, v_set, s_set, inv_quantum, floor, v_floor,
                 logw, W, ess, log_ev, n_res):  # type: ignore[no-untyped-def]
    """The whole window of the paper's filter in one call (PaperModel.run_window): per step
    :func:`paper_step`, the weight update (kernels.weights.weights_add), multinomial
    resampling of the rows that need it (kernels.resampling.inverse_cdf on their
    normalised weights), the gather and :func:`paper_dither_ancestry` - the same kernels,
    the same random draws in the same order as filter.run's step loop (numba's Generator
    runs numpy's algorithms on the same bit generator), so the same bits; without the
    ~8 Python-level calls and temporaries per step. ``every_step``: resample every valid
    row (the paper), else those whose ESS fell below ``ess_min``. The first step updates
    every row, as Weights.add does while its caches are empty."""
    V, N, _ = theta.shape
    T = s.shape[1]
    ll = np.empty((V, N))
    inc = np.empty(V)
    rows = np.empty(V, dtype=np.int64)
    todo = np.ones(V, dtype=np.bool_)
    s_t = np.empty(V)
    v_t = np.empty(V)
    g_t = np.empty(V)
    l_t = np.empty(V)
    s_n = np.empty(V)
    n_combo = v_set.size * s_set.size
    # the resampled rows' scratch, allocated once for the whole window (views [:R] per step)
    anc_all = np.empty((V, N))
    wr_all = np.empty((V, N))
    u_all = np.empty((V, N))
    idx_all = np.empty((V, N), dtype=np.int64)
    combo_all = np.empty((V, k), dtype=np.int64)
    for t in range(T - 1):
        for i in range(V):
            s_t[i] = s[i, t]
            v_t[i] = v[i, t]
            g_t[i] = gap[i, t]
            l_t[i] = lead_v[i, t]
            s_n[i] = s[i, t + 1]
        paper_step(theta, s_t, v_t, g_t, l_t, s_n, valid[:, t], rng, dt, tau, d_min, a_max, b_pref,
                   linear, ll)
        if t > 0:
            for i in range(V):
                todo[i] = valid[i, t]
        weights_add(logw, ll, inc, W, ess, todo)
        R = 0
        for i in range(V):
            log_ev[i] += inc[i]
            if valid[i, t] and (every_step or ess[i] < ess_min):
                rows[R] = i
                R += 1
        if R == 0:
            continue
        rr = rows[:R]
        anc, Wr, u, idx, combo = anc_all[:R], wr_all[:R], u_all[:R], idx_all[:R], combo_all[:R]
        for r in range(R):
            i = rr[r]
            for j in range(N):
                anc[r, j] = logw[i, j]
                Wr[r, j] = W[i, j]
        for r in range(R):
            for j in range(N):
                u[r, j] = rng.random()
        inverse_cdf(Wr, u, idx)
        take_rows(theta, rr, idx)
        inv_n = 1.0 / N
        for r in range(R):
            i = rr[r]
            for j in range(N):
                logw[i, j] = neg_log_n
                W[i, j] = inv_n
            ess[i] = float(N)
            n_res[i] += 1
        for r in range(R):
            for m in range(k):
                combo[r, m] = rng.integers(0, n_combo)
        paper_dither_ancestry(theta, rr, idx, anc, inv_quantum, k, v_set, s_set, combo, floor, v_floor)
