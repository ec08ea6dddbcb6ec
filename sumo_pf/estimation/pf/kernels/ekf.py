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
#: rows of the (EKF_BUF, N) scratch of :func:`_ekf_row` (12) and :func:`ekf_row_abs` (+5)
EKF_BUF = 17
#: the dtype of the EKF row's arithmetic, its per-particle constants ``pk``, its scratch
#: and the latent rows of the window re-runs: float32, so that the row's two long loops
#: run 8 particles per AVX2 instruction instead of 4 (tools/perf_filter.py); positions are
#: offsets from the step's observation (a few cm, exact enough in float32), the normal
#: tails and the log-density are float64 and the log-likelihoods are summed in float64
KF = np.float32


@njit(cache=True, fastmath=False, error_model="numpy")
def _ekf_row(pk, xo, mv, pxx, pxv, pvv, rr, fr, lb_rel, vl, ds, ok, dt, out, buf):  # type: ignore[no-untyped-def]
    """One EKF step of one vehicle's N particles (``pk`` from :func:`ekf_params`, the
    latent (N,) float32 rows updated in place, log-likelihoods to ``out`` (N,) float64,
    ``buf`` (EKF_BUF, N) float32 scratch): the body shared by :func:`ekf_row_abs` (the
    filter pass, one step at a time) and :func:`window_row` (all steps).

    Positions are offsets: ``xo`` is each particle's latent position minus the observed
    position at the step's start, ``lb_rel`` the leader's rear bumper and ``ds`` the next
    observed position, both minus that same observation; on return ``xo`` is relative
    to the next observation (the innovation is then -x, the predicted offset). Why: in
    float32 an absolute position of 1,300 m would carry ~1e-4 m of round-off, an offset
    of a few cm ~1e-9.

    The fused form of :func:`sumo_pf.models.idm.idm_accel_grad` (the IDM and its
    gradient) and :func:`sumo_pf.models.idm.sumo_accel_limits` (SUMO's clamps), followed by
    the moments of the clipped Gaussian and the EKF predict/update: the operations of the
    numpy formulation in ``tests/reference/pf_numpy.py`` in float32 (loops 1 and 3; the
    normal tails and the log-density in float64), reordered only where the result stays
    the same to round-off (tests/estimation/pf/test_kernels.py).

    Why it is five loops: as one loop its ~250 operations per particle form one long
    dependency chain (two exponentials, a rational function, a log), so the CPU could not
    overlap particles and ran ~50 ns per particle. Split, every loop is short, call-free
    (vmath's inline exp, log and normal tail) and vectorised by LLVM, and the lower
    clamp's normal tail, which matters only near a standstill or in a hard stop, runs only
    for rows that have a particle within CLIP_TAIL standard deviations of it. Loops 1 and 3
    are pure float32 (every constant typed), so LLVM vectorises them 8 wide
    (tests/estimation/pf/test_kernels.py reads the IR). It stays one function (~150 lines)
    because it is one fused kernel: the five loops run in sequence over the same row's
    scratch buffers."""
    N = xo.shape[0]
    F = np.float32
    dt32 = F(dt)
    h2 = F(0.5) * dt32 * dt32
    inv_dt = F(1.0) / dt32
    rr32 = F(rr)
    vl32 = F(vl)
    lb32 = F(lb_rel)
    ds32 = F(ds)
    zero = F(0.0)
    one = F(1.0)
    two = F(2.0)
    e_dec = F(-EMERGENCY_DECEL)
    gap_free = F(FREE_ROAD_GAP)
    gap_min = F(NUMERICAL_EPS)
    hi_plain = F(UNCLAMPED_HI)
    tail32 = F(-CLIP_TAIL)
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
    for j in range(N):  # 1. idm.idm_accel_grad and idm.sumo_accel_limits (float32)
        v_des = pk[0, j]
        tau = pk[1, j]
        d_min = pk[2, j]
        a_max = pk[3, j]
        inv_2sab = pk[4, j]
        inv_vd = pk[5, j]
        sig = pk[6, j]
        b_min = pk[7, j]
        upper = pk[8, j] > F(0.5)
        x = xo[j]
        v = mv[j]
        v_pred = v_des if fr else vl32
        dv = v - v_pred
        dyn = dv * inv_2sab
        dyn += tau
        dyn *= v
        pos = one if dyn > zero else zero
        dyn = _max(dyn, zero)
        s_star = dyn + (zero if fr else d_min)
        g = gap_free if fr else lb32 - x
        g = _max(g, gap_min)
        inv_g = one / g
        ratio = s_star * inv_g
        rv = v * inv_vd
        rv2 = rv * rv
        acc = rv2 * rv2
        acc += ratio * ratio
        acc = one - acc
        acc *= a_max
        dsd = (v + dv) * inv_2sab
        dsd += tau
        dsd *= pos
        two_r_over_g = two * ratio * inv_g
        dadv = rv2 * rv * F(-4.0) * inv_vd
        dadv -= two_r_over_g * dsd
        dadv *= a_max
        dadg = two_r_over_g * ratio
        dadg *= a_max
        dadg *= zero if fr else one
        back = -v * inv_dt
        lo = _max(e_dec, back)
        b_dlo[j] = -inv_dt if back > e_dec else zero
        cap = (v_des - v) * inv_dt
        hi = _min(a_max, _max(cap, b_min)) if upper else hi_plain
        b_dhi[j] = -inv_dt if (upper and cap < a_max and cap > b_min) else zero
        inv_s = one / sig
        al = (lo - acc) * inv_s
        b_al[j] = al
        b_be[j] = (hi - acc) * inv_s
        b_acc[j] = acc
        b_dadv[j] = dadv
        b_dadg[j] = dadg
        any_lo |= al > tail32
    # 2. the normal tails at the clamps (float64); a clamp CLIP_TAIL standard deviations
    # away weighs nothing
    for j in range(N):
        be = float(b_be[j])
        pdf, tail = phi_q_near(be)
        b_pb[j] = pdf if be < CLIP_TAIL else 0.0
        b_Qb[j] = tail if be < CLIP_TAIL else 0.0
    if any_lo:
        for j in range(N):
            al = float(b_al[j])
            pdf, tail = phi_q_near(-al)  # phi(al) and P(Z < al)
            b_pa[j] = pdf if al > -CLIP_TAIL else 0.0
            b_Pa[j] = tail if al > -CLIP_TAIL else 0.0
    else:
        for j in range(N):
            b_pa[j] = zero
            b_Pa[j] = zero
    for j in range(N):  # 3. moments of the clipped Gaussian, EKF predict and update (float32)
        sig = pk[6, j]
        al = b_al[j]
        be = b_be[j]
        pa = b_pa[j]
        Pa = b_Pa[j]
        pb = b_pb[j]
        Qb = b_Qb[j]
        # the clipped Gaussian's moments (the same operations as the oracle's)
        pin = (one - Pa) - Qb
        c = _min(_max(zero, al), be)
        da = al - c
        db = be - c
        m1 = da * Pa + db * Qb + (pa - pb) - c * pin
        m2 = da * da * Pa + db * db * Qb + pin * (one + c * c) + (al - two * c) * pa - (be - two * c) * pb
        var = _max(m2 - m1 * m1, zero)
        acc = b_acc[j] + sig * (c + m1)
        q = (sig * sig) * var
        dadv = b_dadv[j] * pin + b_dlo[j] * Pa + b_dhi[j] * Qb
        dadg = b_dadg[j] * pin
        f11 = one - h2 * dadg
        f12 = dt32 + h2 * dadv
        f21 = -dt32 * dadg
        f22 = one + dt32 * dadv
        v = mv[j]
        x = xo[j] + v * dt32  # the predicted offset from the NEXT observation
        x += acc * h2
        x -= ds32
        v += acc * dt32
        v = _max(v, zero)
        a11 = pxx[j]
        a12 = pxv[j]
        a22 = pvv[j]
        nxx = f11 * f11 * a11 + two * f11 * f12 * a12 + f12 * f12 * a22 + q * (h2 * h2)
        nxv = f11 * f21 * a11 + (f11 * f22 + f12 * f21) * a12 + f12 * f22 * a22 + q * (h2 * dt32)
        nvv = f21 * f21 * a11 + two * f21 * f22 * a12 + f22 * f22 * a22 + q * (dt32 * dt32)
        S = nxx + rr32
        inv_S = one / S
        innov = -x
        b_acc[j] = innov * innov * inv_S
        b_S[j] = S
        kx = nxx * inv_S
        kv = nxv * inv_S
        xo[j] = x + kx * innov
        mv[j] = v + kv * innov
        r_over_s = rr32 * inv_S
        pxx[j] = nxx * r_over_s
        pxv[j] = nxv * r_over_s
        pvv[j] = nvv - kv * nxv
    for j in range(N):  # 4. the Gaussian log-density of the innovation (float64)
        ll = float(b_acc[j])
        ll += vlog(float(b_S[j]))
        ll += LOG_2PI
        ll *= -0.5
        out[j] = ll if ok else 0.0


