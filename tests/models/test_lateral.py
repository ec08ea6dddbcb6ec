"""Lateral models without SUMO: constant lateral velocity, the intent filter, the road
bound, the lane-change counts, and plug-ins that keep working."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from sumo_pf.data.tracks import lane_road
from sumo_pf.errors import InputError
from sumo_pf.evaluation.metrics import lane_changes, precision_recall
from sumo_pf.models.controllers import ConstSpeed, ControlInput, IDMController, KeywordPolicy, adapt
from sumo_pf.models.lateral import (ConstLateral, IntentLateral, RoadLanes, bound, change_target,
                                    intent_posterior, make_lateral)

W = 3.5
ROAD = lane_road([(0, -3 * W, -2 * W), (1, -2 * W, -W), (2, -W, 0.0)], 0.0, 500.0)


def history(d: np.ndarray, dt: float = 0.1, vid: int = 7) -> SimpleNamespace:
    n = len(d)
    df = pd.DataFrame({"vehicle_id": vid, "frame": np.arange(n), "s": 100.0 + 20.0 * dt * np.arange(n),
                       "d": d})
    return SimpleNamespace(df=df, dt=dt, road=ROAD)


def inp(d: float, dt: float = 0.1, width: float = 1.8) -> SimpleNamespace:
    lo, hi = RoadLanes.from_road(ROAD).span(np.array([150.0]))
    return SimpleNamespace(d=np.array([d]), dt=dt, d_min=lo + width / 2, d_max=hi - width / 2)


def test_const_lateral_extrapolates_the_last_seconds_lateral_speed():
    t = np.arange(31) * 0.1
    m = ConstLateral(window=1.0)
    m.prepare(history(-8.75 + 0.3 * t), [7])
    assert m.speeds(inp(-6.0)) == pytest.approx([0.3], abs=1e-12)
    # only the last second counts: a drift that stopped a second ago is not extrapolated
    d = np.where(t < 1.9, -8.75 + 0.3 * t, -8.75 + 0.3 * 1.9)
    m.prepare(history(d), [7])
    assert abs(m.speeds(inp(-8.0))[0]) < 1e-12


def test_the_road_bound_stops_a_footprint_at_the_outer_border_and_never_pulls_in():
    # centre range on the road: [-3W + 0.9, -0.9]; at -1.0 m a 0.3 m/s step may add 0.1 m only
    assert bound(np.array([3.0]), inp(-1.0)) == pytest.approx([1.0])  # 0.1 m in 0.1 s
    assert bound(np.array([-3.0]), inp(-1.0)) == pytest.approx([-3.0])  # inwards: free
    assert bound(np.array([1.0]), inp(-0.5)) == pytest.approx([0.0])  # already outside
    assert bound(np.array([-1.0]), inp(-0.5)) == pytest.approx([-1.0])  # not pulled, not stopped


def test_intent_posterior_tells_keep_from_a_move():
    kw = dict(dt_obs=0.5, s_keep=0.1, u=0.8, s_change=0.35, t_switch=8.0)
    assert np.argmax(intent_posterior(np.zeros(6), **kw)) == 0
    assert np.argmax(intent_posterior(np.full(6, 0.7), **kw)) == 1
    assert np.argmax(intent_posterior(np.full(6, -0.7), **kw)) == 2
    assert intent_posterior(np.array([]), **kw) == pytest.approx([1 / 3] * 3)


def test_change_target_finishes_a_change_or_starts_one_past_the_centre():
    c = np.array([-8.75, -5.25, -1.75])
    assert change_target(c, -6.0, +1.0, 0.3) == -5.25     # approaching a centre from the right
    assert change_target(c, -4.8, +1.0, 0.3) == -1.75     # 0.45 m past it: on to the next
    assert np.isnan(change_target(c, -5.1, +1.0, 0.3))    # 0.15 m: wander, not a change
    assert np.isnan(change_target(c, -1.2, +1.0, 0.3))    # no lane to the left


def test_intent_lateral_executes_a_change_under_way_smoothly_to_the_next_centre():
    t = np.arange(31) * 0.1
    d = -8.75 + 0.8 * np.clip(t - 1.0, 0.0, None)  # left at 0.8 m/s since 1 s: 1.6 m past centre
    m = IntentLateral()
    m.prepare(history(d), [7])
    assert m.info["intent"]["7"] == "left"
    pos, vys = d[-1], []
    for _ in range(100):
        vy = m.speeds(inp(pos))[0]
        vys.append(vy)
        pos += vy * 0.1
    assert pos == pytest.approx(-5.25, abs=0.02)   # the centre of the lane to the left
    assert max(vys) <= max(0.8, abs(m.vy[0])) + 1e-9 and min(vys) >= -1e-9
    # lateral acceleration <= a_lat, except on the step that lands on the centre
    steps = np.abs(np.diff(vys))
    arrival = int(np.flatnonzero(np.asarray(vys) < 1e-12)[0]) - 1
    assert np.all(np.delete(steps, [arrival - 1, arrival]) <= 0.5 * 0.1 + 1e-12)
    assert vys[arrival] < vys[arrival - 1]
    straight = IntentLateral()
    straight.prepare(history(np.full(31, -8.75)), [7])
    assert straight.info["intent"]["7"] == "keep"
    assert straight.speeds(inp(-8.75)) == pytest.approx([0.0])


def test_lane_change_counts_on_a_hand_made_case():
    # 4 targets over 3 steps (row 0 = t0): recorded: A changes left, B right, C keeps,
    # D changes left and back; predicted: A left (TP), B keeps (FN), C left (FP), D keeps.
    rec = np.array([[0, 2, 1, 1], [1, 2, 1, 2], [1, 1, 1, 1]])
    sim = np.array([[0, 2, 1, 1], [0, 2, 2, 1], [1, 2, 2, 1]])
    c = lane_changes(sim, rec)
    assert c == {"targets": 4, "recorded": 3, "predicted": 2, "true_positive": 1,
                 "end_lane_correct": 2}
    assert precision_recall(c) == (0.5, pytest.approx(1 / 3))
    # a change in the wrong direction is no true positive; unknown lanes are left out
    c2 = lane_changes(np.array([[1, 1], [0, -1]]), np.array([[1, 1], [2, 2]]))
    assert c2 == {"targets": 1, "recorded": 1, "predicted": 1, "true_positive": 0,
                  "end_lane_correct": 0}
    assert np.isnan(precision_recall({"true_positive": 0, "predicted": 0, "recorded": 0})[0])


def test_lane_of_uses_the_borders_and_the_lanes_present():
    lanes = RoadLanes.from_road(ROAD)
    got = lanes.lane_of(np.array([10.0, 10.0, 10.0, 10.0]), np.array([-9.0, -6.0, -0.1, 0.4]))
    assert got.tolist() == [0, 1, 2, 2]


def test_models_declare_their_lateral_model_and_plugins_keep_working():
    assert isinstance(ConstSpeed().lateral, ConstLateral)
    assert IDMController().lateral is None                     # the class default: none
    assert isinstance(IDMController(lateral="intent").lateral, IntentLateral)
    assert ConstSpeed(lateral="none").lateral is None
    with pytest.raises(InputError):
        make_lateral("sideways")

    class Old:  # a plug-in written before lateral motion: named arrays, no lateral_speeds
        name = "old"

        def prepare(self, history_tracks, target_ids, rng):
            pass

        def accelerations(self, v, gap, dt):
            return np.zeros_like(v)

    class New(Old):
        def lateral_speeds(self, inp):
            return np.full_like(inp.v, 0.2)

    x = np.zeros(2)
    ci = ControlInput(ids=np.array([1, 2]), v=x + 10, gap=x + 50, v_lead=x + 10, a=x, s=x, d=x,
                      lane=np.zeros(2, np.int64), length=x + 4.5, dt=0.1, step=0)
    old, new = adapt(Old()), adapt(New())
    assert isinstance(old, KeywordPolicy) and old.lateral_speeds(ci) is None
    assert old.accelerations(ci).tolist() == [0.0, 0.0]
    assert new.lateral_speeds(ci).tolist() == [0.2, 0.2]


def test_cosine_phase_reads_phase_and_duration_off_a_raised_cosine():
    from sumo_pf.models.lateral import cosine_phase

    T, u = 4.0, 0.3
    f = 0.5 * (1 - np.cos(np.pi * u))
    v = W * np.pi * np.sin(np.pi * u) / (2 * T)
    assert cosine_phase(f, v, W, 4.0, 2.0, 8.0) == pytest.approx((u, T))
    assert cosine_phase(f, 0.0, W, 5.0, 2.0, 8.0)[1] == 5.0      # no speed: the default
    assert cosine_phase(f, 10.0, W, 5.0, 2.0, 8.0)[1] == 2.0     # held to the range


def test_cosine_lateral_completes_a_change_caught_half_way_on_its_profile():
    from sumo_pf.models.lateral import CosineLateral

    # a 5 s raised-cosine change from lane 1's centre to lane 2's starting at t = 0.5 s;
    # 3 s of history, so at t0 it is half-way (phase 0.5): the model must finish it as drawn
    dt, T, ts = 0.1, 5.0, 0.5
    c1, c2 = -1.5 * W, -0.5 * W
    t = np.arange(0, 8.0 + dt / 2, dt)
    u = np.clip((t - ts) / T, 0, 1)
    d = c1 + (c2 - c1) * 0.5 * (1 - np.cos(np.pi * u))
    h = 30
    m = CosineLateral(window=0.5, s_keep=0.1)
    m.prepare(history(d[:h + 1]), [7])
    assert m.info["intent"]["7"] == "left"
    prof = m.info["cosine"]["profiles"]["7"]
    assert prof["phase"] == pytest.approx(0.5, abs=0.05)
    assert prof["duration_s"] == pytest.approx(T, rel=0.1)
    x = d[h]
    out = [x]
    for _ in range(50):
        x = x + m.speeds(inp(x))[0] * dt
        out.append(x)
    out = np.array(out)
    assert np.max(np.abs(out - d[h:])) < 0.15       # on the recorded profile
    assert out[-1] == pytest.approx(c2, abs=1e-9)   # ends on the lane centre, no overshoot
    assert np.all(np.diff(out) >= -1e-12)


def test_hold_makes_a_keep_target_hold_its_offset_at_once():
    # a small drift (0.15 m/s, under keep's spread): intent brakes it at a_lat, hold stops it
    t = np.arange(31) * 0.1
    d = -8.75 + 0.15 * t
    soft, hold = IntentLateral(), make_lateral("intent-hold")
    for m in (soft, hold):
        m.prepare(history(d), [7])
        assert m.info["intent"]["7"] == "keep"
    assert soft.speeds(inp(d[-1]))[0] > 0.05
    assert hold.speeds(inp(d[-1])) == pytest.approx([0.0])
    # a change under way is executed as without hold
    d = -8.75 + 0.8 * np.clip(t - 1.0, 0.0, None)
    a, b = IntentLateral(), make_lateral("intent-cos-hold")
    a.prepare(history(d), [7])
    b.prepare(history(d), [7])
    assert b.info["intent"]["7"] == "left" and b.speeds(inp(d[-1]))[0] > 0.3
