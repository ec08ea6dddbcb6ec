"""The final resample-move's other sweeps (KalmanIDMModel.mh_sweeps, ``kind``
``"independent"`` and ``"delayed"``; ``"rw"`` is :func:`sumo_pf.estimation.pf.kernels.moves.kalman_mh`).

Why: after the last step the Liu-West particles are a biased cloud, often a few posterior
standard deviations from the posterior of the whole window (they shrink and move with the
online weights, never with the window's likelihood). The random-walk sweeps walk them there
by about one cloud standard deviation per accepted step: 3 sweeps are not enough for the
intervals' tails (docs/calibration.md), 10 cost twice the whole estimate, and every sweep
is one window re-run per particle.

``"independent"``: before each sweep, the re-scored log posteriors of the particles (the
rescore and every sweep compute them anyway) are fitted by least squares with a quadratic
in the particles' standardised logits (:func:`fit_inputs`, :func:`quadratic_fit`); where
the fit is concave, its Gaussian says where the posterior is, even when the cloud is not
there. Proposals are drawn independently of the particle they replace, from a mixture of
that Gaussian at three scales (the wide ones keep the proposal's tails above the
posterior's, which an independence sampler needs) and of the cloud's own Gaussian
(:data:`COMPONENTS`). The Hastings ratio carries q(z)/q(z'), so the sweep leaves the
posterior invariant whatever the fit; a poor fit only lowers the acceptance rate.

``"delayed"``: random-walk proposals screened by the same quadratic as a surrogate
(delayed acceptance, Christen and Fox 2005); only the proposals that pass are re-run over
the window. Exact too; measured no cheaper here (tools/calibrate_cost.txt): most
proposals pass the screen.
"""
from __future__ import annotations

import math

import numpy as np

from sumo_pf.jit import njit
from sumo_pf.estimation.pf.kernels.ekf import EKF_BUF, KF, PK_ROWS, ekf_params, window_row
from sumo_pf.estimation.pf.kernels.sums import dot4
from sumo_pf.estimation.pf.kernels.moves import _correlated, _log_prior_logit, _logit_chol
from sumo_pf.estimation.pf.vmath import vexp, vlog

