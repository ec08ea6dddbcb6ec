"""Fused numba kernels for the filter's hot loop, with the numpy code as the fallback.

Why: one step of the default model is ~60 numpy passes over (V, N) arrays, each a trip
through memory; fused per particle it is one pass in registers (measured ~10x). Every
kernel here reproduces the numpy code of :mod:`sumo_pf.pf.model`, :mod:`.weights` and
:mod:`.resampling` operation by operation (same order of floating-point operations where
it matters; tests check agreement to 1e-12 on the same inputs). Where a kernel needs
normal or uniform draws it takes the caller's numpy Generator: numba runs numpy's own
algorithms on the same bit generator, so it draws the very numbers, in the same order, that
the numpy path draws (at ~3 instead of ~11 ns a normal) and the same seed gives the same
particles whichever path runs. Bounded integers are drawn in numpy (numba's are ~40 ns).

Speed comes from keeping every particle loop vectorised (tools/bench_filter.py): each loop is
short and call-free (:mod:`.vmath` replaces libm's exp, log and erfc; random draws get loops
of their own), sums use four partial sums, and (P, N) parameter-major buffers keep the
loops contiguous. Check a change with the benchmark: a loop that silently stops vectorising
(as the paper step's did next to its random draws, its NaN-propagating clamps turning into
mispredicted branches) costs 2x with no other sign.

``ENABLED`` says whether the numba path is used: numba importable and the environment
variable ``SUMO_PF_NUMBA`` not ``0``. :func:`use_numba` switches it (tests, benchmarks).
"""
from __future__ import annotations

import math

import numpy as np

from sumo_pf.jit import HAVE_NUMBA, WANTED, njit, switch, nan_max as _max, nan_min as _min  # noqa: F401 (HAVE_NUMBA re-exported)
from sumo_pf.estimation.pf.vmath import phi_q_near, vexp, vlog

ENABLED: bool = WANTED
path, use_numba = switch(__name__)

EPS = 0.001  # idm.NUMERICAL_EPS
FREE_GAP = 1e6  # idm.FREE_ROAD_GAP
EMERGENCY = 9.0  # idm.EMERGENCY_DECEL
LOG_2PI = float(np.log(2.0 * np.pi))
CAP_DECEL = 1.5  # model.CAP_DECEL_FLOOR: IDM's minNextSpeed floor above v_des
TAIL = 7.5  # model.CLIP_TAIL


