"""Observations from Tracks: per-frame leaders, free road, unknown leaders."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sumo_pf.errors import InputError
from sumo_pf.estimation.pf import observations
from sumo_pf.data.tracks import Tracks, TracksMeta, lane_road, normalise


def _tracks() -> Tracks:
    rows = []
    for f in range(5):
        # vehicle 1 follows 2 for frames 0-1, then 3 (lane change), free at frame 4
        lead = 2 if f < 2 else (3 if f < 4 else -1)
        rows.append(dict(vehicle_id=1, frame=f, s=10.0 * f, v=10.0, leader_id=lead, length=4.0))
        rows.append(dict(vehicle_id=2, frame=f, s=30.0 + 10 * f, v=10.0, leader_id=-1, length=5.0))
        if f >= 1:
            rows.append(dict(vehicle_id=3, frame=f, s=25.0 + 10 * f, v=11.0, leader_id=-1, length=6.0))
    # vehicle 4 names leader 9, which is not in the data
    rows.append(dict(vehicle_id=4, frame=0, s=0.0, v=5.0, leader_id=9, length=4.0))
    rows.append(dict(vehicle_id=4, frame=1, s=0.5, v=5.0, leader_id=9, length=4.0))
    df = pd.DataFrame(rows)
    df = df.assign(time=df.frame * 0.1, d=-1.8, lane=0, a=0.0, width=1.8, vclass="passenger",
                   source_id=df.vehicle_id, source_lane=1)
    road = lane_road([(0, -3.6, 0.0)], 0.0, 200.0)
    return Tracks(df=normalise(df), meta=TracksMeta(dt=0.1, dataset="test"), road=road)


def test_from_tracks_leaders_per_frame() -> None:
    obs = observations.from_tracks(_tracks(), 0, 4)
    i = list(obs.vehicle_ids).index(1)
    assert np.allclose(obs.gap[i, :2], [30 - 5 - 0, 40 - 5 - 10])
    assert np.allclose(obs.gap[i, 2:4], [45 - 6 - 20, 55 - 6 - 30])
    assert np.isposinf(obs.gap[i, 4])
    assert obs.step_valid[i].all()
    j = list(obs.vehicle_ids).index(4)
    assert np.isnan(obs.gap[j, 0]) and not obs.step_valid[j].any()  # unknown leader != free
    k = list(obs.vehicle_ids).index(3)
    assert not obs.present[k, 0] and obs.n_obs[k] == 4


def test_window_errors() -> None:
    with pytest.raises(InputError, match="no data"):
        observations.from_tracks(_tracks(), 100, 200)
    with pytest.raises(InputError, match="unknown vehicle"):
        observations.from_tracks(_tracks(), 0, 4, vehicles=[77])


def test_from_arrays_one_vehicle() -> None:
    obs = observations.from_arrays(np.arange(5.0), np.ones(5), 0.1)
    assert obs.s.shape == (1, 5) and np.isposinf(obs.gap).all() and obs.step_valid.all()
