"""Fused numba kernels for the filter's hot loop, with the numpy code as the fallback.

Why: one step of the default model is ~60 numpy passes over (V, N) arrays, each a trip
through memory; fused per particle it is one pass in registers (measured ~10x). Every
kernel here reproduces the numpy code of :mod:`sumo_pf.pf.model`, :mod:`.weights` and
:mod:`.resampling` operation by operation (same order of floating-point operations where
it matters; tests check agreement to 1e-12 on the same inputs). Kernels never draw random
numbers: the caller draws them from its numpy Generator and passes the arrays in, so the
same seed gives the same numbers whichever path runs.

``ENABLED`` says whether the numba path is used: numba importable and the environment
variable ``SUMO_PF_NUMBA`` not ``0``. :func:`use_numba` switches it (tests, benchmarks).
"""
from __future__ import annotations

import math

import numpy as np

from ..jit import HAVE_NUMBA, WANTED, njit, switch, nan_max as _max, nan_min as _min  # noqa: F401 (HAVE_NUMBA re-exported)

ENABLED: bool = WANTED
path, use_numba = switch(__name__)

EPS = 0.001  # idm.NUMERICAL_EPS
FREE_GAP = 1e6  # idm.FREE_ROAD_GAP
EMERGENCY = 9.0  # idm.EMERGENCY_DECEL
LOG_2PI = float(np.log(2.0 * np.pi))



CAP_DECEL = 1.5  # model.CAP_DECEL_FLOOR: IDM's minNextSpeed floor above v_des
INV_SQRT_2PI = float(1.0 / np.sqrt(2.0 * np.pi))
TAIL = 7.5  # model.CLIP_TAIL
SQRT1_2 = math.sqrt(0.5)


