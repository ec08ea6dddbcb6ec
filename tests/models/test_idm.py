"""models/idm.py: the IDM formula, its gradient, SUMO's clamps and the ballistic step."""
from __future__ import annotations

import numpy as np
import pytest

from sumo_pf.models import idm


def test_equilibrium_gap_gives_zero_acceleration():
    p = idm.PRESETS["default"]
    v = np.array([5.0, 15.0, 25.0])
    # textbook equilibrium: s_e = (d_min + v tau) / sqrt(1 - (v/v0)^4) at dv = 0
    s_e = (p.d_min + v * p.tau) / np.sqrt(1 - (v / p.v_des) ** 4)
    assert np.allclose(idm.idm_accel(v, s_e, v, p), 0.0, atol=1e-12)
    assert np.all(idm.idm_accel(v, s_e * 1.5, v, p) > 0)
    assert np.all(idm.idm_accel(v, s_e * 0.7, v, p) < 0)


def test_free_road_is_sumo_convention_and_broadcasts_over_particles():
    p = idm.IDMParams(v_des=np.array([20.0, 30.0]), tau=1.0, d_min=2.0, a_max=1.5, b_pref=2.0)
    v = np.array([[10.0], [10.0]])  # (2, 1) vs params (2,) -> (2, 2)
    a = idm.idm_accel(v, np.full((2, 1), np.inf), np.zeros((2, 1)), p)
    assert a.shape == (2, 2)
    s = max(0.0, 10.0 * 1.0 + 10.0 * (10.0 - 20.0) / (2 * np.sqrt(3.0)))
    assert a[0, 0] == pytest.approx(1.5 * (1 - 0.5 ** 4 - (s / 1e6) ** 2), abs=1e-15)
    # NaN gap = no leader too; a gap of 1e6 is NOT the same (min gap is added with a leader)
    assert idm.idm_accel(10.0, np.nan, 0.0, p)[1] == pytest.approx(a[0, 1])


def test_clamps_emergency_decel_stop_in_step_and_speed_cap():
    p = idm.PRESETS["default"]
    dt = 0.1
    # colliding: IDM asks for thousands of m/s^2 -> floored at -9
    a = idm.clamp_accel(idm.idm_accel(20.0, 0.5, 0.0, p), 20.0, dt, p)
    assert a == pytest.approx(-idm.EMERGENCY_DECEL)
    # slow car, hard braking: stops inside the step, a = -v/dt, x advances v dt / 2
    a = idm.clamp_accel(-8.0, 0.3, dt, p)
    x, v = idm.step(0.0, 0.3, a, dt)
    assert a == pytest.approx(-3.0) and v == 0.0 and x == pytest.approx(0.015)
    # faster than v_des: SUMO brakes by max(b, 1.5) per step, and lands exactly on v_des
    assert idm.clamp_accel(-0.5, 35.0, dt, p) == pytest.approx(-p.b_pref)
    assert 30.1 + idm.clamp_accel(-0.5, 30.1, dt, p) * dt == pytest.approx(30.0)
    # never more than a_max (noise may push the planned value above it)
    assert idm.clamp_accel(10.0, 5.0, dt, p) == pytest.approx(p.a_max)


def test_ballistic_step_is_constant_acceleration_kinematics():
    x, v = idm.step(np.array([0.0]), np.array([10.0]), np.array([2.0]), 0.5)
    assert x[0] == pytest.approx(10.0 * 0.5 + 0.5 * 2.0 * 0.25) and v[0] == pytest.approx(11.0)


def test_params_roundtrip():
    p = idm.PRESETS["nlfit"]
    assert idm.IDMParams.from_mapping({**p.to_dict(), "junk": 1}) == p
    assert p.with_(tau=2.0).tau == 2.0


def _scene(rng: np.random.Generator, n: int = 2000):
    v = rng.uniform(0, 35, n)
    gap = rng.uniform(0.5, 120, n)
    gap[::7] = np.inf  # free road
    vl = rng.uniform(0, 35, n)
    p = dict(v_des=rng.uniform(5, 45, n), tau=rng.uniform(0.3, 3, n), d_min=rng.uniform(0.5, 6, n),
             a_max=rng.uniform(0.3, 4, n), b_pref=rng.uniform(0.5, 5, n))
    return v, gap, vl, p


def test_idm_accel_grad_equals_idm_accel() -> None:
    """The filter's delta = 4 form (x*x, free road as a mask) is idm_accel to round-off."""
    v, gap, vl, p = _scene(np.random.default_rng(3))
    ref = idm.idm_accel(v, gap, vl, idm.IDMParams(**p))
    got, _, _ = idm.idm_accel_grad(v, gap, vl, ~np.isfinite(gap), **p)
    assert np.allclose(got, ref, rtol=1e-12, atol=1e-9)


def test_idm_gradient_matches_finite_differences() -> None:
    v, gap, vl, p = _scene(np.random.default_rng(4))
    free = ~np.isfinite(gap)
    _, dadv, dadg = idm.idm_accel_grad(v, gap, vl, free, **p, grad=True)
    h = 1e-6
    fd_v = (idm.idm_accel_grad(v + h, gap, vl, free, **p)[0] - idm.idm_accel_grad(v - h, gap, vl, free, **p)[0]) / (2 * h)
    fd_g = (idm.idm_accel_grad(v, gap + h, vl, free, **p)[0] - idm.idm_accel_grad(v, gap - h, vl, free, **p)[0]) / (2 * h)
    fd_g[free] = 0.0
    # away from the kink of max(0, .) in s*
    assert np.allclose(dadv, fd_v, rtol=1e-4, atol=1e-4)
    assert np.allclose(dadg, fd_g, rtol=1e-4, atol=1e-6)


def test_sumo_accel_limits_are_clamp_accel() -> None:
    """clip(a, lo, hi) with sumo_accel_limits is clamp_accel with the driver's
    parameters (a_max, the v_des cap and its braking floor, emergency braking, v' >= 0),
    including drivers above v_des and planned stops."""
    rng = np.random.default_rng(6)
    n, dt = 20000, 0.1
    v = rng.uniform(0, 35, n)
    p = idm.IDMParams(v_des=rng.uniform(5, 45, n), a_max=rng.uniform(0.3, 4, n),
                      b_pref=rng.uniform(0.5, 5, n))
    a = rng.normal(0, 6, n)
    lo, hi, _, _ = idm.sumo_accel_limits(v, dt, p.v_des, p.a_max, p.b_pref)
    assert (lo <= hi).all()
    ref = idm.clamp_accel(a, v, dt, p)
    # the one corner where SUMO's map is not a clip: a driver > 9 dt m/s above v_des whose
    # planned speed stays above v_des brakes beyond the emergency deceleration unclamped
    corner = ((p.v_des - v) / dt < -9.0) & (a < -9.0) & (v + a * dt > p.v_des)
    assert corner.mean() < 0.05
    assert np.allclose(np.clip(a, lo, hi)[~corner], ref[~corner], rtol=0, atol=1e-9)
    assert (np.clip(a, lo, hi) != a).mean() > 0.2
