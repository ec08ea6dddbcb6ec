"""Which vehicle a target follows in the sublane model: only one that overlaps it sideways.

SUMO's getLeader is lane based, so a truck riding the line between two lanes is reported
as the leader (with a negative gap) of a car driving beside it in the next lane, which
would make that car's IDM brake for a vehicle it never touches. The closed loop checks
the sideways overlap and follows the nearest overlapping vehicle ahead instead.
"""
from __future__ import annotations

import pytest

import numpy as np
import pandas as pd

from sumo_pf.evaluation.prediction import predict
from sumo_pf.data.tracks import lane_road
from tests.helpers import scenario_from_rows, vehicle_rows

pytestmark = pytest.mark.usefixtures("sumo")


def _scene(tmp_path, truck_d: float):
    """Lane 0 (d -8.0..-3.5, centre -5.75): the 1.8 m wide target at d -6.75 (footprint
    -7.65..-5.85) at 20 m/s, and a car 60 m ahead at 20 m/s. A 2.5 m wide truck with its
    centre at ``truck_d``, level with the target (its rear 2 m behind the target's front)."""
    road = lane_road([(0, -8.0, -3.5), (1, -3.5, 0.0)], 0.0, 600.0)
    frames = np.arange(0, 81)
    s = lambda s0: s0 + 20.0 * frames * 0.1  # noqa: E731
    v = np.full(81, 20.0)
    target = vehicle_rows(1, frames, s(100.0), v, 0, road, d_offset=-1.0)
    ahead = vehicle_rows(2, frames, s(160.0), v, 0, road, d_offset=-1.0)
    truck = vehicle_rows(3, frames, s(116.0), v, 0, road, length=18.0, width=2.5,
                     d_offset=truck_d + 5.75)
    return scenario_from_rows(tmp_path, pd.concat([target, ahead, truck]), road)


def test_a_truck_on_the_lane_line_beside_the_target_is_not_its_leader(tmp_path):
    # centre at -3.6, just inside lane 0 (so SUMO lists it on lane 0, like a truck riding
    # the lane line): footprint -4.85..-2.35, 1 m clear of the target's
    sc = _scene(tmp_path, truck_d=-3.6)
    res = predict(sc, "idm-default", target_ids=[1], t0=1.0, history=1, horizon=5,
                  seed=0, progress=False)
    tr = res.trajectories
    assert (tr["leader_sim"] == 2).all()
    assert tr["gap_sim"].min() > 40  # it follows the car 60 m ahead
    assert res.metrics["leaders_relinked"] > 0
    assert res.metrics["hard_brakes"] == 0 and res.metrics["collisions"] == 0


def test_a_truck_that_really_overlaps_the_target_stays_its_leader(tmp_path):
    # centre at -5.0: footprint -6.25..-3.75 overlaps the target's by 0.4 m sideways
    sc = _scene(tmp_path, truck_d=-5.0)
    res = predict(sc, "const-speed", target_ids=[1], t0=1.0, history=1, horizon=5,
                  seed=0, progress=False)
    assert (res.trajectories["leader_sim"].iloc[0] == 3)
    assert res.metrics["leaders_relinked"] == 0
