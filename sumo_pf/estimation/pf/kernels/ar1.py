"""The default model's EKF with AR(1) acceleration noise (``FilterConfig.noise="ar1"``):
one step for all vehicles (KalmanIDMModel.loglik) and the whole-window re-run
(KalmanIDMModel.score), fused per particle.

The latent state per particle is (x, v, e): position, speed, and the driver's current
deviation from its IDM, ``a = clip(a_IDM(x, v) + e)``, with
``e_{k+1} = rho e_k + sqrt(1 - rho^2) sigma w_k`` (stationary std sigma). The deviation is
a linear-Gaussian state, so it is tracked by the same Kalman filter as (x, v) and
marginalised, not sampled (Rao-Blackwellised). It cannot be read off the data instead:
NGSIM positions carry ~3 cm of noise, so a second difference at 10 Hz has ~7 m/s^2 of it.
SUMO's clamps are handled by statistical linearisation around e ~ N(m_e, P_ee): the
applied acceleration's mean is the clipped Gaussian's mean and its gain on (x, v, e) is the
probability of lying inside the clamps (the iid kernel, :mod:`.ekf`, does the same with
sigma in place of sqrt(P_ee)). With rho = 0 and no clamp within reach this is exactly the
iid model (tests/estimation/pf/test_memory.py).

Written as one scalar loop per particle (not vectorised like :mod:`.ekf`, and no fused MH
sweep: the final moves run the filter's generic move on :func:`ar1_window`): the whole
filter costs ~2.6x the iid one's CPU time (``tools/tune_memory.txt``); vectorising it as
:mod:`.ekf` is vectorised is the way to win that back.
"""
from __future__ import annotations

import math

import numpy as np

from sumo_pf.jit import nan_max as _max, nan_min as _min, njit
from sumo_pf.estimation.pf.kernels.ekf import CLIP_TAIL, LOG_2PI, PK_ROWS, UNCLAMPED_HI, ekf_params
from sumo_pf.models.idm import EMERGENCY_DECEL, FREE_ROAD_GAP, NUMERICAL_EPS

#: latent arrays of the AR(1) state, in the kernels' argument order
AR1_LATENT: tuple[str, ...] = ("mx", "mv", "me", "pxx", "pxv", "pxe", "pvv", "pve", "pee")
_SQRT1_2 = 1.0 / math.sqrt(2.0)
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)


@njit(cache=True, fastmath=False, error_model="numpy")
def ar1_row(pk, rho, mx, mv, me, pxx, pxv, pxe, pvv, pve, pee, rr, fr, lb, vl, sn, dt, out):  # type: ignore[no-untyped-def]
    """One EKF step of one vehicle's N particles: ``pk`` from :func:`ekf.ekf_params`,
    ``rho`` (N,) the per-STEP correlation, the latent (N,) arrays updated in place, the
    log-likelihood of the observed position ``sn`` to ``out`` (N,)."""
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
        upper = pk[8, j] > 0.5
        r = rho[j]
        x = mx[j]
        v = mv[j]
        # the IDM and its gradient at the latent mean (ekf._ekf_row, loop 1)
        v_pred = v_des if fr else vl
        dv = v - v_pred
        dyn = (dv * inv_2sab + tau) * v
        pos = 1.0 if dyn > 0.0 else 0.0
        dyn = _max(dyn, 0.0)
        s_star = dyn + (0.0 if fr else d_min)
        g = FREE_ROAD_GAP if fr else lb - x
        g = _max(g, NUMERICAL_EPS)
        inv_g = 1.0 / g
        ratio = s_star * inv_g
        rv = v * inv_vd
        rv2 = rv * rv
        acc = a_max * (1.0 - (rv2 * rv2 + ratio * ratio))
        ds = ((v + dv) * inv_2sab + tau) * pos
        two_r_over_g = 2.0 * ratio * inv_g
        dadv = a_max * (rv2 * rv * (-4.0) * inv_vd - two_r_over_g * ds)
        dadg = 0.0 if fr else a_max * two_r_over_g * ratio
        back = -v * inv_dt
        lo = _max(-EMERGENCY_DECEL, back)
        dlo = -inv_dt if back > -EMERGENCY_DECEL else 0.0
        cap = (v_des - v) * inv_dt
        hi = _min(a_max, _max(cap, b_min)) if upper else UNCLAMPED_HI
        dhi = -inv_dt if (upper and cap < a_max and cap > b_min) else 0.0
        # the clipped Gaussian of a_IDM + e, e ~ N(me, pee)
        se = math.sqrt(_max(pee[j], 1e-12))
        mu = acc + me[j]
        al = (lo - mu) / se
        be = (hi - mu) / se
        if al > -CLIP_TAIL:
            pa = _INV_SQRT_2PI * math.exp(-0.5 * al * al)
            Pa = 0.5 * math.erfc(-al * _SQRT1_2)
        else:
            pa = 0.0
            Pa = 0.0
        if be < CLIP_TAIL:
            pb = _INV_SQRT_2PI * math.exp(-0.5 * be * be)
            Qb = 0.5 * math.erfc(be * _SQRT1_2)
        else:
            pb = 0.0
            Qb = 0.0
        pin = (1.0 - Pa) - Qb
        c = _min(_max(0.0, al), be)
        m1 = (al - c) * Pa + (be - c) * Qb + (pa - pb) - c * pin
        a_mean = mu + se * (c + m1)
        ax = -dadg * pin
        av = dadv * pin + dlo * Pa + dhi * Qb
        ae = pin
        # predict: F = [[1 + h2 ax, dt + h2 av, h2 ae], [dt ax, 1 + dt av, dt ae], [0, 0, rho]]
        f11 = 1.0 + h2 * ax
        f12 = dt + h2 * av
        f13 = h2 * ae
        f21 = dt * ax
        f22 = 1.0 + dt * av
        f23 = dt * ae
        a11 = pxx[j]
        a12 = pxv[j]
        a13 = pxe[j]
        a22 = pvv[j]
        a23 = pve[j]
        a33 = pee[j]
        # rows of F P
        b11 = f11 * a11 + f12 * a12 + f13 * a13
        b12 = f11 * a12 + f12 * a22 + f13 * a23
        b13 = f11 * a13 + f12 * a23 + f13 * a33
        b21 = f21 * a11 + f22 * a12 + f23 * a13
        b22 = f21 * a12 + f22 * a22 + f23 * a23
        b23 = f21 * a13 + f22 * a23 + f23 * a33
        nxx = b11 * f11 + b12 * f12 + b13 * f13
        nxv = b11 * f21 + b12 * f22 + b13 * f23
        nxe = b13 * r
        nvv = b21 * f21 + b22 * f22 + b23 * f23
        nve = b23 * r
        nee = r * r * a33 + (1.0 - r * r) * sig * sig
        xp = x + v * dt + a_mean * h2
        vp = _max(v + a_mean * dt, 0.0)
        ep = r * me[j]
        # update with the observed position (H = [1, 0, 0])
        S = nxx + rr
        inv_S = 1.0 / S
        innov = sn - xp
        out[j] = -0.5 * (innov * innov * inv_S + math.log(S) + LOG_2PI)
        kx = nxx * inv_S
        kv = nxv * inv_S
        ke = nxe * inv_S
        mx[j] = xp + kx * innov
        mv[j] = vp + kv * innov
        me[j] = ep + ke * innov
        pxx[j] = nxx - kx * nxx
        pxv[j] = nxv - kx * nxv
        pxe[j] = nxe - kx * nxe
        pvv[j] = nvv - kv * nxv
        pve[j] = nve - kv * nxe
        pee[j] = nee - ke * nxe


