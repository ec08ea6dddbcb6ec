"""sumo_pf.idm: the IDM formula, SUMO's clamps and the ballistic step (pure numpy)."""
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
