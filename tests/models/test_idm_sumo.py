"""sumo_pf.idm agrees with SUMO 1.28's own IDM (carFollowModel="IDM", ballistic) per step.

A follower with an IDM vType drives in libsumo behind a leader replayed EXACTLY from a real
NGSIM I-80 recording (moveToXY keepRoute=2 + setSpeed, speed mode 0); every step is
compared with ``idm.idm_accel`` + ``idm.clamp_accel`` + ``idm.step`` fed the same states.
Also: free road, a start faster than v_des (SUMO's speed cap), and a hard stop behind a
standing vehicle (emergency-decel clamp, stop inside a step).

Self-contained libsumo use (not through sumo_pf.sumo, which it checks); the
network comes from sumo_pf.sumo.network; the bare libsumo run is tests/helpers.run_sumo.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sumo_pf.data.pairs import Pair, load_pairs, pair_files
from sumo_pf.models import follower as carfollowing
from sumo_pf.models import idm

from tests.helpers import run_sumo

pytestmark = pytest.mark.usefixtures("sumo")

TOL_STEP = 1e-9


def vtype_xml(type_id: str, p: idm.IDMParams, dt: float, length: float = 4.5) -> str:
    """The IDM vType under which SUMO is the textbook model (see sumo-facts.md)."""
    return (f'<vType id="{type_id}" carFollowModel="IDM" accel="{p.a_max!r}" decel="{p.b_pref!r}" '
            f'tau="{p.tau!r}" minGap="{p.d_min!r}" delta="{p.delta!r}" stepping="{dt!r}" '
            f'desiredMaxSpeed="{p.v_des!r}" maxSpeed="70" speedFactor="1" speedDev="0" '
            f'actionStepLength="{dt!r}" length="{length!r}" width="1.8" '
            f'emergencyDecel="{idm.EMERGENCY_DECEL!r}"/>')


def one_step_error(sumo: dict[str, np.ndarray], p: idm.IDMParams, dt: float,
                   leader_length: float) -> tuple[float, float]:
    """Max |x|, |v| difference between SUMO's step k -> k+1 and the numpy twin's step from
    SUMO's own state at k."""
    v = sumo["fv"][:-1]
    gap = sumo["ls"][:-1] - leader_length - sumo["fs"][:-1]  # NaN = free road
    a = idm.clamp_accel(idm.idm_accel(v, np.where(np.isnan(gap), np.inf, gap),
                                      np.nan_to_num(sumo["lv"][:-1]), p), v, dt, p)
    x1, v1 = idm.step(sumo["fs"][:-1], v, a, dt)
    return float(np.abs(x1 - sumo["fs"][1:]).max()), float(np.abs(v1 - sumo["fv"][1:]).max())


@pytest.fixture(scope="module")
def i80_pair(shared_data: Path) -> Pair:
    root = shared_data / "cf_pairs" / "i80_teryzh"
    return load_pairs(pair_files(root)[:1])[0]