# --------------------------------------------------------------------------- models
@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _clipped_moments(mu, s, lo, hi):  # type: ignore[no-untyped-def]
    """model.clipped_normal_moments for one particle (same operations): mean, variance,
    P(below lo), P(inside), P(above hi) of clip(N(mu, s^2), lo, hi)."""
    inv_s = 1.0 / s
    al = (lo - mu) * inv_s
    be = (hi - mu) * inv_s
    pa = 0.0
    Pa = 0.0
    pb = 0.0
    Qb = 0.0
    if al > -TAIL:  # a clamp TAIL standard deviations away weighs nothing: skip the calls
        pa = INV_SQRT_2PI * math.exp(-0.5 * al * al)
        Pa = 0.5 * math.erfc(-al * SQRT1_2)
    if be < TAIL:
        pb = INV_SQRT_2PI * math.exp(-0.5 * be * be)
        Qb = 0.5 * math.erfc(be * SQRT1_2)
    pin = (1.0 - Pa) - Qb
    c = _min(_max(0.0, al), be)
    da = al - c
    db = be - c
    m1 = da * Pa + db * Qb + (pa - pb) - c * pin
    m2 = da * da * Pa + db * db * Qb + pin * (1.0 + c * c) + (al - 2.0 * c) * pa - (be - 2.0 * c) * pb
    var = _max(m2 - m1 * m1, 0.0)
    return mu + s * (c + m1), (s * s) * var, Pa, pin, Qb


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _ekf_params(th, col, fixed, pk):  # type: ignore[no-untyped-def]
    """The per-particle constants of the EKF step from ``th`` (N, P) into ``pk`` (8, N):
    v_des (floored), tau, d_min, a_max, 1 / (2 sqrt(a_max b_pref)), 1 / v_des, sigma,
    -max(b_pref, 1.5) (the deceleration floor of SUMO's v_des cap).
    Why: a window re-run computes them once instead of once a step (same values), and
    the step loop then reads contiguous rows instead of gathering theta columns."""
    N = th.shape[0]
    c0, c1, c2, c3, c4, c5 = col[0], col[1], col[2], col[3], col[4], col[5]
    f0, f1, f2, f3, f4, f5 = fixed[0], fixed[1], fixed[2], fixed[3], fixed[4], fixed[5]
    for j in range(N):
        v_des = _max(EPS, (th[j, c0] if c0 >= 0 else f0))
        a_max = (th[j, c3] if c3 >= 0 else f3)
        b_pref = (th[j, c4] if c4 >= 0 else f4)
        sigma = (th[j, c5] if c5 >= 0 else f5)
        pk[0, j] = v_des
        pk[1, j] = (th[j, c1] if c1 >= 0 else f1)
        pk[2, j] = (th[j, c2] if c2 >= 0 else f2)
        pk[3, j] = a_max
        pk[4, j] = 0.5 / math.sqrt(a_max * b_pref)
        pk[5, j] = 1.0 / v_des
        pk[6, j] = sigma
        pk[7, j] = -_max(b_pref, CAP_DECEL)


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _ekf_row(pk, mx, mv, pxx, pxv, pvv, rr, fr, lb, vl, sn, ok, dt, out, sv):  # type: ignore[no-untyped-def]
    """One EKF step of one vehicle's N particles (``pk`` from :func:`_ekf_params`, the
    latent (N,) arrays updated in place, log-likelihoods to ``out`` (N,)): the body shared
    by :func:`kalman_step` (one step, all vehicles) and :func:`kalman_window` (all steps)."""
    N = mx.shape[0]
    h2 = 0.5 * dt * dt
    inv_dt = 1.0 / dt
    for j in range(N):
        v_des = pk[0, j]
        tau = pk[1, j]
        d_min = pk[2, j]
        a_max = pk[3, j]
        inv_2sab = pk[4, j]
        inv_vd = pk[5, j]
        sig = pk[6, j]
        b_min = pk[7, j]
        x = mx[j]
        v = mv[j]
        v_pred = v_des if fr else vl
        dv = v - v_pred
        dyn = dv * inv_2sab
        dyn += tau
        dyn *= v
        pos = 1.0 if dyn > 0.0 else 0.0
        dyn = _max(dyn, 0.0)
        s_star = dyn + (0.0 if fr else d_min)
        g = FREE_GAP if fr else lb - x
        g = _max(g, EPS)
        inv_g = 1.0 / g
        ratio = s_star * inv_g
        rv = v * inv_vd
        rv2 = rv * rv
        acc = rv2 * rv2
        acc += ratio * ratio
        acc = 1.0 - acc
        acc *= a_max
        ds = (v + dv) * inv_2sab
        ds += tau
        ds *= pos
        two_r_over_g = 2.0 * ratio * inv_g
        dadv = rv2 * rv * (-4.0) * inv_vd
        dadv -= two_r_over_g * ds
        dadv *= a_max
        dadg = two_r_over_g * ratio
        dadg *= a_max
        dadg *= 0.0 if fr else 1.0
        # SUMO's clamps act on the noisy acceleration (model.sumo_accel_limits)
        back = -v * inv_dt
        lo = _max(-EMERGENCY, back)
        dlo = -inv_dt if back > -EMERGENCY else 0.0
        cap = (v_des - v) * inv_dt
        hi = _min(a_max, _max(cap, b_min))
        dhi = -inv_dt if (cap < a_max and cap > b_min) else 0.0
        acc, q, p_lo, p_in, p_hi = _clipped_moments(acc, sig, lo, hi)
        dadv = dadv * p_in + dlo * p_lo + dhi * p_hi
        dadg = dadg * p_in
        f11 = 1.0 - h2 * dadg
        f12 = dt + h2 * dadv
        f21 = -dt * dadg
        f22 = 1.0 + dt * dadv
        x += v * dt
        x += acc * h2
        v += acc * dt
        v = _max(v, 0.0)
        a11 = pxx[j]
        a12 = pxv[j]
        a22 = pvv[j]
        nxx = f11 * f11 * a11 + 2.0 * f11 * f12 * a12 + f12 * f12 * a22 + q * (h2 * h2)
        nxv = f11 * f21 * a11 + (f11 * f22 + f12 * f21) * a12 + f12 * f22 * a22 + q * (h2 * dt)
        nvv = f21 * f21 * a11 + 2.0 * f21 * f22 * a12 + f22 * f22 * a22 + q * (dt * dt)
        S = nxx + rr
        inv_S = 1.0 / S
        innov = sn - x
        out[j] = innov * innov * inv_S
        sv[j] = S
        kx = nxx * inv_S
        kv = nxv * inv_S
        mx[j] = x + kx * innov
        mv[j] = v + kv * innov
        r_over_s = rr * inv_S
        pxx[j] = nxx * r_over_s
        pxv[j] = nxv * r_over_s
        pvv[j] = nvv - kv * nxv
    # the log in a loop of its own, so the loop above has no call and can be
    # vectorised (same operations in the same order)
    for j in range(N):
        ll = out[j]
        ll += math.log(sv[j])
        ll += LOG_2PI
        ll *= -0.5
        out[j] = ll if ok else 0.0