@njit(cache=True, fastmath=False, error_model="numpy")
def ekf_row_abs(pk, mx, mv, pxx, pxv, pvv, rr, fr, lb, vl, s0, sn, ok, dt, out, buf):  # type: ignore[no-untyped-def]
    """:func:`_ekf_row` on latent rows kept in float64 with absolute positions (the
    filter's State, the online estimator's slots): copied into float32 offset rows
    (``buf`` rows 12..16) from ``s0``, the observation at the step's start, and back to
    absolute ``mx`` from ``sn``, the next observation. The float32 values of the other
    rows survive the round trip exactly."""
    N = mx.shape[0]
    xo = buf[12]
    v32 = buf[13]
    a32 = buf[14]
    b32 = buf[15]
    c32 = buf[16]
    for j in range(N):
        xo[j] = mx[j] - s0
        v32[j] = mv[j]
        a32[j] = pxx[j]
        b32[j] = pxv[j]
        c32[j] = pvv[j]
    _ekf_row(pk, xo, v32, a32, b32, c32, rr, fr, lb - s0, vl, sn - s0, ok, dt, out, buf)
    for j in range(N):
        mx[j] = sn + xo[j]
        mv[j] = v32[j]
        pxx[j] = a32[j]
        pxv[j] = b32[j]
        pvv[j] = c32[j]