# --------------------------------------------------------------------------- models
@njit(cache=True, fastmath=False, error_model="numpy")
def _ekf_params(th, col, fixed, pk):  # type: ignore[no-untyped-def]
    """The per-particle constants of the EKF step from ``th`` (N, P) into ``pk`` (8, N):
    v_des (floored), tau, d_min, a_max, 1 / (2 sqrt(a_max b_pref)), 1 / v_des, sigma,
    -max(b_pref, 1.5) (the deceleration floor of SUMO's v_des cap).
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
        vd = _max(EPS, v_des[j])
        v_des[j] = vd
        pk[4, j] = 0.5 / math.sqrt(a_max[j] * b_pref[j])
        pk[5, j] = 1.0 / vd
        b_pref[j] = -_max(b_pref[j], CAP_DECEL)


#: rows of the (EKF_BUF, N) scratch of :func:`_ekf_row`
EKF_BUF = 12


@njit(cache=True, fastmath=False, error_model="numpy")
def _ekf_row(pk, mx, mv, pxx, pxv, pvv, rr, fr, lb, vl, sn, ok, dt, out, buf):  # type: ignore[no-untyped-def]
    """One EKF step of one vehicle's N particles (``pk`` from :func:`_ekf_params`, the
    latent (N,) arrays updated in place, log-likelihoods to ``out`` (N,), ``buf``
    (EKF_BUF, N) scratch): the body shared by :func:`kalman_step` (one step, all vehicles)
    and :func:`_window_row` (all steps).

    Why it is five loops: as one loop its ~250 operations per particle form one long
    dependency chain (two exponentials, a rational function, a log), so the CPU could not
    overlap particles and ran ~50 ns per particle. Split, every loop is short, call-free
    (:mod:`.vmath`'s inline exp, log and normal tail) and vectorised by LLVM, and the lower
    clamp's normal tail, which matters only near a standstill or in a hard stop, runs only
    for rows that have a particle within TAIL standard deviations of it: ~11 ns."""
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
    for j in range(N):  # 1. the IDM, its gradient and SUMO's clamps (model.sumo_accel_limits)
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
        back = -v * inv_dt
        lo = _max(-EMERGENCY, back)
        b_dlo[j] = -inv_dt if back > -EMERGENCY else 0.0
        cap = (v_des - v) * inv_dt
        hi = _min(a_max, _max(cap, b_min))
        b_dhi[j] = -inv_dt if (cap < a_max and cap > b_min) else 0.0
        inv_s = 1.0 / sig
        al = (lo - acc) * inv_s
        b_al[j] = al
        b_be[j] = (hi - acc) * inv_s
        b_acc[j] = acc
        b_dadv[j] = dadv
        b_dadg[j] = dadg
        any_lo |= al > -TAIL
    # 2. the normal tails at the clamps; a clamp TAIL standard deviations away weighs nothing
    for j in range(N):
        be = b_be[j]
        pdf, tail = phi_q_near(be)
        b_pb[j] = pdf if be < TAIL else 0.0
        b_Qb[j] = tail if be < TAIL else 0.0
    if any_lo:
        for j in range(N):
            al = b_al[j]
            pdf, tail = phi_q_near(-al)  # phi(al) and P(Z < al)
            b_pa[j] = pdf if al > -TAIL else 0.0
            b_Pa[j] = tail if al > -TAIL else 0.0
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
        # model.clipped_normal_moments (the same operations)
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
    pk = np.empty((8, N))
    for i in range(V):
        if not valid[i]:  # weighs nothing; the latent state is left as it is (it restarts
            for j in range(N):  # at the vehicle's next valid step)
                out[i, j] = 0.0
            continue
        _ekf_params(theta[i], col, fixed, pk)
        _ekf_row(pk, mx[i], mv[i], pxx[i], pxv[i], pvv[i], r2[i], free[i],
                 lead_back[i], lead_v[i], s_next[i], True, dt, out[i], buf)


@njit(cache=True, fastmath=False, error_model="numpy")
def _window_row(pk, i, rr, p0, s, v, present, step_valid, free, lead_back, lead_v, dt, t_end,
                lr, xr, vr, ar, br, cr, out, buf):  # type: ignore[no-untyped-def]
    """Steps 0..t_end of vehicle ``i`` from the start of the data for the N particles of
    ``pk`` (:func:`_ekf_params`): ``lr`` = the summed log-likelihoods (in step order),
    ``xr``..``cr`` = the final latent state; ``out`` (N,) and ``buf`` (EKF_BUF, N) are
    scratch."""
    N = lr.shape[0]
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
            for j in range(N):
                xr[j] = s0
                vr[j] = v0
                ar[j] = rr
                br[j] = 0.0
                cr[j] = p0
        if not step_valid[i, t]:
            continue  # weighs nothing, and the latent state restarts at the next valid step
        _ekf_row(pk, xr, vr, ar, br, cr, rr, free[i, t], lead_back[i, t],
                 lead_v[i, t], s[i, t + 1], True, dt, out, buf)
        for j in range(N):
            lr[j] += out[j]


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
    buf = np.empty((EKF_BUF, N))
    pk = np.empty((8, N))
    for r in range(R):
        _ekf_params(theta[r], col, fixed, pk)
        _window_row(pk, rows[r], r2[r], pvv0[r], s, v, present, step_valid, free, lead_back,
                    lead_v, dt, t_end, ll[r], mx[r], mv[r], pxx[r], pxv[r], pvv[r], out, buf)


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _dot4(x, y):  # type: ignore[no-untyped-def]
    """Dot product with four partial sums (see :func:`_sum4`)."""
    n = x.shape[0]
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    a3 = 0.0
    j = 0
    while j + 4 <= n:
        a0 += x[j] * y[j]
        a1 += x[j + 1] * y[j + 1]
        a2 += x[j + 2] * y[j + 2]
        a3 += x[j + 3] * y[j + 3]
        j += 4
    while j < n:
        a0 += x[j] * y[j]
        j += 1
    return (a0 + a1) + (a2 + a3)


@njit(cache=True, fastmath=False, error_model="numpy")
def _logit_chol(th, lo, hi, zT, dzT, zbar, cov, L):  # type: ignore[no-untyped-def]
    """The logits ``zT`` (P, N) of one vehicle's particles ``th`` (N, P) in its prior box,
    their mean ``zbar``, centred ``dzT`` (P, N), covariance (+1e-9 I) and its lower
    Cholesky factor ``L`` (NaN on the diagonal where not positive): what Liu-West and the
    MH move share. Parameter-major buffers, so every loop over the particles is contiguous
    and vectorised, and the sums have four partial sums (strided (N, P) loops with one
    sequential sum each ran ~3x slower)."""
    P, N = zT.shape
    for j in range(N):
        for p in range(P):
            zT[p, j] = th[j, p]
    for p in range(P):
        lo_p = lo[p]
        inv_w = 1.0 / (hi[p] - lo[p])
        zp = zT[p]
        for j in range(N):  # vectorised (vmath.vlog)
            q = (zp[j] - lo_p) * inv_w
            q = _min(_max(q, 1e-12), 1.0 - 1e-12)
            zp[j] = vlog(q / (1.0 - q))  # logit with one log (numpy: log(q) - log1p(-q))
        zbar[p] = _sum4(zp) / N
        dp = dzT[p]
        zb = zbar[p]
        for j in range(N):  # centred once
            dp[j] = zp[j] - zb
    for p in range(P):
        for q in range(p + 1):  # symmetric: the lower triangle is all Cholesky reads
            cov[p, q] = _dot4(dzT[p], dzT[q]) / N + (1e-9 if p == q else 0.0)
    for p in range(P):  # Cholesky, lower
        for q in range(p + 1):
            acc = cov[p, q]
            for m in range(q):
                acc -= L[p, m] * L[q, m]
            if p == q:
                L[p, p] = math.sqrt(acc) if acc > 0.0 else np.nan
            else:
                L[p, q] = acc / L[q, q]


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _correlated(L, epsT, scale, outT):  # type: ignore[no-untyped-def]
    """outT (P, N) = scale * (L eps) per particle, each sum in the order s = 0..p."""
    P, N = outT.shape
    for p in range(P):
        o = outT[p]
        for j in range(N):
            o[j] = 0.0
        for q in range(p + 1):
            lpq = L[p, q]
            e = epsT[q]
            for j in range(N):
                o[j] += lpq * e[j]
        for j in range(N):
            o[j] *= scale


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _log_prior_logit(z):  # type: ignore[no-untyped-def]
    """model.log_prior_z for one parameter: log s(z) + log(1 - s(z)) = -|z| - 2 log1p(e^-|z|)."""
    az = abs(z)
    return -az - 2.0 * vlog(1.0 + vexp(-az))


@njit(cache=True, fastmath=False, error_model="numpy")
def kalman_mh(theta, rows, col, fixed, r2, pvv0, lo, hi, cum_ll, mx, mv, pxx, pxv, pvv, s, v,
              present, step_valid, free, lead_back, lead_v, dt, t_end, n_moves, step, rng,
              acc_rate):  # type: ignore[no-untyped-def]
    """filter.mh_move for KalmanIDMModel, fused: ``n_moves`` random-walk Metropolis sweeps
    in the logit space of each vehicle's prior box, targeting prior x likelihood of steps
    0..t_end, for the (equally weighted) particles of vehicles ``rows``. The proposal is
    z + step L eps with L the Cholesky factor of the particles' own logit covariance; each
    proposal's window is re-run by :func:`_window_row`. Updates ``theta`` (V, N, P), the
    latent state and ``cum_ll`` (V, N) in place and adds each row's acceptance rate / n_moves
    to ``acc_rate`` (R,). Each sweep draws ``rng.standard_normal((R, N, P))`` and then
    ``rng.random((R, N))``, the numbers the numpy path draws. Why fused: the numpy move made
    ~15 passes over (R, N, P) arrays per sweep (logit, einsum, tanh, logaddexp, where), as
    long as the window re-runs themselves once those are fast."""
    R = rows.size
    N = theta.shape[1]
    P = theta.shape[2]
    eps = np.empty((R, P, N))
    u = np.empty((R, N))
    zT = np.empty((P, N))
    dzT = np.empty((P, N))
    zbar = np.empty(P)
    cov = np.empty((P, P))
    L = np.zeros((P, P))
    thp = np.empty((N, P))
    zpT = np.empty((P, N))
    dlp = np.empty(N)
    pk = np.empty((8, N))
    lr = np.empty(N)
    xr = np.empty(N)
    vr = np.empty(N)
    ar = np.empty(N)
    br = np.empty(N)
    cr = np.empty(N)
    out = np.empty(N)
    buf = np.empty((EKF_BUF, N))
    for _ in range(n_moves):
        for r in range(R):
            for j in range(N):
                for p in range(P):
                    eps[r, p, j] = rng.standard_normal()
        for r in range(R):
            for j in range(N):
                u[r, j] = rng.random()
        for r in range(R):
            i = rows[r]
            th = theta[i]
            _logit_chol(th, lo[r], hi[r], zT, dzT, zbar, cov, L)
            _correlated(L, eps[r], step, zpT)
            for j in range(N):
                dlp[j] = 0.0
            for p in range(P):  # vectorised over the particles
                lo_p = lo[r, p]
                w = hi[r, p] - lo[r, p]
                zp_row = zpT[p]
                z_row = zT[p]
                for j in range(N):
                    zp = z_row[j] + zp_row[j]
                    zp_row[j] = 1.0 / (1.0 + vexp(-zp))
                    dlp[j] += _log_prior_logit(zp) - _log_prior_logit(z_row[j])
                for j in range(N):
                    zp_row[j] = lo_p + zp_row[j] * w
            for j in range(N):
                for p in range(P):
                    thp[j, p] = zpT[p, j]
            _ekf_params(thp, col, fixed, pk)
            _window_row(pk, i, r2[r], pvv0[r], s, v, present, step_valid, free, lead_back,
                        lead_v, dt, t_end, lr, xr, vr, ar, br, cr, out, buf)
            n_acc = 0
            for j in range(N):
                log_a = lr[j] - cum_ll[i, j] + dlp[j]
                if math.log(u[r, j]) < log_a:  # NaN: rejected
                    n_acc += 1
                    for p in range(P):
                        th[j, p] = thp[j, p]
                    cum_ll[i, j] = lr[j]
                    mx[i, j] = xr[j]
                    mv[i, j] = vr[j]
                    pxx[i, j] = ar[j]
                    pxv[i, j] = br[j]
                    pvv[i, j] = cr[j]
            acc_rate[r] += (n_acc / N) / n_moves


@njit(cache=True, fastmath=False, error_model="numpy")
def _paper_row(th, eps, row, sdv, fr, lin_fr, vi, g, vl, sn, back, base, inv_2sab, tau, d_min,
               a_max, half_dt2, dt2):  # type: ignore[no-untyped-def]
    """The arithmetic of :func:`paper_step` for one vehicle's N particles ``th`` (N, 2):
    the Gaussian log-density of the next position without its log term to ``row``, the
    density's std to ``sdv``. A function of its own so that LLVM vectorises it (inside
    paper_step's loop, next to the random draws, it stayed scalar); plain min/max, whose
    NaN handling differs from np.clip's only for NaN input, which the invalid rows that
    carry it overwrite."""
    N = row.shape[0]
    for j in range(N):
        vd_raw = th[j, 0]
        sigma = th[j, 1]
        v_des = max(EPS, vd_raw)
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
        acc = min(max(acc, -EMERGENCY), a_max)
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
        if not valid[i]:  # no draws: the numpy path draws for the valid rows only
            for j in range(N):
                out[i, j] = 0.0
            continue
        for j in range(N):
            eps[j] = rng.standard_normal()
        fr = not math.isfinite(gap[i])
        vi = v[i]
        row = out[i]
        _paper_row(theta[i], eps, row, sdv, fr, linear and fr, vi, _max(FREE_GAP if fr else gap[i], EPS),
                   lead_v[i], s_next[i], -vi / dt, s[i] + vi * dt, inv_2sab, tau, d_min, a_max,
                   half_dt2, dt2)
        for j in range(N):
            row[j] = row[j] - vlog(sdv[j]) - 0.5 * LOG_2PI


# --------------------------------------------------------------------------- weights
@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _sum4(x):  # type: ignore[no-untyped-def]
    """Sum with four partial sums (four independent add chains instead of one; numpy's
    own sum is pairwise, so neither order is "the" reference)."""
    n = x.shape[0]
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    a3 = 0.0
    j = 0
    while j + 4 <= n:
        a0 += x[j]
        a1 += x[j + 1]
        a2 += x[j + 2]
        a3 += x[j + 3]
        j += 4
    while j < n:
        a0 += x[j]
        j += 1
    return (a0 + a1) + (a2 + a3)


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
        tot = _sum4(Wi)
        out = math.log(tot) + ms if tot > 0.0 else -np.inf
        inc[i] = out
        if math.isfinite(out):
            inv = 1.0 / tot
            for j in range(N):  # vectorised
                logw[i, j] = new[j] - out
                Wi[j] = Wi[j] * inv
            ess[i] = 1.0 / _dot4(Wi, Wi)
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
    c = np.empty(N + 1)
    c[N] = np.inf  # the sentinel of the walks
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
            while lo > 0 and c[lo - 1] > q:  # rare: the guess rounded the other way
                lo -= 1
            # first index with c > q (side="right"): mostly 0-2 entries on, so two
            # branch-free steps (c[N] = inf stops them) before the walk, which is then
            # rarely entered (the walk alone mispredicted about once a query)
            lo += 1 if c[lo] <= q else 0
            lo += 1 if c[lo] <= q else 0
            while c[lo] <= q:
                lo += 1
            out[i, k] = min(lo, N - 1)


@njit(cache=True, fastmath=False, error_model="numpy")
def take_rows(arr, rows, idx):  # type: ignore[no-untyped-def]
    """arr[rows] = take_along_axis(arr[rows], idx, axis=1) for (V, N) or (V, N, P) arrays
    (given as (V, N, P); P = 1 for 2-d). The gather has its own loop for P = 1 and 2 (the
    paper's theta): the generic inner loop over P cost ~2x there."""
    P = arr.shape[2]
    M = idx.shape[1]
    tmp = np.empty((M, P))
    for r in range(rows.size):
        i = rows[r]
        src = arr[i]
        if P == 1:
            for k in range(M):
                tmp[k, 0] = src[idx[r, k], 0]
        elif P == 2:
            for k in range(M):
                j = idx[r, k]
                tmp[k, 0] = src[j, 0]
                tmp[k, 1] = src[j, 1]
        else:
            for k in range(M):
                j = idx[r, k]
                for p in range(P):
                    tmp[k, p] = src[j, p]
        for k in range(M):
            for p in range(P):
                src[k, p] = tmp[k, p]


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
    and ``s_set`` (the m-th top particle of row r gets offsets ``combo[r, m]``)."""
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
def liu_west(theta, rows, lo, hi, a, rng):  # type: ignore[no-untyped-def]
    """KalmanIDMModel.rejuvenate (Liu-West in logit space) for ``rows``; ``lo``/``hi``
    (R, P): the prior box of each row. The kernel's normals are drawn here from ``rng``
    (the numbers of ``rng.standard_normal((R, N, P))``, see :func:`paper_step`)."""
    N = theta.shape[1]
    P = theta.shape[2]
    zT = np.empty((P, N))
    dzT = np.empty((P, N))
    zbar = np.empty(P)
    cov = np.empty((P, P))
    L = np.zeros((P, P))
    b = math.sqrt(1.0 - a * a)
    epsT = np.empty((P, N))
    leT = np.empty((P, N))
    for r in range(rows.size):
        i = rows[r]
        for j in range(N):
            for p in range(P):
                epsT[p, j] = rng.standard_normal()
        _logit_chol(theta[i], lo[r], hi[r], zT, dzT, zbar, cov, L)
        _correlated(L, epsT, 1.0, leT)
        for p in range(P):
            lo_p = lo[r, p]
            w = hi[r, p] - lo[r, p]
            zb = (1.0 - a) * zbar[p]
            zr = zT[p]
            le = leT[p]
            for j in range(N):  # vectorised; expit as 1/(1 + e^-z): numpy's
                # 0.5 (1 + tanh(z/2)) up to round-off
                zn = a * zr[j] + zb + b * le[j]
                le[j] = lo_p + (1.0 / (1.0 + vexp(-zn))) * w
        for j in range(N):
            for p in range(P):
                theta[i, j, p] = leT[p, j]
