"""The maths of a run: real RMSE vs the paper's mean error, collisions, off-road, SUMO's log."""
from __future__ import annotations

import numpy as np
import pytest

from sumo_pf.evaluation import metrics
from sumo_pf.data.tracks import Lane, Road
from sumo_pf.sumo.state import CollisionCounter


def test_rmse_is_a_real_root_mean_square_and_differs_from_the_papers_mean():
    rng = np.random.default_rng(3)
    err = np.abs(rng.normal(0, 2, size=(7, 11)))
    r = metrics.rmse(err)
    m = metrics.mean_error(err)
    for k in range(7):
        assert r[k] == pytest.approx(np.sqrt(np.sum(err[k] ** 2) / 11), rel=1e-12)
        assert m[k] == pytest.approx(np.sum(err[k]) / 11, rel=1e-12)
    assert np.all(r >= m)  # RMS >= mean, strictly unless all errors are equal
    assert np.all(r > m)


def test_errors_ignore_absent_vehicles():
    err = np.array([[3.0, 4.0, np.nan]])
    assert metrics.rmse(err)[0] == pytest.approx(np.sqrt(12.5))
    assert metrics.mean_error(err)[0] == pytest.approx(3.5)


def test_euclidean_errors():
    e = metrics.euclidean_errors(np.array([3.0]), np.array([-4.0]), np.array([0.0]), np.array([0.0]))
    assert e[0] == pytest.approx(5.0)


def _road() -> Road:
    # three 3.5 m lanes, lane 0 an auxiliary lane existing only for 100 <= s <= 200,
    # with a 3 mm sliver between lanes 1 and 2 as borders measured from data have
    lanes = (Lane(0, 3.5, -10.5, -7.0, 100.0, 200.0, "aux"),
             Lane(1, 3.5, -7.0, -3.503, 0.0, 300.0),
             Lane(2, 3.5, -3.5, 0.0, 0.0, 300.0))
    return Road(lanes=lanes, s_min=0.0, s_max=300.0)


def test_offroad_footprint_against_lane_borders_and_partial_lanes():
    g = metrics.RoadGeometry.from_road(_road())
    w = 2.0
    s = np.array([50.0, 50.0, 50.0, 150.0, 150.0, 250.0, 50.0, 50.0, 310.0])
    d = np.array([-5.25,              # centre of lane 1
                  -0.99,              # left edge 1 cm over d = 0
                  -1.0,               # left edge exactly on the border: still on the road
                  -8.75,              # centre of the aux lane where it exists
                  -9.51,              # right edge 1 cm beyond the aux lane
                  -8.75,              # aux lane position after the aux lane ended
                  -3.5015,            # straddling the 3 mm sliver between lanes 1 and 2
                  -6.01,              # lane 1, right edge 1 cm over where no aux lane exists
                  -1.75])             # lane 2 beyond the recorded section: the road goes on
    off = metrics.offroad(g, s, d, np.full(len(s), w))
    assert off.tolist() == [False, True, False, False, True, True, False, True, False]
    # the tolerance forgives exactly that much overhang
    off_tol = metrics.offroad(g, s[:2], d[:2], np.full(2, w), tol=0.02)
    assert off_tol.tolist() == [False, False]


def test_offroad_on_a_real_us101_road(shared_data):
    from sumo_pf.data.readers import read

    tracks = read(shared_data / "commonroad" / "us101" / "USA_US101-9_1_T-1.xml")
    g = metrics.RoadGeometry.from_road(tracks.road)
    centres = np.array([0.5 * (l.d_left + l.d_right) for l in tracks.road.lanes])
    s = np.full(len(centres), 0.5 * (tracks.road.s_min + tracks.road.s_max))
    assert not metrics.offroad(g, s, centres, np.full(len(s), 1.8)).any()
    right = tracks.road.lane(0)
    assert metrics.offroad(g, s[:1], np.array([right.d_right + 0.89]), np.array([1.8]))[0]


def test_a_persistent_collision_is_one_event_but_counts_every_vehicle_step():
    c = CollisionCounter(targets=frozenset({"t1"}))
    c.add_step([("t1", "o1")])
    c.add_step([("o1", "t1")])          # same pair, reversed: still one event
    c.add_step([("t1", "o1"), ("o2", "o3")])
    c.add_step([])
    assert c.events == 2
    assert (c.target_events, c.other_events) == (1, 1)
    assert c.target_vehicle_steps == 3  # t1 in three steps
    assert c.other_vehicle_steps == 3 + 2  # o1 three steps, o2 and o3 once
    assert c.vehicle_steps == 8


