"""The online estimator's step of every vehicle present, in two compiled calls
(:meth:`sumo_pf.estimation.online.OnlineEstimator.update`'s hot path).

Why a module of its own: the batch filter's step is a Python loop of ~7 kernels and numpy
calls over (V, T) arrays; online, the same step for a frame's vehicles is one pass over
their slots that reads each vehicle's previous observation, (re)starts its latent state,
runs the model's EKF row (:func:`~sumo_pf.estimation.pf.kernels.ekf.ekf_row_abs`, or
:func:`~sumo_pf.estimation.pf.kernels.ar1.ar1_row` for driver memory), weighs it
(:func:`~sumo_pf.estimation.pf.kernels.weights.weights_row`) and stores this frame as the
next step's start (:func:`step_rows`); then the vehicles whose ESS fell below half are
resampled and moved from numbers drawn beforehand from their own streams
(:func:`resample_rows`: the batch's systematic inverse CDF, row gather and Liu-West move).
The arithmetic is the batch filter's own kernels, called per row, so the drivers table
stays bit for bit that of :func:`sumo_pf.estimation.online.estimate_by_vehicle`.

Both release the GIL (``nogil=True``): ``sumo_pf.evaluation.live.LiveEstimator`` runs them
in a worker thread while the caller's thread steps SUMO.
"""
from __future__ import annotations

import math

import numpy as np

from sumo_pf.estimation.pf.kernels.ar1 import ar1_row, step_rho
from sumo_pf.estimation.pf.kernels.ekf import EKF_BUF, KF, PK_ROWS, ekf_params, ekf_row_abs
from sumo_pf.estimation.pf.kernels.moves import liu_west_given
from sumo_pf.estimation.pf.kernels.resampling import inverse_cdf_row, take_rows
from sumo_pf.estimation.pf.kernels.weights import weights_row
from sumo_pf.jit import njit

#: latent rows of the AR(1) model (ar1.AR1_LATENT's order); the iid model has the first
#: five of ("mx", "mv", "pxx", "pxv", "pvv")
AR1_ROWS = 9


@njit(cache=True, nogil=True, fastmath=False, error_model="numpy")
def _restart(lat, i, s, v, r2, pvv0, sig2, ar):  # type: ignore[no-untyped-def]
    """KalmanIDMModel.loglik's restart of vehicle ``i``'s latent state at the observation."""
    N = lat.shape[2]
    if ar:  # ("mx", "mv", "me", "pxx", "pxv", "pxe", "pvv", "pve", "pee")
        for j in range(N):
            lat[0, i, j] = s
            lat[1, i, j] = v
            lat[2, i, j] = 0.0
            lat[3, i, j] = r2
            lat[4, i, j] = 0.0
            lat[5, i, j] = 0.0
            lat[6, i, j] = pvv0
            lat[7, i, j] = 0.0
            lat[8, i, j] = sig2[j]
    else:  # ("mx", "mv", "pxx", "pxv", "pvv")
        for j in range(N):
            lat[0, i, j] = s
            lat[1, i, j] = v
            lat[2, i, j] = r2
            lat[3, i, j] = 0.0
            lat[4, i, j] = pvv0


