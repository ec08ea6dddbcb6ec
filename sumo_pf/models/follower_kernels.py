"""Fused numba kernel for the follower simulation behind a recorded leader.

Why: a follower simulation loops over T time steps of ~30 small numpy ops on (K,) vectors;
for a least-squares fit (K = 1..6, T ~ 300) that is pure interpreter overhead (~8 ms per
evaluation, ~1 s per driver fit). Fused over (K parameter sets x T steps) it runs in
registers in microseconds. :func:`follow` is the compiled form of
:func:`sumo_pf.models.idm.idm_accel`, :func:`sumo_pf.models.idm.clamp_accel` and
:func:`sumo_pf.models.idm.step`, operation by operation in numpy's evaluation order (no
fastmath, no FMA contraction), so it agrees with the numpy loop over those functions
(``tests/reference/follower_numpy.py``) to ~1e-14 (tests/test_carfollowing.py checks
<= 1e-12; numpy's vectorised pow is not libm's).
"""
from __future__ import annotations

import math

from sumo_pf.jit import nan_max as _max, nan_min as _min, njit
from sumo_pf.models.idm import FREE_ROAD_GAP, MIN_NEXT_SPEED_DECEL, NUMERICAL_EPS


@njit(cache=True, fastmath=False, error_model="numpy")
def follow(back, lead_v, row, s0, v0, theta, dt, emergency, z, s_out, v_out, a_out):  # type: ignore[no-untyped-def]
    """Simulate K followers for T steps into ``s_out``/``v_out``/``a_out`` (K, T).

    ``back``/``lead_v`` (L, T): the leader's back bumper and speed; follower k drives
    behind leader row ``row[k]``. ``theta`` (K, 7): v_des, tau, d_min, a_max, b_pref,
    delta, noise sigma. ``z`` (T, K) standard normals (ignored where sigma is 0; pass a
    (0, 0) array without noise).
    """
    K, T = s_out.shape
    noisy = z.shape[0] > 0
    b_floor = min(emergency, MIN_NEXT_SPEED_DECEL)
    for k in range(K):
        r = row[k]
        v_des_raw = theta[k, 0]
        tau = theta[k, 1]
        d_min = theta[k, 2]
        a_max = theta[k, 3]
        b_pref = theta[k, 4]
        delta = theta[k, 5]
        sig = theta[k, 6]
        two_sqrt_ab = 2.0 * math.sqrt(a_max * b_pref)
        v_des = _max(NUMERICAL_EPS, v_des_raw)
        b_min_next = _max(b_pref, b_floor)
        x = s0[k]
        u = v0[k]
        for t in range(T):
            s_out[k, t] = x
            v_out[k, t] = u
            # idm.idm_accel
            free_road = (u / v_des) ** delta
            gap = back[r, t] - x
            if math.isfinite(gap):
                dyn = _max(0.0, u * tau + u * (u - lead_v[r, t]) / two_sqrt_ab)
                s_star = dyn + d_min
                g = _max(NUMERICAL_EPS, gap)
            else:  # free road: SUMO's convention (gap 1e6, leader speed = v_des, no d_min)
                s_star = _max(0.0, u * tau + u * (u - v_des) / two_sqrt_ab)
                g = FREE_ROAD_GAP
            acc = a_max * (1.0 - free_road - (s_star * s_star) / (g * g))
            if noisy:
                acc = acc + sig * z[t, k]
            # idm.clamp_accel
            v_pos = _max(0.0, u + _min(acc, a_max) * dt)
            if v_pos > v_des_raw:
                v_next = _max(v_des_raw, _min(u - b_min_next * dt, v_pos))
            else:
                v_next = _max(v_pos, u - emergency * dt)
            acc = (v_next - u) / dt
            a_out[k, t] = acc
            # idm.step
            v_new = _max(0.0, u + acc * dt)
            x = x + 0.5 * (u + v_new) * dt
            u = v_new
