"""The default model's EKF step (KalmanIDMModel.loglik) and its whole-window re-run
(KalmanIDMModel.score), fused per particle (see :mod:`sumo_pf.estimation.pf.kernels`)."""
from __future__ import annotations

import math

import numpy as np

from sumo_pf.jit import nan_max as _max, nan_min as _min, njit
from sumo_pf.estimation.pf.vmath import phi_q_near, vlog
from sumo_pf.models.idm import CAP_DECEL_FLOOR, EMERGENCY_DECEL, FREE_ROAD_GAP, NUMERICAL_EPS

LOG_2PI = float(np.log(2.0 * np.pi))
#: a clamp more than this many standard deviations away is ignored (its probability, 3e-14,
#: and its pdf are taken as 0): the lower clamp (emergency braking, no reversing) is that
#: far for nearly every particle at highway speed, and :func:`_ekf_row` then skips its
#: normal tail for the whole row
CLIP_TAIL = 7.5


@njit(cache=True, fastmath=False, error_model="numpy")
def ekf_params(th, col, fixed, pk):  # type: ignore[no-untyped-def]
    """The per-particle constants of the EKF step from ``th`` (N, P) into ``pk`` (PK_ROWS, N):
    v_des (floored), tau, d_min, a_max, 1 / (2 sqrt(a_max b_pref)), 1 / v_des, sigma,
    -max(b_pref, idm.CAP_DECEL_FLOOR) (the deceleration floor of SUMO's v_des cap), and
    row 8: 1.0 = SUMO's upper clamps (a_max, the v_des cap) apply to the noisy
    acceleration, 0.0 = they do not (``likelihood="plain"``: ``fixed[6]``, default 1;
    ``likelihood="auto"``: ``col[6]`` is the theta column of the particle's clamp
    auxiliary u, clamped iff u > ``fixed[7]``).
    Why: a window re-run computes them once instead of once a step (same values), and
    the step loop then reads contiguous rows instead of gathering theta columns. One
    loop per constant (estimated: a theta column; fixed: a fill), so every loop is
    branch-free and vectorised; b_pref passes through row 7."""
    N = th.shape[0]
    for k, row in ((0, 0), (1, 1), (2, 2), (3, 3), (4, 7), (5, 6)):
        c = col[k]
        out = pk[row]
        if c >= 0:
            for j in range(N):
                out[j] = th[j, c]
        else:
            f = fixed[k]
            for j in range(N):
                out[j] = f
    v_des = pk[0]
    a_max = pk[3]
    b_pref = pk[7]
    for j in range(N):
        vd = _max(NUMERICAL_EPS, v_des[j])
        v_des[j] = vd
        pk[4, j] = 0.5 / math.sqrt(a_max[j] * b_pref[j])
        pk[5, j] = 1.0 / vd
        b_pref[j] = -_max(b_pref[j], CAP_DECEL_FLOOR)
    cc = col[6] if col.shape[0] > 6 else -1
    if cc >= 0:  # likelihood "auto": each particle's own clamp indicator (model.CLAMP)
        thr = fixed[7]
        for j in range(N):
            pk[8, j] = 1.0 if th[j, cc] > thr else 0.0
    else:
        upper = fixed[6] if fixed.shape[0] > 6 else 1.0
        for j in range(N):
            pk[8, j] = upper


#: the upper clamp of the plain likelihood: finite, so that the clipped Gaussian's moments
#: stay exact (their tail terms are 0 * finite, never 0 * inf)
UNCLAMPED_HI = 1e6
#: rows of the (PK_ROWS, N) per-particle constants of :func:`ekf_params`
PK_ROWS = 9
#: rows of the (EKF_BUF, N) scratch of :func:`_ekf_row`
EKF_BUF = 12