@njit(cache=True, fastmath=False, error_model="numpy")
def kalman_mh_mixture(theta, rows, col, fixed, r2, pvv0, lo, hi, cum_ll, mx, mv, pxx, pxv,
                      pvv, s, v, present, step_valid, free, lead_back, lead_v, dt, t_end,
                      mu, L, logw, rng, acc_rate):  # type: ignore[no-untyped-def]
    """One independence Metropolis sweep for the (equally weighted) particles of vehicles
    ``rows``, targeting prior x likelihood of steps 0..t_end (the arguments of
    :func:`sumo_pf.estimation.pf.kernels.moves.kalman_mh` up to ``t_end``), with the
    proposal a Gaussian mixture in the logit space of each row's prior box: component k of
    row r has mean ``mu[r, k]`` (P,), lower Cholesky factor ``L[r, k]`` (P, P) and log
    weight ``logw[k]``. Draws ``rng.standard_normal((R, N, P))``, then ``rng.random((R,
    N))`` (acceptance), then ``rng.random((R, N))`` (the component)."""
    R = rows.size
    N = theta.shape[1]
    P = theta.shape[2]
    K = logw.size
    eps = np.empty((R, P, N))
    u = np.empty((R, N))
    c = np.empty((R, N))
    zT = np.empty((P, N))
    yT = np.empty((P, N))
    zpT = np.empty((P, N))
    comp = np.empty(N, dtype=np.int64)
    lq_c = np.empty((K, N))
    lq_p = np.empty((K, N))
    dlp = np.empty(N)
    thp = np.empty((N, P))
    pk = np.empty((PK_ROWS, N), dtype=KF)
    lr = np.empty(N)
    xr = np.empty(N)
    vr = np.empty(N)
    ar = np.empty(N)
    br = np.empty(N)
    cr = np.empty(N)
    out = np.empty(N)
    buf = np.empty((EKF_BUF, N), dtype=KF)
    cw = np.empty(K)
    acc_w = 0.0
    for k in range(K):
        acc_w += math.exp(logw[k])
        cw[k] = acc_w
    for r in range(R):
        for j in range(N):
            for p in range(P):
                eps[r, p, j] = rng.standard_normal()
    for r in range(R):
        for j in range(N):
            u[r, j] = rng.random()
    for r in range(R):
        for j in range(N):
            c[r, j] = rng.random() * acc_w
    for r in range(R):
        i = rows[r]
        th = theta[i]
        for p in range(P):  # the current particles' logits
            lo_p = lo[r, p]
            inv_w = 1.0 / (hi[r, p] - lo[r, p])
            for j in range(N):
                q = (th[j, p] - lo_p) * inv_w
                q = min(max(q, 1e-12), 1.0 - 1e-12)
                zT[p, j] = vlog(q / (1.0 - q))
        for j in range(N):
            k = 0
            while k < K - 1 and c[r, j] >= cw[k]:
                k += 1
            comp[j] = k
        # the proposal: z' = mu_k + L_k eps with k = comp[j]
        for p in range(P):
            for j in range(N):
                k = comp[j]
                acc = mu[r, k, p]
                for q in range(p + 1):
                    acc += L[r, k, p, q] * eps[r, q, j]
                zpT[p, j] = acc
        # log q of the current and the proposed logits under every component
        for k in range(K):
            logdet = 0.0
            for p in range(P):
                logdet += math.log(L[r, k, p, p])
            for side in range(2):
                src = zT if side == 0 else zpT
                dst = lq_c if side == 0 else lq_p
                for j in range(N):
                    dst[k, j] = 0.0
                for p in range(P):
                    y = yT[p]
                    m_p = mu[r, k, p]
                    zs = src[p]
                    for j in range(N):
                        y[j] = zs[j] - m_p
                    for q in range(p):
                        lpq = L[r, k, p, q]
                        yq = yT[q]
                        for j in range(N):
                            y[j] -= lpq * yq[j]
                    inv = 1.0 / L[r, k, p, p]
                    for j in range(N):
                        y[j] *= inv
                        dst[k, j] += y[j] * y[j]
                for j in range(N):
                    dst[k, j] = logw[k] - logdet - 0.5 * dst[k, j]
        # Hastings: log q(z) - log q(z'), each a log-sum-exp over the components
        for j in range(N):
            mc = lq_c[0, j]
            mp = lq_p[0, j]
            for k in range(1, K):
                mc = max(mc, lq_c[k, j])
                mp = max(mp, lq_p[k, j])
            tc = 0.0
            tp = 0.0
            for k in range(K):
                tc += vexp(lq_c[k, j] - mc)
                tp += vexp(lq_p[k, j] - mp)
            dlp[j] = (mc + vlog(tc)) - (mp + vlog(tp))
        for p in range(P):  # to the box, and the prior's logit Jacobian
            lo_p = lo[r, p]
            w = hi[r, p] - lo[r, p]
            zp_row = zpT[p]
            z_row = zT[p]
            for j in range(N):
                zp = zp_row[j]
                dlp[j] += _log_prior_logit(zp) - _log_prior_logit(z_row[j])
                zp_row[j] = lo_p + (1.0 / (1.0 + vexp(-zp))) * w
        for j in range(N):
            for p in range(P):
                thp[j, p] = zpT[p, j]
        ekf_params(thp, col, fixed, pk)
        window_row(pk, i, r2[r], pvv0[r], s, v, present, step_valid, free, lead_back,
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
        acc_rate[r] += n_acc / N


@njit(cache=True, fastmath=False, error_model="numpy")
def fit_inputs(theta, rows, lo, hi, cum_ll, z, m, sd, XtX, Xty, ok):  # type: ignore[no-untyped-def]
    """For each row r: the particles' logits ``z[r]`` (N, P) in the row's prior box, their
    mean ``m[r]`` and std ``sd[r]``, and the normal equations ``XtX[r]`` (F, F), ``Xty[r]``
    (F,) of the least-squares quadratic of the log target (cum_ll + the prior's logit
    Jacobian, less its maximum) in the standardised u = (z - m) / sd: features 1, u_p, and
    -u_p u_q (halved for p = q), p >= q. ``ok[r]``: the targets are finite and every
    parameter varies. One pass in numba (the numpy form cost as much as a window re-run)."""
    R = rows.size
    N = theta.shape[1]
    P = theta.shape[2]
    F = XtX.shape[1]
    y = np.empty(N)
    yc = np.empty(N)
    X = np.empty((F, N))
    for r in range(R):
        i = rows[r]
        ok[r] = True
        for j in range(N):
            y[j] = cum_ll[i, j]
        for p in range(P):
            lo_p = lo[r, p]
            inv_w = 1.0 / (hi[r, p] - lo_p)
            acc = 0.0
            for j in range(N):
                q = (theta[i, j, p] - lo_p) * inv_w
                q = min(max(q, 1e-12), 1.0 - 1e-12)
                zz = vlog(q / (1.0 - q))
                z[r, j, p] = zz
                acc += zz
                y[j] += _log_prior_logit(zz)
            mp = acc / N
            m[r, p] = mp
            acc = 0.0
            for j in range(N):
                d = z[r, j, p] - mp
                acc += d * d
            sd[r, p] = math.sqrt(acc / N)
            if not sd[r, p] > 1e-9:
                ok[r] = False
        ymax = -np.inf
        for j in range(N):
            if not math.isfinite(y[j]):
                ok[r] = False
            elif y[j] > ymax:
                ymax = y[j]
        for a in range(F):
            Xty[r, a] = 0.0
            for b in range(F):
                XtX[r, a, b] = 0.0
        if not ok[r]:
            continue
        # the features, feature-major (F, N): every sum below is a contiguous dot product
        for j in range(N):
            X[0, j] = 1.0
            yc[j] = y[j] - ymax
        for p in range(P):
            mp = m[r, p]
            inv_sd = 1.0 / sd[r, p]
            xp = X[1 + p]
            for j in range(N):
                xp[j] = (z[r, j, p] - mp) * inv_sd
        k = 1 + P
        for p in range(P):
            for q in range(p + 1):
                h = -0.5 if p == q else -1.0
                xk = X[k]
                xp = X[1 + p]
                xq = X[1 + q]
                for j in range(N):
                    xk[j] = h * xp[j] * xq[j]
                k += 1
        for a in range(F):
            Xty[r, a] = dot4(X[a], yc)
            for b in range(a + 1):
                d = dot4(X[a], X[b])
                XtX[r, a, b] = d
                XtX[r, b, a] = d


#: the proposal's components: (source, scale, weight); source "fit" = the Gaussian of the
#: quadratic fit to the log target, "cloud" = the particles' own mean and covariance
COMPONENTS: tuple[tuple[str, float, float], ...] = (("fit", 1.0, 0.4), ("fit", 1.6, 0.3),
                                                    ("fit", 2.5, 0.15), ("cloud", 1.0, 0.15))


def quadratic_fit(m: np.ndarray, sd: np.ndarray, XtX: np.ndarray, Xty: np.ndarray, ok: np.ndarray,
                  n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per row, the Gaussian (mean (R, P), covariance (R, P, P)) whose log density is the
    least-squares quadratic of :func:`fit_inputs` (y ~ c + g'u - u'Hu/2: mean H^-1 g,
    covariance H^-1 in u, mapped back to the logits), and ``ok`` (R,): the fit is finite
    and concave (H positive definite) from at least 2 points per coefficient.

    Why: the particles after the filter are a biased cloud (Liu-West), often a few
    posterior standard deviations from the whole window's posterior; their re-scored
    log targets say where that posterior is, so proposals from the fit reach it in a
    sweep or two, where a random walk or a Gaussian of the cloud needs many."""
    R, P = m.shape
    F = XtX.shape[1]
    iu, ju = np.tril_indices(P)
    coef = np.linalg.solve(XtX + 1e-8 * np.eye(F), Xty[:, :, None])[:, :, 0]
    g = coef[:, 1:P + 1]
    H = np.zeros((R, P, P))
    H[:, iu, ju] = coef[:, P + 1:]
    H[:, ju, iu] = coef[:, P + 1:]
    ok = ok & np.isfinite(H).all(axis=(1, 2)) & (n >= 2 * F)
    H = np.where(ok[:, None, None], H, np.eye(P))
    ok &= np.linalg.eigvalsh(H)[:, 0] > 0.0
    H = np.where(ok[:, None, None], H, np.eye(P))
    C = np.linalg.inv(H)
    mean_u = (C @ g[:, :, None])[:, :, 0]
    ok &= np.isfinite(mean_u).all(axis=1)
    return m + sd * mean_u, C * sd[:, :, None] * sd[:, None, :], ok


def proposal(theta: np.ndarray, rows: np.ndarray, lo: np.ndarray, hi: np.ndarray,
             cum_ll: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The mixture of :data:`COMPONENTS` for the particles of ``rows``: means (R, K, P),
    Cholesky factors (R, K, P, P), log weights (K,). A row without a concave fit gets the
    cloud's Gaussian in the fit's components."""
    R, N, P = rows.size, theta.shape[1], theta.shape[2]
    F = 1 + P + P * (P + 1) // 2
    z = np.empty((R, N, P))
    m = np.empty((R, P))
    sd = np.empty((R, P))
    XtX = np.empty((R, F, F))
    Xty = np.empty((R, F))
    ok = np.empty(R, dtype=np.bool_)
    fit_inputs(theta, rows, lo, hi, cum_ll, z, m, sd, XtX, Xty, ok)
    d = z - m[:, None, :]
    ccov = d.transpose(0, 2, 1) @ d / N + 1e-9 * np.eye(P)
    fm, fc, ok = quadratic_fit(m, sd, XtX, Xty, ok, N)
    fm = np.where(ok[:, None], fm, m)
    fc = np.where(ok[:, None, None], fc, ccov) + 1e-9 * np.eye(P)
    mus, Ls = [], []
    for src, scale, _ in COMPONENTS:
        mean, cov = (fm, fc) if src == "fit" else (m, ccov)
        mus.append(mean)
        Ls.append(scale * np.linalg.cholesky(cov))
    w = np.array([c[2] for c in COMPONENTS])
    return (np.ascontiguousarray(np.stack(mus, axis=1)), np.ascontiguousarray(np.stack(Ls, axis=1)),
            np.log(w / w.sum()))


def independent_sweeps(model, state, cum_ll: np.ndarray, obs, rows: np.ndarray, t_end: int,
                       rng: np.random.Generator, n_moves: int) -> np.ndarray:  # type: ignore[no-untyped-def]
    """KalmanIDMModel.mh_sweeps with ``kind="independent"``: ``n_moves`` sweeps, each with
    its mixture (:func:`proposal`) re-fitted to the particles the previous one left.
    Returns the mean acceptance rate per row."""
    c, e = state.const, state.extra
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    lo = np.ascontiguousarray(c["lo"][rows], dtype=float)
    hi = np.ascontiguousarray(c["hi"][rows], dtype=float)
    acc = np.zeros(rows.size)
    for _ in range(n_moves):
        mu, L, logw = proposal(state.theta, rows, lo, hi, cum_ll)
        kalman_mh_mixture(state.theta, rows, model._cols, model._fixed_arr,
                          np.ascontiguousarray(c["r2"][rows, 0], dtype=float),
                          np.ascontiguousarray(c["pvv0"][rows, 0], dtype=float), lo, hi, cum_ll,
                          e["mx"], e["mv"], e["pxx"], e["pxv"], e["pvv"], obs.s, obs.v,
                          obs.present, obs.step_valid, obs.free, obs.lead_back, obs.lead_v,
                          obs.dt, int(t_end), mu, L, np.ascontiguousarray(logw), rng, acc)
    return acc / max(n_moves, 1)


@njit(cache=True, fastmath=False, error_model="numpy", inline="always")
def _surrogate(zcol, P, m, sd, g, H):  # type: ignore[no-untyped-def]
    """g'u - u'Hu/2 at u = (z - m) / sd for one particle's logits ``zcol`` (P,)."""
    out = 0.0
    for p in range(P):
        up = (zcol[p] - m[p]) / sd[p]
        out += g[p] * up
        acc = 0.0
        for q in range(P):
            acc += H[p, q] * (zcol[q] - m[q]) / sd[q]
        out -= 0.5 * up * acc
    return out


@njit(cache=True, fastmath=False, error_model="numpy")
def kalman_mh_delayed(theta, rows, col, fixed, r2, pvv0, lo, hi, cum_ll, mx, mv, pxx, pxv, pvv,
                      s, v, present, step_valid, free, lead_back, lead_v, dt, t_end, step,
                      sm, ssd, sg, sH, rng, acc_rate):  # type: ignore[no-untyped-def]
    """One random-walk Metropolis sweep with delayed acceptance (Christen and Fox 2005):
    the proposals of :func:`sumo_pf.estimation.pf.kernels.moves.kalman_mh` (z + step L eps),
    screened first by a cheap surrogate of the log target, the quadratic ``g'u - u'Hu/2``
    of :func:`surrogate_fit` (row r: ``sm[r]``, ``ssd[r]``, ``sg[r]``, ``sH[r]``); only the
    proposals that pass are re-run over the window, compacted into contiguous buffers, and
    accepted with the ratio that corrects the surrogate's error. Exact for any surrogate
    (a bad one only rejects more); a window re-run for the particles that pass only.
    Draws ``rng.standard_normal((R, N, P))``, then ``rng.random((R, N))`` twice (the two
    stages)."""
    R = rows.size
    N = theta.shape[1]
    P = theta.shape[2]
    eps = np.empty((R, P, N))
    u1 = np.empty((R, N))
    u2 = np.empty((R, N))
    zT = np.empty((P, N))
    dzT = np.empty((P, N))
    zbar = np.empty(P)
    cov = np.empty((P, P))
    L = np.zeros((P, P))
    zpT = np.empty((P, N))
    zc = np.empty(P)
    zq = np.empty(P)
    dlp = np.empty(N)
    dsur = np.empty(N)
    idx = np.empty(N, dtype=np.int64)
    for r in range(R):
        for j in range(N):
            for p in range(P):
                eps[r, p, j] = rng.standard_normal()
    for r in range(R):
        for j in range(N):
            u1[r, j] = rng.random()
    for r in range(R):
        for j in range(N):
            u2[r, j] = rng.random()
    for r in range(R):
        i = rows[r]
        th = theta[i]
        _logit_chol(th, lo[r], hi[r], zT, dzT, zbar, cov, L)
        _correlated(L, eps[r], step, zpT)
        for j in range(N):
            dlp[j] = 0.0
        for p in range(P):
            z_row = zT[p]
            zp_row = zpT[p]
            for j in range(N):
                zp_row[j] += z_row[j]
                dlp[j] += _log_prior_logit(zp_row[j]) - _log_prior_logit(z_row[j])
        n_pass = 0
        for j in range(N):  # stage 1: the surrogate (which includes the prior)
            for p in range(P):
                zc[p] = zT[p, j]
                zq[p] = zpT[p, j]
            ds = _surrogate(zq, P, sm[r], ssd[r], sg[r], sH[r]) - _surrogate(zc, P, sm[r], ssd[r], sg[r], sH[r])
            dsur[j] = ds
            if math.log(u1[r, j]) < ds:
                idx[n_pass] = j
                n_pass += 1
        if n_pass == 0:
            continue
        thp = np.empty((n_pass, P))
        for k in range(n_pass):
            j = idx[k]
            for p in range(P):
                lo_p = lo[r, p]
                thp[k, p] = lo_p + (1.0 / (1.0 + vexp(-zpT[p, j]))) * (hi[r, p] - lo_p)
        pk = np.empty((PK_ROWS, n_pass), dtype=KF)
        lr = np.empty(n_pass)
        xr = np.empty(n_pass)
        vr = np.empty(n_pass)
        ar = np.empty(n_pass)
        br = np.empty(n_pass)
        cr = np.empty(n_pass)
        out = np.empty(n_pass)
        buf = np.empty((EKF_BUF, n_pass), dtype=KF)
        ekf_params(thp, col, fixed, pk)
        window_row(pk, i, r2[r], pvv0[r], s, v, present, step_valid, free, lead_back,
                   lead_v, dt, t_end, lr, xr, vr, ar, br, cr, out, buf)
        n_acc = 0
        for k in range(n_pass):  # stage 2: the whole window, less what stage 1 counted
            j = idx[k]
            log_a = lr[k] - cum_ll[i, j] + dlp[j] - dsur[j]
            if math.log(u2[r, j]) < log_a:  # NaN: rejected
                n_acc += 1
                for p in range(P):
                    th[j, p] = thp[k, p]
                cum_ll[i, j] = lr[k]
                mx[i, j] = xr[k]
                mv[i, j] = vr[k]
                pxx[i, j] = ar[k]
                pxv[i, j] = br[k]
                pvv[i, j] = cr[k]
        acc_rate[r] += n_acc / N


def surrogate_fit(theta: np.ndarray, rows: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                  cum_ll: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The delayed acceptance's surrogate per row: the least-squares quadratic of the log
    target (:func:`fit_inputs`) as (m, sd, g, H), in u = (z - m) / sd; a row without a
    finite fit gets g = H = 0 (stage 1 then passes every proposal the prior does)."""
    R, N, P = rows.size, theta.shape[1], theta.shape[2]
    F = 1 + P + P * (P + 1) // 2
    z = np.empty((R, N, P))
    m = np.empty((R, P))
    sd = np.empty((R, P))
    XtX = np.empty((R, F, F))
    Xty = np.empty((R, F))
    ok = np.empty(R, dtype=np.bool_)
    fit_inputs(theta, rows, lo, hi, cum_ll, z, m, sd, XtX, Xty, ok)
    iu, ju = np.tril_indices(P)
    coef = np.linalg.solve(XtX + 1e-8 * np.eye(F), Xty[:, :, None])[:, :, 0]
    ok &= np.isfinite(coef).all(axis=1) & (N >= 2 * F)
    coef = np.where(ok[:, None], coef, 0.0)
    H = np.zeros((R, P, P))
    H[:, iu, ju] = coef[:, P + 1:]
    H[:, ju, iu] = coef[:, P + 1:]
    # the surrogate includes the prior's logit Jacobian; a row without a fit: 0 (then
    # stage 1's ratio is 1 and stage 2 is plain Metropolis)
    sd = np.where(ok[:, None], sd, 1.0)
    return (np.ascontiguousarray(m), np.ascontiguousarray(sd),
            np.ascontiguousarray(coef[:, 1:P + 1]), np.ascontiguousarray(H))


def delayed_sweeps(model, state, cum_ll: np.ndarray, obs, rows: np.ndarray, t_end: int,
                   rng: np.random.Generator, n_moves: int, step: float) -> np.ndarray:  # type: ignore[no-untyped-def]
    """KalmanIDMModel.mh_sweeps with ``kind="delayed"``: ``n_moves`` random-walk sweeps
    with delayed acceptance, the surrogate re-fitted before each. Returns the mean
    acceptance rate per row."""
    c, e = state.const, state.extra
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    lo = np.ascontiguousarray(c["lo"][rows], dtype=float)
    hi = np.ascontiguousarray(c["hi"][rows], dtype=float)
    acc = np.zeros(rows.size)
    for _ in range(n_moves):
        sm, ssd, sg, sH = surrogate_fit(state.theta, rows, lo, hi, cum_ll)
        kalman_mh_delayed(state.theta, rows, model._cols, model._fixed_arr,
                          np.ascontiguousarray(c["r2"][rows, 0], dtype=float),
                          np.ascontiguousarray(c["pvv0"][rows, 0], dtype=float), lo, hi, cum_ll,
                          e["mx"], e["mv"], e["pxx"], e["pxv"], e["pvv"], obs.s, obs.v,
                          obs.present, obs.step_valid, obs.free, obs.lead_back, obs.lead_v,
                          obs.dt, int(t_end), float(step), sm, ssd, sg, sH, rng, acc)
    return acc / max(n_moves, 1)


def sweeps(kind: str, model, state, cum_ll: np.ndarray, obs, rows: np.ndarray, t_end: int,
           rng: np.random.Generator, n_moves: int, step: float) -> np.ndarray:  # type: ignore[no-untyped-def]
    """KalmanIDMModel.mh_sweeps for ``kind`` ``"independent"`` or ``"delayed"``."""
    if kind == "independent":
        return independent_sweeps(model, state, cum_ll, obs, rows, t_end, rng, n_moves)
    if kind == "delayed":
        return delayed_sweeps(model, state, cum_ll, obs, rows, t_end, rng, n_moves, step)
    raise ValueError(f"unknown sweep kind {kind!r}")