def test_counter_splits_constructed_pairs_by_who_takes_part():
    """target-target, target-other (target collider, target victim) and other-other pairs:
    the first three are the model's events, the last is the traffic's; vehicle-steps are
    counted per vehicle role, and other-other vehicle-steps only from other-other pairs."""
    c = CollisionCounter(targets=frozenset({"t1", "t2", "t3"}))
    c.add_step([("t1", "t2")])                   # target-target: collider is a target
    c.add_step([("t3", "o1"), ("o2", "t1")])     # target ran into o1; o2 ran into target t1
    c.add_step([("o3", "o4"), ("t3", "o1")])     # other-other; t3-o1 persists (no new event)
    c.add_step([])
    assert (c.target_events, c.other_events, c.events) == (3, 1, 4)
    assert (c.target_collider_events, c.target_victim_events) == (2, 1)
    # targets: t1,t2 | t3,t1 | t3  -> 5; non-targets: o1,o2 | o3,o4,o1 -> 5
    assert c.target_vehicle_steps == 5
    assert c.other_vehicle_steps == 5
    assert c.other_other_vehicle_steps == 2     # o3 and o4 once; o1/o2 met only targets
    assert c.vehicle_steps == 10
    # cumulative (target events, target vehicle-steps) after each step, for the figures
    assert c.per_step == [(1, 2), (3, 4), (3, 5), (3, 5)]


def test_metrics_json_and_scalars_carry_the_split_and_the_recorded_baselines():
    from sumo_pf.evaluation.benchmark import scalar_metrics
    from sumo_pf.evaluation.results import SCALARS

    c = CollisionCounter(targets=frozenset({"t1"}))
    c.add_step([("o1", "t1"), ("o2", "o3")])
    m = {"rmse_position_m": [1.0], "rmse_speed_mps": [1.0], "mean_error_position_m": [1.0],
         "mean_error_speed_mps": [1.0], "collisions": c.events,
         "collisions_target": c.target_events, "collisions_other": c.other_events,
         "collisions_target_collider": c.target_collider_events,
         "collisions_target_victim": c.target_victim_events,
         "collision_vehicle_steps": c.vehicle_steps,
         "collision_vehicle_steps_target": c.target_vehicle_steps,
         "collision_vehicle_steps_other_other": c.other_other_vehicle_steps,
         "offroad": 3, "hard_brakes": 2, "emergency_braking": 0, "targets": [1],
         "recorded": {"offroad": 9, "hard_brakes": 11}}
    v = scalar_metrics(m)
    assert set(v) == set(SCALARS)
    assert (v["collisions_target"], v["collisions_target_collider"],
            v["collisions_target_victim"], v["collision_vehicle_steps_target"]) == (1, 0, 1, 1)
    assert (v["collisions_other_other"], v["collision_vehicle_steps_other_other"]) == (1, 2)
    assert (v["offroad"], v["offroad_recorded"], v["hard_brakes"], v["hard_brakes_recorded"]) == (3, 9, 2, 11)


def test_emergency_braking_lines_are_parsed_from_sumos_log():
    log = ("Warning: Vehicle 'f' performs emergency braking on lane 'road_0' with decel=9.00, "
           "wished=2.00, severity=1.00, time=0.10.\n"
           "Warning: Vehicle 'f'; collision with vehicle 'lead', lane='road_0', gap=-1.00, "
           "time=4.80, stage=move.\n"
           "Warning: Vehicle '17' performs emergency braking on lane 'road_1' with decel=9.00, "
           "wished=4.50, severity=1.00, time=12.30.\n")
    assert metrics.emergency_braking(log) == [("f", 0.1), ("17", 12.3)]


def test_per_step_counts_put_events_on_the_step_that_produced_them():
    # run starts at t = 3.0 with dt 0.1: SUMO stamps step k with its start time 3.0 + k dt
    out = metrics.per_step_counts([3.0, 3.4, 3.4, 3.5, 9.0, 2.0], t_start=3.0, dt=0.1, n_steps=5)
    assert out.tolist() == [1, 0, 0, 0, 2]
