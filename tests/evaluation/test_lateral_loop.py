"""Lateral motion in the closed loop: SUMO realises the commanded lateral speeds exactly,
a lane change moves the lane index, side contacts are collisions, constant velocity
extrapolates the lateral speed, and ``lateral="none"`` keeps the t0 offset."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sumo_pf.data.tracks import lane_road
from sumo_pf.evaluation.prediction import predict
from sumo_pf.models.controllers import Base

from tests.helpers import scenario_from_rows, vehicle_rows

pytestmark = pytest.mark.usefixtures("sumo")

W = 3.5
ROAD = lane_road([(0, -3 * W, -2 * W), (1, -2 * W, -W), (2, -W, 0.0)], 0.0, 600.0)
FRAMES = np.arange(0, 81)


class Sideways(Base):
    """Constant acceleration and lateral speed, whatever SUMO shows."""

    name = "sideways"

    def __init__(self, accel: float, vy: float) -> None:
        super().__init__()
        self.accel, self.vy = accel, vy

    def accelerations(self, inp):
        return np.full_like(inp.v, self.accel)

    def lateral_speeds(self, inp):
        return np.full_like(inp.v, self.vy)


def _scene(tmp_path, d_offset_other: float = 0.0, other_s0: float = 300.0):
    v = np.full(len(FRAMES), 20.0)
    target = vehicle_rows(1, FRAMES, 100.0 + 2.0 * FRAMES, v, 0, ROAD)
    other = vehicle_rows(2, FRAMES, other_s0 + 2.0 * FRAMES, v, 1, ROAD, d_offset=d_offset_other)
    return scenario_from_rows(tmp_path, pd.concat([target, other]), ROAD)


def test_a_lateral_speed_target_moves_sideways_exactly_as_commanded(tmp_path):
    sc = _scene(tmp_path)
    r = predict(sc, Sideways(accel=0.5, vy=0.6), target_ids=[1], t0=1.0, history=1, horizon=5,
                seed=0, progress=False, fcd_output=False)
    tr = r.trajectories.sort_values("step")
    k = tr["step"].to_numpy()
    t = k * 0.1
    d0 = -2.5 * W
    assert np.abs(tr["d_sim"].to_numpy() - (d0 + 0.6 * t)).max() < 1e-9
    assert np.abs(tr["s_sim"].to_numpy() - (120.0 + 20.0 * t + 0.25 * t * t)).max() < 1e-9
    assert np.abs(tr["v_sim"].to_numpy() - (20.0 + 0.5 * t)).max() < 1e-9
    assert np.abs(tr["a_sim"].to_numpy()[1:] - 0.5).max() < 1e-9  # getAcceleration
    # the centre crosses into lane 1 at d = -2W after (0.5 W / 0.6) s: SUMO's lane follows
    lane = tr["lane_sim"].to_numpy()
    crossed = d0 + 0.6 * t >= -2 * W + 1e-9
    assert (lane[crossed] == 1).all() and (lane[~crossed] == 0).all()
    m = r.metrics
    assert m["lane_changes"]["predicted"] == 1 and m["lane_changes"]["recorded"] == 0
    assert m["rmse_lateral_m"][-1] == pytest.approx(0.6 * 5.0, abs=1e-9)
    assert m["rmse_position_long_m"][-1] == pytest.approx(0.25 * 25.0, abs=1e-9)
    assert m["rmse_position_m"][-1] == pytest.approx(np.hypot(3.0, 6.25), abs=1e-9)


def test_a_target_moving_into_a_vehicle_beside_it_is_a_side_collision(tmp_path):
    sc = _scene(tmp_path, other_s0=101.0)  # 1 m ahead in the lane to the left, side by side
    hit = predict(sc, Sideways(accel=0.0, vy=1.0), target_ids=[1], t0=1.0, history=1,
                  horizon=5, seed=0, progress=False, fcd_output=False).metrics
    assert hit["collisions_target"] == 1 and hit["collision_pairs"] == [["1", "2"]]
    stay = predict(sc, Sideways(accel=0.0, vy=0.0), target_ids=[1], t0=1.0, history=1,
                   horizon=5, seed=0, progress=False, fcd_output=False).metrics
    assert stay["collisions_target"] == 0


def test_const_speed_extrapolates_the_lateral_speed_and_none_keeps_the_offset(tmp_path):
    v = np.full(len(FRAMES), 20.0)
    drift = vehicle_rows(1, FRAMES, 100.0 + 2.0 * FRAMES, v, 1, ROAD)
    drift["d"] = -W + 0.03 * (FRAMES - 40)  # 0.3 m/s to the left, into lane 2 at t0 + 3 s
    drift["lane"] = np.where(drift["d"] >= -W, 2, 1)
    sc = scenario_from_rows(tmp_path, drift, ROAD)
    cs = predict(sc, "const-speed", target_ids=[1], t0=1.0, history=1, horizon=5, seed=0,
                 progress=False, fcd_output=False)
    assert max(cs.metrics["rmse_lateral_m"]) < 1e-9
    assert max(cs.metrics["rmse_position_m"]) < 1e-9
    assert cs.metrics["lane_changes"]["true_positive"] == 1
    assert cs.metrics["lateral_model"]["model"] == "const"
    old = predict(sc, "const-speed", target_ids=[1], t0=1.0, history=1, horizon=5, seed=0,
                  progress=False, fcd_output=False, model_options={"lateral": "none"})
    d = old.trajectories["d_sim"].to_numpy()
    assert np.ptp(d) == 0.0 and old.metrics["lateral_model"] is None
    assert old.metrics["rmse_lateral_m"][-1] == pytest.approx(0.3 * 5.0, abs=1e-9)
    assert old.metrics["lane_changes"]["recall"] == 0.0