@njit(cache=True, fastmath=False, error_model="numpy")
def kalman_step(theta, col, fixed, mx, mv, pxx, pxv, pvv, r2, free, lead_back, lead_v,
                s_next, valid, dt, out):  # type: ignore[no-untyped-def]
    """One EKF step of KalmanIDMModel.loglik for all particles; updates the latent state
    in place and writes the log-likelihoods to ``out``. ``col[k]`` is the theta column of
    parameter k of (v_des, tau, d_min, a_max, b_pref, sigma), or -1 = ``fixed[k]``."""
    V, N = mx.shape
    sv = np.empty(N)
    pk = np.empty((8, N))
    for i in range(V):
        _ekf_params(theta[i], col, fixed, pk)
        _ekf_row(pk, mx[i], mv[i], pxx[i], pxv[i], pvv[i], r2[i], free[i],
                 lead_back[i], lead_v[i], s_next[i], valid[i], dt, out[i], sv)


@njit(cache=True, fastmath=False, error_model="numpy")
def kalman_window(theta, rows, col, fixed, r2, pvv0, s, v, present, step_valid, free,
                  lead_back, lead_v, dt, t_end, ll, mx, mv, pxx, pxv, pvv):  # type: ignore[no-untyped-def]
    """KalmanIDMModel over steps 0..t_end from the start of the data, for particles
    ``theta`` (R, N, P) of vehicles ``rows`` of the (V, T) observation arrays: ``ll``
    (R, N) = the sum of the step log-likelihoods (added in step order, as a Python loop of
    :func:`kalman_step` calls would), the final latent state to ``mx``..``pvv`` (R, N).
    Why: the final resample-move re-scores whole windows; one call per window with the
    latent state in L1-sized row buffers replaces T calls over (R, N) arrays, the latent
    (re)starts and the ``obs.subset`` copies."""
    R, N = ll.shape
    out = np.empty(N)
    sv = np.empty(N)
    pk = np.empty((8, N))
    for r in range(R):
        i = rows[r]
        _ekf_params(theta[r], col, fixed, pk)
        rr = r2[r]
        lr = ll[r]
        xr, vr, ar, br, cr = mx[r], mv[r], pxx[r], pxv[r], pvv[r]
        for j in range(N):
            lr[j] = 0.0
            xr[j] = 0.0
            vr[j] = 0.0
            ar[j] = 0.0
            br[j] = 0.0
            cr[j] = 0.0
        for t in range(t_end + 1):
            if present[i, t] and not (t > 0 and step_valid[i, t - 1]):
                # (re)start the latent state at the observation (KalmanIDMModel.loglik)
                s0 = s[i, t]
                v0 = v[i, t]
                p0 = pvv0[r]
                for j in range(N):
                    xr[j] = s0
                    vr[j] = v0
                    ar[j] = rr
                    br[j] = 0.0
                    cr[j] = p0
            _ekf_row(pk, xr, vr, ar, br, cr, rr, free[i, t], lead_back[i, t],
                     lead_v[i, t], s[i, t + 1], step_valid[i, t], dt, out, sv)
            for j in range(N):
                lr[j] += out[j]