@njit(cache=True, fastmath=False, error_model="numpy")
def _ekf_row(pk, mx, mv, pxx, pxv, pvv, rr, fr, lb, vl, sn, ok, dt, out, buf):  # type: ignore[no-untyped-def]
    """One EKF step of one vehicle's N particles (``pk`` from :func:`ekf_params`, the
    latent (N,) arrays updated in place, log-likelihoods to ``out`` (N,), ``buf``
    (EKF_BUF, N) scratch): the body shared by :func:`kalman_step` (one step, all vehicles)
    and :func:`window_row` (all steps).

    The fused form of :func:`sumo_pf.models.idm.idm_accel_grad` (the IDM and its
    gradient) and :func:`sumo_pf.models.idm.sumo_accel_limits` (SUMO's clamps), followed by
    the moments of the clipped Gaussian and the EKF predict/update: the operations of the
    numpy formulation in ``tests/reference/pf_numpy.py``, reordered only where the result
    stays the same to round-off (tests/pf/test_kernels.py, 1e-12).

    Why it is five loops: as one loop its ~250 operations per particle form one long
    dependency chain (two exponentials, a rational function, a log), so the CPU could not
    overlap particles and ran ~50 ns per particle. Split, every loop is short, call-free
    (vmath's inline exp, log and normal tail) and vectorised by LLVM, and the lower
    clamp's normal tail, which matters only near a standstill or in a hard stop, runs only
    for rows that have a particle within CLIP_TAIL standard deviations of it: ~11 ns. It
    stays one function (~150 lines) because it is one fused kernel: the five loops run in
    sequence over the same row's scratch buffers."""
    N = mx.shape[0]
    h2 = 0.5 * dt * dt
    inv_dt = 1.0 / dt
    b_acc = buf[0]
    b_dadv = buf[1]
    b_dadg = buf[2]
    b_al = buf[3]
    b_be = buf[4]
    b_pa = buf[5]
    b_Pa = buf[6]
    b_pb = buf[7]
    b_Qb = buf[8]
    b_dlo = buf[9]
    b_dhi = buf[10]
    b_S = buf[11]
    any_lo = False
    for j in range(N):  # 1. idm.idm_accel_grad and idm.sumo_accel_limits
        v_des = pk[0, j]
        tau = pk[1, j]
        d_min = pk[2, j]
        a_max = pk[3, j]
        inv_2sab = pk[4, j]
        inv_vd = pk[5, j]
        sig = pk[6, j]
        b_min = pk[7, j]
        upper = pk[8, j] > 0.5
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
        g = FREE_ROAD_GAP if fr else lb - x
        g = _max(g, NUMERICAL_EPS)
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
        back = -v * inv_dt
        lo = _max(-EMERGENCY_DECEL, back)
        b_dlo[j] = -inv_dt if back > -EMERGENCY_DECEL else 0.0
        cap = (v_des - v) * inv_dt
        hi = _min(a_max, _max(cap, b_min)) if upper else UNCLAMPED_HI
        b_dhi[j] = -inv_dt if (upper and cap < a_max and cap > b_min) else 0.0
        inv_s = 1.0 / sig
        al = (lo - acc) * inv_s
        b_al[j] = al
        b_be[j] = (hi - acc) * inv_s
        b_acc[j] = acc
        b_dadv[j] = dadv
        b_dadg[j] = dadg
        any_lo |= al > -CLIP_TAIL
    # 2. the normal tails at the clamps; a clamp CLIP_TAIL standard deviations away weighs nothing
    for j in range(N):
        be = b_be[j]
        pdf, tail = phi_q_near(be)
        b_pb[j] = pdf if be < CLIP_TAIL else 0.0
        b_Qb[j] = tail if be < CLIP_TAIL else 0.0
    if any_lo:
        for j in range(N):
            al = b_al[j]
            pdf, tail = phi_q_near(-al)  # phi(al) and P(Z < al)
            b_pa[j] = pdf if al > -CLIP_TAIL else 0.0
            b_Pa[j] = tail if al > -CLIP_TAIL else 0.0
    else:
        for j in range(N):
            b_pa[j] = 0.0
            b_Pa[j] = 0.0
    for j in range(N):  # 3. moments of the clipped Gaussian, EKF predict and update
        sig = pk[6, j]
        al = b_al[j]
        be = b_be[j]
        pa = b_pa[j]
        Pa = b_Pa[j]
        pb = b_pb[j]
        Qb = b_Qb[j]
        # the clipped Gaussian's moments (the same operations as the oracle's)
        pin = (1.0 - Pa) - Qb
        c = _min(_max(0.0, al), be)
        da = al - c
        db = be - c
        m1 = da * Pa + db * Qb + (pa - pb) - c * pin
        m2 = da * da * Pa + db * db * Qb + pin * (1.0 + c * c) + (al - 2.0 * c) * pa - (be - 2.0 * c) * pb
        var = _max(m2 - m1 * m1, 0.0)
        acc = b_acc[j] + sig * (c + m1)
        q = (sig * sig) * var
        dadv = b_dadv[j] * pin + b_dlo[j] * Pa + b_dhi[j] * Qb
        dadg = b_dadg[j] * pin
        f11 = 1.0 - h2 * dadg
        f12 = dt + h2 * dadv
        f21 = -dt * dadg
        f22 = 1.0 + dt * dadv
        x = mx[j]
        v = mv[j]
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
        b_S[j] = S
        kx = nxx * inv_S
        kv = nxv * inv_S
        mx[j] = x + kx * innov
        mv[j] = v + kv * innov
        r_over_s = rr * inv_S
        pxx[j] = nxx * r_over_s
        pxv[j] = nxv * r_over_s
        pvv[j] = nvv - kv * nxv
    for j in range(N):  # 4. the Gaussian log-density of the innovation
        ll = out[j]
        ll += vlog(b_S[j])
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
    buf = np.empty((EKF_BUF, N))
    pk = np.empty((PK_ROWS, N))
    for i in range(V):
        if not valid[i]:  # weighs nothing; the latent state is left as it is (it restarts
            for j in range(N):  # at the vehicle's next valid step)
                out[i, j] = 0.0
            continue
        ekf_params(theta[i], col, fixed, pk)
        _ekf_row(pk, mx[i], mv[i], pxx[i], pxv[i], pvv[i], r2[i], free[i],
                 lead_back[i], lead_v[i], s_next[i], True, dt, out[i], buf)


