"""The default model's filter pass in one call (KalmanIDMModel.run_window): filter.run's
step loop with the iid EKF, systematic resampling and Liu-West moves, fused per step."""
from __future__ import annotations

import numpy as np

from sumo_pf.jit import njit
from sumo_pf.estimation.pf.kernels.ekf import EKF_BUF, KF, PK_ROWS, ekf_params, ekf_row_abs
from sumo_pf.estimation.pf.kernels.moves import liu_west_given
from sumo_pf.estimation.pf.kernels.resampling import inverse_cdf_row
from sumo_pf.estimation.pf.kernels.weights import weights_row

#: np.nextafter(1.0, 0.0): resampling.systematic's cap of its points
ONE_BELOW = float(np.nextafter(1.0, 0.0))


@njit(cache=True, fastmath=False, error_model="numpy")
def kalman_pass(theta, col, fixed, mx, mv, pxx, pxv, pvv, r2, pvv0, lo, hi, a, s, v, present,
                step_valid, free, lead_back, lead_v, dt, every_step, ess_min, neg_log_n, rng,
                logw, W, ess, log_ev, n_res):  # type: ignore[no-untyped-def]
    """Every step of the window for particles ``theta`` (V, N, P) and their latent state
    ``mx``..``pvv`` (V, N), in place: the arithmetic and random draws of filter.run's step
    loop with KalmanIDMModel (``loglik``: the latent restarts and :func:`.ekf.ekf_row_abs`;
    ``Weights.add``: :func:`.weights.weights_row`; ``resampling.systematic``: one uniform
    per resampled row, :func:`.resampling.inverse_cdf_row` with the loop's row offsets;
    ``State.take``; ``Weights.reset``; ``rejuvenate``: :func:`.moves.liu_west_given` on
    ``rng.standard_normal((N, P))`` per row), in the same order, so the same bits without
    the ~15 Python-level calls and temporaries per step. ``r2``/``pvv0`` (V,) the per-vehicle
    variances, ``lo``/``hi`` (V, P) the prior boxes, ``a`` Liu-West's shrinkage; ``logw``,
    ``W``, ``ess``, ``log_ev`` and ``n_res`` as filter.run keeps them.

    The draws fix the order within a step, as in the paper model's window kernel
    (kernels.paper.paper_window): (1) per row its latent restart, EKF step and weight
    update; (2) the uniforms of the rows to resample; (3) per resampled row its inverse
    CDF, the gather of its particles, the reset of its weights, its normals and its
    Liu-West move. The first step updates every row, as Weights.add does while its
    caches are empty; ``every_step``: resample every valid row, else those whose ESS fell
    below ``ess_min``."""
    V, N, P = theta.shape
    T = s.shape[1]
    buf = np.empty((EKF_BUF, N), dtype=KF)
    pk = np.empty((PK_ROWS, N), dtype=KF)
    ll = np.empty(N)
    new = np.empty(N)
    rows = np.empty(V, dtype=np.int64)
    u = np.empty(V)
    q = np.empty(N)
    idx = np.empty(N, dtype=np.int64)
    c = np.empty(N + 1)
    c[N] = np.inf  # the sentinel of inverse_cdf_row's walks
    start = np.empty(N, dtype=np.int64)
    hist = np.empty(N + 1, dtype=np.int64)
    tmp = np.empty((N, P))
    tl = np.empty((5, N))
    eps = np.empty((1, N, P))
    one = np.empty(1, dtype=np.int64)
    inv_n = 1.0 / N
    for t in range(T - 1):
        R = 0
        for i in range(V):  # pass 1: restart, EKF step and weights, row by row
            if present[i, t] and not (t > 0 and step_valid[i, t - 1]):
                s0 = s[i, t]
                v0 = v[i, t]
                rr = r2[i]
                p0 = pvv0[i]
                for j in range(N):
                    mx[i, j] = s0
                    mv[i, j] = v0
                    pxx[i, j] = rr
                    pxv[i, j] = 0.0
                    pvv[i, j] = p0
            ok = step_valid[i, t]
            if not ok and t > 0:
                log_ev[i] += 0.0  # Weights.add keeps the row (its increment is 0)
                continue
            if ok:
                ekf_params(theta[i], col, fixed, pk)
                ekf_row_abs(pk, mx[i], mv[i], pxx[i], pxv[i], pvv[i], r2[i], free[i, t],
                            lead_back[i, t], lead_v[i, t], s[i, t], s[i, t + 1], True, dt, ll, buf)
            else:
                for j in range(N):
                    ll[j] = 0.0
            inc, ess[i] = weights_row(logw[i], ll, W[i], new)
            log_ev[i] += inc
            if ok and (every_step or ess[i] < ess_min):
                rows[R] = i
                R += 1
        for r in range(R):  # pass 2: systematic resampling's uniform per row, in order
            u[r] = rng.random()
        for r in range(R):  # pass 3: resample and move, row by row
            i = rows[r]
            for k in range(N):
                x = (u[r] + k) / N
                q[k] = x if x < ONE_BELOW else ONE_BELOW
            inverse_cdf_row(W[i], q, idx, float(r), c, start, hist)
            th = theta[i]
            for k in range(N):  # State.take
                m = idx[k]
                for p in range(P):
                    tmp[k, p] = th[m, p]
                tl[0, k] = mx[i, m]
                tl[1, k] = mv[i, m]
                tl[2, k] = pxx[i, m]
                tl[3, k] = pxv[i, m]
                tl[4, k] = pvv[i, m]
            for k in range(N):
                for p in range(P):
                    th[k, p] = tmp[k, p]
                mx[i, k] = tl[0, k]
                mv[i, k] = tl[1, k]
                pxx[i, k] = tl[2, k]
                pxv[i, k] = tl[3, k]
                pvv[i, k] = tl[4, k]
            for j in range(N):  # Weights.reset
                logw[i, j] = neg_log_n
                W[i, j] = inv_n
            ess[i] = float(N)
            n_res[i] += 1
            for j in range(N):
                for p in range(P):
                    eps[0, j, p] = rng.standard_normal()
            one[0] = i
            liu_west_given(theta, one, lo[i:i + 1], hi[i:i + 1], a, eps)