@njit(cache=True, nogil=True, fastmath=False, error_model="numpy")
def step_rows(rows, k, frame, fs, fv, fls, flv, fll, funk, theta, col, rcol, fixed, sig_col,
              sig_fixed, lat, r2, pvv0, prev_frame, prev_s, prev_v, prev_ls, prev_lv, prev_ll,
              prev_unk, prev_valid, n_obs, logw, W, ess, weighed, log_ev, n_steps, n_free,
              thresh, dt, need):  # type: ignore[no-untyped-def]
    """One filter step of slots ``rows`` from their previous observation to this frame's
    (their data at positions ``k`` of the frame's arrays ``fs``..``funk``), then this frame
    stored as their previous observation. Per slot, as the batch loop body of
    ``filter.run`` on a three-frame window (t-1 = "the previous step was valid"): the
    observation arrays' rules (present, gap, free road, step valid), the latent restart,
    the EKF step, the weight update (every vehicle is weighed once at its first step, as
    the batch's first step weighs all), the step counters. Writes the slots whose ESS fell
    below ``thresh`` at a valid step to ``need`` (in ``rows`` order) and returns how many."""
    N = logw.shape[1]
    ar = lat.shape[0] == AR1_ROWS
    out = np.empty(N)
    new = np.empty(N)
    buf = np.empty((EKF_BUF, N), dtype=KF)
    pk = np.empty((PK_ROWS, N), dtype=KF)
    pk64 = np.empty((PK_ROWS, N))
    rho = np.empty(N)
    sig2 = np.empty(N)
    cnt = 0
    for r in range(rows.size):
        i = rows[r]
        q = k[r]
        s1 = prev_s[i]
        v1 = prev_v[i]
        if prev_frame[i] == frame - 1:  # a step to the next frame only
            sn = fs[q]
            vn = fv[q]
        else:
            sn = np.nan
            vn = np.nan
        present1 = math.isfinite(s1) and math.isfinite(v1)
        present2 = math.isfinite(sn) and math.isfinite(vn)
        ls = prev_ls[i]
        lv = prev_lv[i]
        lb = ls - prev_ll[i]  # Observations.lead_back
        g = lb - s1  # Observations.gap: +inf = no leader, NaN = unknown
        if not math.isfinite(ls) and present1 and not prev_unk[i]:
            g = np.inf
        free = not math.isfinite(g)
        lead_ok = g == np.inf or (math.isfinite(g) and math.isfinite(lv))
        valid = present1 and present2 and lead_ok
        if present1 and not prev_valid[i]:  # (re)start the latent state at the observation
            if ar:
                for j in range(N):
                    sj = theta[i, j, sig_col] if sig_col >= 0 else sig_fixed
                    sig2[j] = sj ** 2
            _restart(lat, i, s1, v1, r2[i], pvv0[i], sig2, ar)
        if valid:
            if ar:  # the AR(1) row computes in float64 (its own constants)
                ekf_params(theta[i], col, fixed, pk64)
                step_rho(theta[i], rcol, dt, rho)
                ar1_row(pk64, rho, lat[0, i], lat[1, i], lat[2, i], lat[3, i], lat[4, i], lat[5, i],
                        lat[6, i], lat[7, i], lat[8, i], r2[i], free, lb, lv, sn, dt, out)
            else:
                ekf_params(theta[i], col, fixed, pk)
                ekf_row_abs(pk, lat[0, i], lat[1, i], lat[2, i], lat[3, i], lat[4, i], r2[i], free,
                            lb, lv, s1, sn, True, dt, out, buf)
        else:
            for j in range(N):
                out[j] = 0.0
        if valid or not weighed[i]:
            inc, e = weights_row(logw[i], out, W[i], new)
            ess[i] = e
            log_ev[i] += inc
        weighed[i] = True
        if valid:
            n_steps[i] += 1
            if g > 20.0 + 5.0 * v1:  # a free-road step (NaN: no)
                n_free[i] += 1
        prev_valid[i] = valid
        if valid and ess[i] < thresh:
            need[cnt] = i
            cnt += 1
        prev_frame[i] = frame
        prev_s[i] = fs[q]
        prev_v[i] = fv[q]
        prev_ls[i] = fls[q]
        prev_lv[i] = flv[q]
        prev_ll[i] = fll[q]
        prev_unk[i] = funk[q]
        if math.isfinite(fs[q]) and math.isfinite(fv[q]):
            n_obs[i] += 1
    return cnt


@njit(cache=True, nogil=True, fastmath=False, error_model="numpy")
def resample_rows(rows, u, eps, top, W, logw, ess, n_res, theta, lat, lo, hi, a, logw0):  # type: ignore[no-untyped-def]
    """Systematic resampling and the Liu-West move of slots ``rows`` (R,), from each one's
    uniform ``u`` (R,) and normals ``eps`` (R, N, P) drawn from its own stream: the batch's
    ``resampling.systematic`` of one vehicle (its queries ``min((u + m) / N, top)``, the
    inverse CDF of its row alone), ``State.take``, ``Weights.reset`` and
    ``KalmanIDMModel.rejuvenate_given``; ``lat`` (L, C, N) the latent arrays."""
    R = rows.size
    L, C, N = lat.shape
    c = np.empty(N + 1)
    c[N] = np.inf
    start = np.empty(N, dtype=np.int64)
    hist = np.empty(N + 1, dtype=np.int64)
    uq = np.empty(N)
    idx = np.empty((R, N), dtype=np.int64)
    for r in range(R):
        ur = u[r]
        for m in range(N):
            x = (ur + float(m)) / N
            uq[m] = x if x < top else top
        inverse_cdf_row(W[rows[r]], uq, idx[r], 0.0, c, start, hist)
    take_rows(theta, rows, idx)
    flat = lat.reshape((L * C, N, 1))
    for m in range(L):
        take_rows(flat, rows + m * C, idx)
    w0 = 1.0 / N
    P = theta.shape[2]
    lo_r = np.empty((R, P))
    hi_r = np.empty((R, P))
    for r in range(R):
        i = rows[r]
        for j in range(N):
            logw[i, j] = logw0
            W[i, j] = w0
        ess[i] = float(N)
        n_res[i] += 1
        for p in range(P):
            lo_r[r, p] = lo[i, p]
            hi_r[r, p] = hi[i, p]
    liu_west_given(theta, rows, lo_r, hi_r, a, eps)