@njit(cache=True, fastmath=False, error_model="numpy")
def paper_step(theta, s, v, gap, lead_v, s_next, valid, eps, dt, tau, d_min, a_max, b_pref,
               linear, out):  # type: ignore[no-untyped-def]
    """PaperModel.loglik for all particles (theta = v_des, sigma; ``eps`` the sampled
    standard normals of the acceleration noise)."""
    V, N = eps.shape
    inv_2sab = 0.5 / math.sqrt(a_max * b_pref)
    half_dt2 = 0.5 * dt * dt
    dt2 = dt * dt
    for i in range(V):
        fr = not math.isfinite(gap[i])
        vi = v[i]
        base = s[i] + vi * dt
        g = _max(FREE_GAP if fr else gap[i], EPS)
        vl = lead_v[i]
        sn = s_next[i]
        ok = valid[i]
        back = -vi / dt
        for j in range(N):
            vd_raw = theta[i, j, 0]
            sigma = theta[i, j, 1]
            v_des = _max(EPS, vd_raw)
            v_pred = v_des if fr else vl
            dyn = (vi - v_pred) * inv_2sab
            dyn += tau
            dyn *= vi
            dyn = _max(dyn, 0.0)
            s_star = dyn + (0.0 if fr else d_min)
            ratio = s_star / g
            rv = vi / v_des
            rv2 = rv * rv
            acc = rv2 * rv2
            acc += ratio * ratio
            acc = (1.0 - acc) * a_max
            if linear and fr:
                acc = vd_raw - vi
            acc += sigma * eps[i, j]
            acc = _min(_max(acc, -EMERGENCY), a_max)
            acc = _max(acc, back)
            x_next = base + half_dt2 * acc
            sd = sigma * dt2
            z = (sn - x_next) / sd
            ll = -0.5 * z * z - math.log(sd) - 0.5 * LOG_2PI
            out[i, j] = ll if ok else 0.0


# --------------------------------------------------------------------------- weights
@njit(cache=True, fastmath=False, error_model="numpy")
def weights_add(logw, loglik, inc, W, ess):  # type: ignore[no-untyped-def]
    """Weights.add: multiply by exp(loglik), renormalise rows, write the log increments;
    also the normalised weights ``W`` and ``ess`` of the result from the same
    exponentials (one exp per particle instead of three)."""
    V, N = logw.shape
    new = np.empty(N)
    for i in range(V):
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
        tot = 0.0
        for j in range(N):
            e = math.exp(new[j] - ms)
            W[i, j] = e
            tot += e
        out = math.log(tot) + ms if tot > 0.0 else -np.inf
        inc[i] = out
        if math.isfinite(out):
            inv = 1.0 / tot
            s2 = 0.0
            for j in range(N):
                logw[i, j] = new[j] - out
                w = W[i, j] * inv
                W[i, j] = w
                s2 += w * w
            ess[i] = 1.0 / s2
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


# --------------------------------------------------------------------------- resampling
@njit(cache=True, fastmath=False, error_model="numpy")
def inverse_cdf(W, u, out):  # type: ignore[no-untyped-def]
    """resampling._inverse_cdf with the same row-offset arithmetic (so the same indices),
    but a binary search within each row instead of one over all rows."""
    V, N = W.shape
    M = u.shape[1]
    c = np.empty(N)
    start = np.empty(N, dtype=np.int64)
    hist = np.empty(N + 1, dtype=np.int64)
    for i in range(V):
        acc = 0.0
        for j in range(N):
            acc += W[i, j]
            c[j] = acc
        last = c[N - 1]
        off = float(i)
        for j in range(N):
            c[j] = c[j] / last + off
        # bucket start indices (first j whose bucket is >= b), so each query walks a few
        # entries instead of a branchy binary search; the walk makes the result exact
        # whatever the guess, so the buckets come from a branch-free histogram (the
        # exact "while c[j] <= edge" loop mispredicted once per bucket)
        for b in range(N + 1):
            hist[b] = 0
        for j in range(N):
            bj = int((c[j] - off) * N)
            bj = 0 if bj < 0 else (N if bj > N else bj)
            hist[bj] += 1
        acc_n = 0
        for b in range(N):
            start[b] = acc_n
            acc_n += hist[b]
        for k in range(M):
            q = u[i, k] + off
            b = int((q - off) * N)
            b = 0 if b < 0 else (N - 1 if b > N - 1 else b)
            lo = start[b]
            while lo > 0 and c[lo - 1] > q:
                lo -= 1
            while lo < N and c[lo] <= q:  # first index with c > q (side="right")
                lo += 1
            out[i, k] = min(lo, N - 1)


