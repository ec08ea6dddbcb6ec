"""The out-of-view rule: near the end of the recorded section a missing leader is an
unknown gap, not free road (observations.hidden_leader_possible)."""
from __future__ import annotations

import numpy as np
import pandas as pd

from sumo_pf.data.tracks import Tracks, TracksMeta, lane_road, normalise
from sumo_pf.estimation.pf import observations
from sumo_pf.estimation.pf.estimate import free_steps
from sumo_pf.models.population import load_population


def _alone(s0: float, v: float, end: float, n: int = 30) -> Tracks:
    """One vehicle without a leader driving at v from s0, on a road recorded up to ``end``."""
    f = np.arange(n)
    df = pd.DataFrame(dict(vehicle_id=1, frame=f, s=s0 + v * 0.1 * f, v=v, leader_id=-1, length=4.5))
    df = df.assign(time=df.frame * 0.1, d=-1.8, lane=0, a=0.0, width=1.8, vclass="passenger",
                   source_id=1, source_lane=1)
    return Tracks(df=normalise(df), meta=TracksMeta(dt=0.1, dataset="test"),
                  road=lane_road([(0, -3.6, 0.0)], 0.0, end))


def test_no_leader_near_the_view_end_is_an_unknown_gap() -> None:
    pop = load_population()
    v = 10.0
    s_star = pop.d_min + pop.tau * v
    # the view ends half the rule's distance past the last position: the last frames are
    # within it, the first (29 m further back) beyond it
    limit = observations.VIEW_GAP_FACTOR * s_star
    tr = _alone(0.0, v, end=v * 0.1 * 29 + 0.5 * limit)
    obs = observations.from_tracks(tr, 0, 29)
    ahead = tr.road.s_max - obs.s[0]
    hidden = ahead <= observations.VIEW_GAP_FACTOR * s_star
    assert hidden.any() and not hidden.all()
    assert np.isnan(obs.gap[0, hidden]).all() and np.isposinf(obs.gap[0, ~hidden]).all()
    assert not obs.step_valid[0, hidden[:-1]].any() and obs.step_valid[0, ~hidden[:-1]].all()
    assert free_steps(obs)[0] == int((~hidden[:-1]).sum())


def test_far_from_the_view_end_and_pairs_are_free_road() -> None:
    tr = _alone(0.0, 10.0, end=1000.0)
    obs = observations.from_tracks(tr, 0, 29)
    assert np.isposinf(obs.gap).all() and obs.step_valid.all() and free_steps(obs)[0] == 29
    # car-following pairs have no section end: nothing changes
    pair = observations.from_arrays(np.arange(30.0), np.full(30, 10.0), 0.1)
    assert pair.view_ahead is None and pair.step_valid.all()


def test_factor_zero_switches_the_rule_off_and_a_subset_keeps_it() -> None:
    v = np.array([[0.0, 10.0, 30.0]])
    ahead = np.array([[3.0, 5.0, 40.0]])
    assert observations.hidden_leader_possible(ahead, v).all()  # all within s* (d_min ~3.1 m)
    assert not observations.hidden_leader_possible(ahead, v, factor=0.0).any()
    assert not observations.hidden_leader_possible(None, v).any()
    tr = _alone(0.0, 10.0, end=31.0)
    obs = observations.from_tracks(tr, 0, 29)
    sub = obs.subset(np.array([0]))
    assert np.array_equal(sub.view_ahead, obs.view_ahead, equal_nan=True)
    assert np.array_equal(np.isnan(sub.gap), np.isnan(obs.gap))
