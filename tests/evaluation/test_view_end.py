"""A leader that left the recorded view stays a leader of idm-pf's targets (view_end =
"unknown", sumo_pf.evaluation.view_end): at its last speed, only where it left the view
(not the lane), from t0's state in every closed loop; with "free" SUMO's scene as it is."""
from __future__ import annotations

import numpy as np
import pytest

from sumo_pf.data.tracks import lane_road
from sumo_pf.errors import InputError
from sumo_pf.evaluation.controllers import make
from sumo_pf.evaluation.view_end import HiddenLeaders
from sumo_pf.models.controllers import ControlInput
from tests.helpers import scenario_from_rows, vehicle_rows

ROAD = lane_road([(0, -3.5, 0.0)], 0.0, 200.0)
FRAMES = np.arange(0, 31)


def _inp(step: int, s, gap, v_lead) -> ControlInput:
    n = len(s)
    z = np.zeros(n)
    return ControlInput(ids=np.arange(n), v=np.full(n, 20.0), gap=np.asarray(gap, float),
                        v_lead=np.asarray(v_lead, float), a=z, s=np.asarray(s, float),
                        d=z, lane=np.zeros(n, dtype=np.int64), length=np.full(n, 4.5),
                        dt=0.1, step=step)


def _hidden(n: int) -> HiddenLeaders:
    h = HiddenLeaders()
    h.s_end, h._rear0, h._v0 = 200.0, np.full(n, np.nan), np.full(n, np.nan)
    return h


def test_a_leader_leaving_the_view_goes_on_at_its_last_speed():
    h = _hidden(2)
    # target 0 follows a leader whose rear is at 190 m (near the end), target 1 one at 100 m
    h.apply(_inp(0, [170.0, 60.0], [20.0, 40.0], [18.0, 18.0]))
    out = h.apply(_inp(1, [172.0, 62.0], [np.inf, np.inf], [np.nan, np.nan]))
    assert out.gap[0] == pytest.approx(190.0 + 1.8 - 172.0)  # moved on 18 m/s x 0.1 s
    assert out.v_lead[0] == 18.0
    assert np.isinf(out.gap[1]) and np.isnan(out.v_lead[1])  # left the lane: free road
    # a vehicle of the scene nearer than the hidden one takes over
    out = h.apply(_inp(2, [174.0, 64.0], [5.0, np.inf], [15.0, np.nan]))
    assert out.gap[0] == 5.0 and out.v_lead[0] == 15.0
    # every closed loop starts again from t0's state (K samples share one prepare)
    out = h.apply(_inp(0, [170.0, 60.0], [np.inf, np.inf], [np.nan, np.nan]))
    assert np.isinf(out.gap).all()


def test_a_leader_that_left_during_the_history_is_carried_to_t0(tmp_path):
    rows = [vehicle_rows(1, FRAMES, 150.0 + 2.0 * FRAMES, np.full(len(FRAMES), 20.0), 0, ROAD),
            vehicle_rows(2, FRAMES[:11], 180.0 + 2.0 * FRAMES[:11], np.full(11, 20.0), 0, ROAD)]
    import pandas as pd

    sc = scenario_from_rows(tmp_path, pd.concat(rows, ignore_index=True), ROAD)
    assert (sc.tracks.df.query("vehicle_id == 1 and frame <= 10")["leader_id"] == 2).all()
    h = HiddenLeaders()
    h.prepare(sc.tracks, [1])
    # vehicle 2: front 200 m at frame 10, 4.5 m long, 20 m/s for 2 s more -> rear 235.5 m
    assert h._rear0[0] == pytest.approx(200.0 - 4.5 + 40.0)
    assert h._v0[0] == 20.0


def test_the_option_is_checked_and_free_keeps_the_scene():
    assert make("idm-pf").view_end == "unknown"  # tools/tune_scene.py
    assert make("idm-pf", view_end="free").view_end == "free"
    with pytest.raises(InputError, match="view_end"):
        make("idm-pf", view_end="maybe")