@njit(cache=True, fastmath=False, error_model="numpy")
def take_rows(arr, rows, idx):  # type: ignore[no-untyped-def]
    """arr[rows] = take_along_axis(arr[rows], idx, axis=1) for (V, N) or (V, N, P) arrays
    (given as (V, N, P); P = 1 for 2-d)."""
    P = arr.shape[2]
    tmp = np.empty((idx.shape[1], P))
    for r in range(rows.size):
        i = rows[r]
        for k in range(idx.shape[1]):
            for p in range(P):
                tmp[k, p] = arr[i, idx[r, k], p]
        for k in range(idx.shape[1]):
            for p in range(P):
                arr[i, k, p] = tmp[k, p]


# --------------------------------------------------------------------------- moves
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
def paper_dither(theta, rows, anc_logw, k, dv, dsig, floor):  # type: ignore[no-untyped-def]
    """PaperModel.rejuvenate: the top ``k`` particles of each row by ancestor weight (stable
    ties) get the offsets ``dv``/``dsig`` (R, k), sigma floored."""
    cand = np.empty(k, dtype=np.int64)
    top = np.empty(k, dtype=np.int64)
    for r in range(rows.size):
        i = rows[r]
        _top_k_by_selection(-anc_logw[r], k, cand, top)
        for m in range(k):
            j = top[m]
            theta[i, j, 0] = theta[i, j, 0] + dv[r, m]
            theta[i, j, 1] = _max(theta[i, j, 1] + dsig[r, m], floor)


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _sift_down(hk, ha, start, n):  # type: ignore[no-untyped-def]
    """Max-heap (keys ``hk``, payload ``ha``) sift-down of position ``start`` in ``[0, n)``."""
    pos = start
    key = hk[pos]
    val = ha[pos]
    while True:
        c = 2 * pos + 1
        if c >= n:
            break
        if c + 1 < n and hk[c + 1] > hk[c]:
            c += 1
        if hk[c] > key:
            hk[pos] = hk[c]
            ha[pos] = ha[c]
            pos = c
        else:
            break
    hk[pos] = key
    ha[pos] = val