#: valid steps between two checks of :func:`window_row`'s Metropolis bound
BOUND_EVERY = 4
#: slack of that bound, per step and relative (round-off of the sums, of vlog and of a
#: predicted variance a few ulp below the measurement variance): the bound is only used
#: to drop particles it rejects by far more than this
BOUND_SLACK = 1e-9


@njit(cache=True, fastmath=False, error_model="numpy")
def window_row(pk, i, rr, p0, s, v, present, step_valid, free, lead_back, lead_v, dt, t_end,
                lr, xr, vr, ar, br, cr, out, buf, thresh=None):  # type: ignore[no-untyped-def]
    """Steps 0..t_end of vehicle ``i`` from the start of the data for the N particles of
    ``pk`` (:func:`ekf_params`): ``lr`` = the summed log-likelihoods (in step order),
    ``xr``..``cr`` = the final latent state; ``out`` (N,) and ``buf`` (EKF_BUF, N) are
    scratch.

    ``thresh`` (N,), for a Metropolis sweep (moves.kalman_mh): particle j is only needed
    if its ``lr[j]`` may exceed ``thresh[j]`` (log u + the current log-likelihood - the
    prior ratio: below it the proposal is rejected). No step's log-likelihood exceeds
    -(log r^2 + log 2 pi) / 2 (the predicted variance is at least the measurement
    variance r^2), so every :data:`BOUND_EVERY` valid steps the particles that cannot reach
    their threshold even with that bound on every remaining step are dropped from the
    re-run (compacted away when they are at least an eighth of those left), and get
    ``lr = -inf`` (rejected; their latent state is NaN). The others run the same
    operations in the same order, so every acceptance is the same as without
    ``thresh``. Why: in the final sweeps about a quarter of the particle-steps belong to
    proposals that the data have already rejected (tools/perf_filter.py)."""
    N = lr.shape[0]
    # the particles still run, compacted at the front: constants, state, sums, thresholds
    pw = np.empty((PK_ROWS, N))
    for k in range(PK_ROWS):
        for j in range(N):
            pw[k, j] = pk[k, j]
    lw = np.zeros(N)
    xw = np.zeros(N)
    vw = np.zeros(N)
    aw = np.zeros(N)
    bw = np.zeros(N)
    cw = np.zeros(N)
    tw = np.empty(N)
    ix = np.arange(N)
    bounded = thresh is not None
    n_left = 0
    if bounded:
        for j in range(N):
            tw[j] = thresh[j]
        for t in range(t_end + 1):
            n_left += 1 if step_valid[i, t] else 0
    top = -0.5 * (math.log(rr) + LOG_2PI) + BOUND_SLACK if rr > 0.0 else np.inf
    M = N
    since = 0
    for t in range(t_end + 1):
        if present[i, t] and not (t > 0 and step_valid[i, t - 1]):
            # (re)start the latent state at the observation (KalmanIDMModel.loglik)
            s0 = s[i, t]
            v0 = v[i, t]
            for j in range(M):
                xw[j] = s0
                vw[j] = v0
                aw[j] = rr
                bw[j] = 0.0
                cw[j] = p0
        if not step_valid[i, t]:
            continue  # weighs nothing, and the latent state restarts at the next valid step
        _ekf_row(pw, xw[:M], vw[:M], aw[:M], bw[:M], cw[:M], rr, free[i, t], lead_back[i, t],
                 lead_v[i, t], s[i, t + 1], True, dt, out[:M], buf)
        for j in range(M):
            lw[j] += out[j]
        if not bounded:
            continue
        n_left -= 1
        since += 1
        if since < BOUND_EVERY or n_left == 0 or M == 0:
            continue
        since = 0
        rest = n_left * top
        n_out = 0
        for j in range(M):  # vectorised count
            x = lw[j] + rest
            n_out += 1 if x + BOUND_SLACK * (abs(x) + abs(tw[j]) + 1.0) < tw[j] else 0
        if 8 * n_out < M:
            continue
        m = 0
        for j in range(M):  # stable compaction of the particles kept
            x = lw[j] + rest
            if not (x + BOUND_SLACK * (abs(x) + abs(tw[j]) + 1.0) < tw[j]):
                for k in range(PK_ROWS):
                    pw[k, m] = pw[k, j]
                lw[m] = lw[j]
                xw[m] = xw[j]
                vw[m] = vw[j]
                aw[m] = aw[j]
                bw[m] = bw[j]
                cw[m] = cw[j]
                tw[m] = tw[j]
                ix[m] = ix[j]
                m += 1
        M = m
    for j in range(N):
        lr[j] = -np.inf
        xr[j] = np.nan
        vr[j] = np.nan
        ar[j] = np.nan
        br[j] = np.nan
        cr[j] = np.nan
    for m in range(M):
        j = ix[m]
        lr[j] = lw[m]
        xr[j] = xw[m]
        vr[j] = vw[m]
        ar[j] = aw[m]
        br[j] = bw[m]
        cr[j] = cw[m]