def resample(pair: Pair, dt: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Leader (s, v) on a dt grid (linear interpolation of the 10 Hz record)."""
    T = int(np.floor((pair.t[-1] - pair.t[0]) / dt + 1e-9)) + 1
    tt = pair.t[0] + np.arange(T) * dt
    return np.interp(tt, pair.t, pair.s_l), np.interp(tt, pair.t, pair.v_l), T


SLOW = idm.IDMParams(v_des=6.0, tau=1.4, d_min=3.0, a_max=1.2, b_pref=1.7)  # slower than v0


@pytest.mark.parametrize("dt", [0.1, 0.04])
@pytest.mark.parametrize("name", ["default", "nlfit", "slow"])
def test_follower_behind_real_leader_matches_sumo(tmp_path, i80_pair, dt, name):
    p = SLOW if name == "slow" else idm.PRESETS[name]
    s_l, v_l, T = resample(i80_pair, dt)
    L = float(i80_pair.leader_length[0])
    s0, v0 = float(i80_pair.s_f[0]), float(i80_pair.v_f[0])
    assert name != "slow" or v0 > p.v_des  # exercises SUMO's speed cap
    sumo = run_sumo(tmp_path, dt, vtype_xml("idm", p, dt), "idm", s0, v0, T, (s_l, v_l), L,
                    v_cap=p.v_des)
    # the leader is replayed exactly, so both models see the same leader
    assert np.abs(sumo["ls"] - s_l).max() < 1e-9 and np.abs(sumo["lv"] - v_l).max() < 1e-12
    ex, ev = one_step_error(sumo, p, dt, L)
    assert ex < TOL_STEP and ev < TOL_STEP
    s, v, _ = carfollowing.simulate_follower(s_l, v_l, L, s0, v0, p, dt)
    assert np.abs(s[0] - sumo["fs"]).max() < 1e-6
    assert np.abs(v[0] - sumo["fv"]).max() < 1e-6
    assert np.nanmin(sumo["ls"] - L - sumo["fs"]) > 0  # a real car-following run, no crash


@pytest.mark.parametrize("dt", [0.1, 0.04])
@pytest.mark.parametrize("v0", [2.0, 29.0, 34.05])
def test_free_road_matches_sumo(tmp_path, dt, v0):
    """Start below, near and above v_des = 30. Above it SUMO brakes by max(b, 1.5) per step
    and lands on v_des exactly. (A start exactly n b dt above v_des would land within
    round-off ABOVE v_des, where SUMO's freeSpeed brakes against the end of the road, a
    gap the car-following twin cannot know: see idm.py.)"""
    p = idm.PRESETS["default"]
    T = int(40 / dt)
    sumo = run_sumo(tmp_path, dt, vtype_xml("idm", p, dt), "idm", 0.0, v0, T, v_cap=p.v_des)
    assert sumo["fv"][0] == v0
    ex, ev = one_step_error(sumo, p, dt, 0.0)
    assert ex < TOL_STEP and ev < TOL_STEP
    s, v, a = carfollowing.simulate_follower(np.full(T, np.inf), np.zeros(T), 0.0, 0.0, v0, p, dt)
    assert np.abs(v[0] - sumo["fv"]).max() < 1e-9
    assert np.abs(s[0] - sumo["fs"]).max() < 1e-6
    if v0 > p.v_des:  # capped: brakes by max(b, 1.5) per step down to v_des, never below
        assert a[0, 0] == pytest.approx(-p.b_pref)
        assert v[0].min() == pytest.approx(p.v_des)


@pytest.mark.parametrize("dt", [0.1, 0.04])
def test_hard_stop_behind_standing_vehicle_matches_sumo(tmp_path, dt):
    """25 m/s towards a standing car 30 m ahead: IDM wants far more than 9 m/s^2, so the
    emergency-decel clamp binds, and the follower stops inside a step."""
    p = idm.PRESETS["default"]
    T = int(10 / dt)
    s_l, v_l, L = np.full(T, 200.0), np.zeros(T), 4.5
    s0, v0 = 200.0 - L - 30.0, 25.0
    sumo = run_sumo(tmp_path, dt, vtype_xml("idm", p, dt), "idm", s0, v0, T, (s_l, v_l), L)
    ex, ev = one_step_error(sumo, p, dt, L)
    assert ex < TOL_STEP and ev < TOL_STEP
    s, v, a = carfollowing.simulate_follower(s_l, v_l, L, s0, v0, p, dt)
    assert np.abs(s[0] - sumo["fs"]).max() < 1e-9 and np.abs(v[0] - sumo["fv"]).max() < 1e-9
    assert a.min() == pytest.approx(-idm.EMERGENCY_DECEL)  # the clamp was active
    stop = int(np.flatnonzero(v[0] == 0.0)[0])
    assert -idm.EMERGENCY_DECEL < a[0, stop - 1] < 0  # last step: a = -v/dt, stop in the step
    assert v[0, -1] == 0.0 and sumo["fv"][-1] == 0.0