@njit(cache=True, fastmath=False, error_model="numpy")
def step_rho(theta_i, rcol, dt, rho):  # type: ignore[no-untyped-def]
    """``rho`` (N,) = the per-step correlation rho_1s ** dt of particles ``theta_i`` (N, P)."""
    for j in range(rho.shape[0]):
        rho[j] = theta_i[j, rcol] ** dt


@njit(cache=True, fastmath=False, error_model="numpy")
def ar1_step(theta, col, rcol, fixed, mx, mv, me, pxx, pxv, pxe, pvv, pve, pee, r2, free,
             lead_back, lead_v, s_next, valid, dt, out):  # type: ignore[no-untyped-def]
    """One step of all vehicles (KalmanIDMModel.loglik, ``noise="ar1"``): the latent
    state in place, log-likelihoods to ``out`` (V, N); an invalid step weighs nothing and
    leaves the state as it is (it restarts at the vehicle's next valid step)."""
    V, N = mx.shape
    pk = np.empty((PK_ROWS, N))
    rho = np.empty(N)
    for i in range(V):
        if not valid[i]:
            for j in range(N):
                out[i, j] = 0.0
            continue
        ekf_params(theta[i], col, fixed, pk)
        step_rho(theta[i], rcol, dt, rho)
        ar1_row(pk, rho, mx[i], mv[i], me[i], pxx[i], pxv[i], pxe[i], pvv[i], pve[i], pee[i],
                r2[i], free[i], lead_back[i], lead_v[i], s_next[i], dt, out[i])


@njit(cache=True, fastmath=False, error_model="numpy")
def ar1_window(theta, rows, col, rcol, fixed, r2, pvv0, s, v, present, step_valid, free,
               lead_back, lead_v, dt, t_end, ll, mx, mv, me, pxx, pxv, pxe, pvv, pve, pee):  # type: ignore[no-untyped-def]
    """Steps 0..t_end from the start of the data for particles ``theta`` (R, N, P) of
    vehicles ``rows``: ``ll`` (R, N) the summed log-likelihoods (in step order), the final
    latent state to ``mx``..``pee`` (R, N). The same numbers as a restart then
    :func:`ar1_step` per step (what :meth:`KalmanIDMModel.score` re-runs)."""
    R, N = ll.shape
    out = np.empty(N)
    pk = np.empty((PK_ROWS, N))
    rho = np.empty(N)
    for r in range(R):
        i = rows[r]
        th = theta[r]
        ekf_params(th, col, fixed, pk)
        step_rho(th, rcol, dt, rho)
        for j in range(N):
            ll[r, j] = 0.0
            mx[r, j] = 0.0
            mv[r, j] = 0.0
            me[r, j] = 0.0
            pxx[r, j] = 0.0
            pxv[r, j] = 0.0
            pxe[r, j] = 0.0
            pvv[r, j] = 0.0
            pve[r, j] = 0.0
            pee[r, j] = 0.0
        for t in range(t_end + 1):
            if present[i, t] and not (t > 0 and step_valid[i, t - 1]):
                s0 = s[i, t]
                v0 = v[i, t]
                for j in range(N):
                    mx[r, j] = s0
                    mv[r, j] = v0
                    me[r, j] = 0.0
                    pxx[r, j] = r2[r]
                    pxv[r, j] = 0.0
                    pxe[r, j] = 0.0
                    pvv[r, j] = pvv0[r]
                    pve[r, j] = 0.0
                    pee[r, j] = pk[6, j] * pk[6, j]
            if not step_valid[i, t]:
                continue
            ar1_row(pk, rho, mx[r], mv[r], me[r], pxx[r], pxv[r], pxe[r], pvv[r], pve[r],
                    pee[r], r2[r], free[i, t], lead_back[i, t], lead_v[i, t], s[i, t + 1], dt, out)
            for j in range(N):
                ll[r, j] += out[j]