@njit(cache=True, fastmath=False, error_model="numpy")
def kalman_step(theta, col, fixed, mx, mv, pxx, pxv, pvv, r2, free, lead_back, lead_v,
                s_now, s_next, valid, dt, out):  # type: ignore[no-untyped-def]
    """One EKF step of KalmanIDMModel.loglik for all particles; updates the latent state
    in place and writes the log-likelihoods to ``out``. ``col[k]`` is the theta column of
    parameter k of (v_des, tau, d_min, a_max, b_pref, sigma), or -1 = ``fixed[k]``;
    ``s_now``/``s_next`` (V,) the observed positions at the step's start and end."""
    V, N = mx.shape
    buf = np.empty((EKF_BUF, N), dtype=KF)
    pk = np.empty((PK_ROWS, N), dtype=KF)
    for i in range(V):
        if not valid[i]:  # weighs nothing; the latent state is left as it is (it restarts
            for j in range(N):  # at the vehicle's next valid step)
                out[i, j] = 0.0
            continue
        ekf_params(theta[i], col, fixed, pk)
        ekf_row_abs(pk, mx[i], mv[i], pxx[i], pxv[i], pvv[i], r2[i], free[i],
                    lead_back[i], lead_v[i], s_now[i], s_next[i], True, dt, out[i], buf)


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

    The latent rows are float32 with positions as offsets from the current observation
    (:func:`_ekf_row`); ``pk`` and ``buf`` float32 (:data:`KF`).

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
    pw = np.empty((PK_ROWS, N), dtype=KF)
    for k in range(PK_ROWS):
        for j in range(N):
            pw[k, j] = pk[k, j]
    lw = np.zeros(N)
    xw = np.zeros(N, dtype=KF)  # offsets from the observation at ``ref``
    vw = np.zeros(N, dtype=KF)
    aw = np.zeros(N, dtype=KF)
    bw = np.zeros(N, dtype=KF)
    cw = np.zeros(N, dtype=KF)
    ref = 0.0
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
            ref = s[i, t]
            v0 = v[i, t]
            for j in range(M):
                xw[j] = 0.0
                vw[j] = v0
                aw[j] = rr
                bw[j] = 0.0
                cw[j] = p0
        if not step_valid[i, t]:
            continue  # weighs nothing, and the latent state restarts at the next valid step
        s0 = s[i, t]
        _ekf_row(pw, xw[:M], vw[:M], aw[:M], bw[:M], cw[:M], rr, free[i, t], lead_back[i, t] - s0,
                 lead_v[i, t], s[i, t + 1] - s0, True, dt, out[:M], buf)
        ref = s[i, t + 1]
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
        xr[j] = ref + xw[m]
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
    buf = np.empty((EKF_BUF, N), dtype=KF)
    pk = np.empty((PK_ROWS, N), dtype=KF)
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