@njit(cache=True, fastmath=False, error_model="numpy")
def kalman_window(theta, rows, col, fixed, r2, pvv0, s, v, present, step_valid, free,
                  lead_back, lead_v, dt, t_end, ll, mx, mv, pxx, pxv, pvv):  # type: ignore[no-untyped-def]
    """KalmanIDMModel over steps 0..t_end from the start of the data, for particles
    ``theta`` (R, N, P) of vehicles ``rows`` of the (V, T) observation arrays: ``ll``
    (R, N) = the sum of the step log-likelihoods (added in step order, as a Python loop of
    :func:`kalman_step` calls would), the final latent state to ``mx``..``pvv`` (R, N).
    Why: the final resample-move re-scores whole windows; one call per window with the
    latent state in L1-sized row buffers replaces T calls over (R, N) arrays, the latent
    (re)starts and the ``obs.subset`` copies.

    A particle equal to the one before it (all its parameters: the copies that
    resampling leaves, consecutive for the systematic scheme) is not re-run but given that
    one's results, which are the same numbers (~20 % fewer re-runs in the final rescore)."""
    R, N = ll.shape
    P = theta.shape[2]
    out = np.empty(N)
    buf = np.empty((EKF_BUF, N))
    pk = np.empty((PK_ROWS, N))
    th = np.empty((N, P))
    src = np.empty(N, dtype=np.int64)
    lu = np.empty(N)
    xu = np.empty(N)
    vu = np.empty(N)
    au = np.empty(N)
    bu = np.empty(N)
    cu = np.empty(N)
    for r in range(R):
        U = 0
        for j in range(N):
            same = j > 0
            if same:
                for p in range(P):
                    same &= theta[r, j, p] == theta[r, j - 1, p]
            if not same:
                for p in range(P):
                    th[U, p] = theta[r, j, p]
                U += 1
            src[j] = U - 1
        ekf_params(th[:U], col, fixed, pk)
        window_row(pk, rows[r], r2[r], pvv0[r], s, v, present, step_valid, free, lead_back,
                    lead_v, dt, t_end, lu[:U], xu[:U], vu[:U], au[:U], bu[:U], cu[:U], out, buf)
        for j in range(N):
            k = src[j]
            ll[r, j] = lu[k]
            mx[r, j] = xu[k]
            mv[r, j] = vu[k]
            pxx[r, j] = au[k]
            pxv[r, j] = bu[k]
            pvv[r, j] = cu[k]