@njit(cache=True, fastmath=False, error_model="numpy")
def paper_dither_ancestry(theta, rows, idx, parent_logw, inv_quantum, k, dv, dsig, floor):  # type: ignore[no-untyped-def]
    """:func:`paper_dither` when the resampling is known: particle m's ranking key is
    ``rint(parent_logw[r, idx[r, m]] * inv_quantum)`` (model.rank_key, computed here for
    the distinct ancestors only), so only the distinct ancestors need ranking, and only
    the best few of them: a max-heap over the A ancestors pops key groups (all ancestors
    of one key) until they cover k particles, then one pass over the N positions hands
    out the slots (ties by position). O(N + A + G log A) for G popped ancestors instead of
    a sort; the same top-k in the same order as a stable argsort of -key (tested)."""
    N = idx.shape[1]
    counts = np.zeros(N, dtype=np.int64)
    grp = np.full(N, -1, dtype=np.int64)
    start = np.zeros(N + 2, dtype=np.int64)
    hk = np.empty(N)
    ha = np.empty(N, dtype=np.int64)
    top = np.empty(k + 1, dtype=np.int64)  # top[k]: the sink of the slot pass
    for r in range(rows.size):
        i = rows[r]
        for m in range(N):
            counts[idx[r, m]] += 1
        A = 0
        for a in range(N):
            if counts[a] > 0:
                hk[A] = np.rint(parent_logw[r, a] * inv_quantum)
                ha[A] = a
                A += 1
        for h in range(A // 2 - 1, -1, -1):  # heapify
            _sift_down(hk, ha, h, A)
        n = A
        covered = 0
        g = -1
        prev = 0.0
        while n > 0:
            key = hk[0]
            if g >= 0 and key != prev and covered >= k:
                break  # the last group is complete
            a = ha[0]
            n -= 1  # pop the max
            hk[0] = hk[n]
            ha[0] = ha[n]
            _sift_down(hk, ha, 0, n)
            if g < 0 or key != prev:
                g += 1
                start[g] = covered
                prev = key
            grp[a] = g
            covered += counts[a]
        # slots in (group, position) order; branch-free (the branches mispredicted: 4 us
        # a row): positions outside the top groups go to group g + 1, whose slots start
        # at k, and every slot >= k lands in the sink top[k]
        start[g + 1] = k
        for m in range(N):
            h = grp[idx[r, m]]
            h = h if h >= 0 else g + 1
            p = start[h]
            start[h] = p + 1
            top[p if p < k else k] = m
        for m in range(N):
            a = idx[r, m]
            counts[a] = 0
            grp[a] = -1
        for m in range(k):
            j = top[m]
            theta[i, j, 0] = theta[i, j, 0] + dv[r, m]
            theta[i, j, 1] = _max(theta[i, j, 1] + dsig[r, m], floor)


@njit(cache=True, fastmath=False, error_model="numpy")
def liu_west(theta, rows, lo, hi, a, eps):  # type: ignore[no-untyped-def]
    """KalmanIDMModel.rejuvenate (Liu-West in logit space) for ``rows``; ``eps`` (R, N, P);
    ``lo``/``hi`` (R, P): the prior box of each row."""
    N = theta.shape[1]
    P = theta.shape[2]
    z = np.empty((N, P))
    dz = np.empty((N, P))
    zbar = np.empty(P)
    cov = np.empty((P, P))
    L = np.zeros((P, P))
    b = math.sqrt(1.0 - a * a)
    for r in range(rows.size):
        i = rows[r]
        for p in range(P):
            zbar[p] = 0.0
        for j in range(N):
            for p in range(P):
                th = theta[i, j, p]
                if j > 0 and th == theta[i, j - 1, p]:
                    # a copy of its neighbour (systematic resampling puts an ancestor's
                    # copies side by side): the same logit, without the log
                    zz = z[j - 1, p]
                else:
                    q = (th - lo[r, p]) / (hi[r, p] - lo[r, p])
                    q = _min(_max(q, 1e-12), 1.0 - 1e-12)
                    zz = math.log(q / (1.0 - q))  # logit with one log (numpy: log(q) - log1p(-q))
                z[j, p] = zz
                zbar[p] += zz
        for p in range(P):
            zbar[p] /= N
        for j in range(N):  # centred once
            for p in range(P):
                dz[j, p] = z[j, p] - zbar[p]
        for p in range(P):
            for s in range(p + 1):  # symmetric: the lower triangle is all Cholesky reads
                acc = 0.0
                for j in range(N):
                    acc += dz[j, p] * dz[j, s]
                cov[p, s] = acc / N + (1e-9 if p == s else 0.0)
        for p in range(P):  # Cholesky, lower
            for s in range(p + 1):
                acc = cov[p, s]
                for m in range(s):
                    acc -= L[p, m] * L[s, m]
                if p == s:
                    L[p, p] = math.sqrt(acc) if acc > 0.0 else np.nan
                else:
                    L[p, s] = acc / L[s, s]
        for j in range(N):
            for p in range(P):
                le = 0.0
                for s in range(p + 1):
                    le += L[p, s] * eps[r, j, s]
                zn = a * z[j, p] + (1.0 - a) * zbar[p] + b * le
                # expit as 1/(1 + e^-z): equal to numpy's 0.5 (1 + tanh(z/2)) up to round-off,
                # and libm's exp is ~2x cheaper than its tanh (measured 8 vs 15 ns)
                theta[i, j, p] = lo[r, p] + (1.0 / (1.0 + math.exp(-zn))) * (hi[r, p] - lo[r, p])
