"""The default model's moves in the logit space of each vehicle's prior box: Liu-West
shrinkage (KalmanIDMModel.rejuvenate) and the fused Metropolis sweeps of the final
resample-move (KalmanIDMModel.mh_sweeps)."""
from __future__ import annotations

import math

import numpy as np

from sumo_pf.jit import nan_max as _max, nan_min as _min, njit
from sumo_pf.estimation.pf.kernels.ekf import EKF_BUF, KF, PK_ROWS, ekf_params, window_row
from sumo_pf.estimation.pf.kernels.sums import dot4, sum4
from sumo_pf.estimation.pf.vmath import vexp, vlog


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
        zbar[p] = sum4(zp) / N
        dp = dzT[p]
        zb = zbar[p]
        for j in range(N):  # centred once
            dp[j] = zp[j] - zb
    for p in range(P):
        for q in range(p + 1):  # symmetric: the lower triangle is all Cholesky reads
            cov[p, q] = dot4(dzT[p], dzT[q]) / N + (1e-9 if p == q else 0.0)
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
    """KalmanIDMModel.log_prior_z for one parameter: log s(z) + log(1 - s(z)) = -|z| - 2 log1p(e^-|z|)."""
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
    proposal's window is re-run by :func:`window_row`. Updates ``theta`` (V, N, P), the
    latent state and ``cum_ll`` (V, N) in place and adds each row's acceptance rate / n_moves
    to ``acc_rate`` (R,). Each sweep draws ``rng.standard_normal((R, N, P))`` and then
    ``rng.random((R, N))``, the numbers the numpy formulation draws. Why fused: the numpy move made
    ~15 passes over (R, N, P) arrays per sweep (logit, einsum, tanh, logaddexp, where), as
    long as the window re-runs themselves once those are fast. One function (~80 lines):
    its buffers are allocated once for all sweeps and rows."""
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
    pk = np.empty((PK_ROWS, N), dtype=KF)
    lr = np.empty(N)
    xr = np.empty(N)
    vr = np.empty(N)
    ar = np.empty(N)
    br = np.empty(N)
    cr = np.empty(N)
    out = np.empty(N)
    buf = np.empty((EKF_BUF, N), dtype=KF)
    thr = np.empty(N)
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
            ekf_params(thp, col, fixed, pk)
            for j in range(N):  # below it a proposal is rejected: window_row may stop early
                thr[j] = math.log(u[r, j]) + cum_ll[i, j] - dlp[j]
            window_row(pk, i, r2[r], pvv0[r], s, v, present, step_valid, free, lead_back,
                        lead_v, dt, t_end, lr, xr, vr, ar, br, cr, out, buf, thr)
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
def liu_west(theta, rows, lo, hi, a, rng):  # type: ignore[no-untyped-def]
    """KalmanIDMModel.rejuvenate (Liu-West in logit space) for ``rows``; ``lo``/``hi``
    (R, P): the prior box of each row. The kernel's normals are drawn here from ``rng``
    (the numbers of ``rng.standard_normal((R, N, P))``, in that order)."""
    N = theta.shape[1]
    P = theta.shape[2]
    eps = np.empty((1, N, P))
    for r in range(rows.size):
        for j in range(N):
            for p in range(P):
                eps[0, j, p] = rng.standard_normal()
        liu_west_given(theta, rows[r:r + 1], lo[r:r + 1], hi[r:r + 1], a, eps)


@njit(cache=True, fastmath=False, error_model="numpy")
def liu_west_given(theta, rows, lo, hi, a, eps):  # type: ignore[no-untyped-def]
    """:func:`liu_west` with its normals given: ``eps`` (R, N, P) (the online estimator
    draws each vehicle's from its own stream, then moves them all in one call)."""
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
                epsT[p, j] = eps[r, j, p]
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
