"""One clock for a run's outputs: trajectories.parquet's ``time`` and fcd.xml's timesteps
are seconds from the scenario's start, and both show the same state at the same time
(fcd.xml used to be labelled one step behind); ``recording_time`` is the recording's own."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sumo_pf.evaluation.outputs import fcd_on_scenario_clock
from sumo_pf.evaluation.prediction import predict
from sumo_pf.scenario.folder import Scenario

SAMPLE = Path(__file__).resolve().parents[2] / "scenarios" / "i80-sample"


def _fcd(xml: str) -> pd.DataFrame:
    rows = []
    for block in re.finditer(r'<timestep time="([^"]+)">(.*?)</timestep>', xml, re.S):
        for v in re.finditer(r'<vehicle id="(\d+)" x="([^"]+)"', block.group(2)):
            rows.append((float(block.group(1)), int(v.group(1)), float(v.group(2))))
    return pd.DataFrame(rows, columns=["time", "vehicle_id", "x"])


def test_fcd_and_trajectories_share_the_scenario_clock(sumo, tmp_path):
    sc = Scenario.load(SAMPLE)
    f0, dt = sc.tracks.frames[0], sc.tracks.dt
    res = predict(sc, "const-speed", targets=3, seed=1, history=1, horizon=1,
                  out=tmp_path / "r", progress=False)
    traj = pd.read_parquet(tmp_path / "r" / "trajectories.parquet")
    t0 = res.metrics["t0"]
    assert traj["time"].min() == pytest.approx(t0)  # the metrics' t0, seconds from the start
    np.testing.assert_allclose(traj["time"], (traj["frame"] - f0) * dt, atol=1e-9)
    np.testing.assert_allclose(traj["recording_time"], traj["frame"] * dt, atol=1e-9)
    fcd = _fcd((tmp_path / "r" / "fcd.xml").read_text())
    assert fcd["time"].min() == pytest.approx(t0)
    both = traj.assign(time=traj["time"].round(2)).merge(fcd, on=["time", "vehicle_id"])
    assert len(both) == len(traj)  # every target at every step, at the same time
    np.testing.assert_allclose(both["x"], both["s_sim"], atol=0.006)  # FCD's 2 decimals


@pytest.mark.parametrize("dt, first, label, want", [
    (0.1, 1000, "121.10", "21.20"),  # SUMO's label of frame 1212 -> its scenario time
    (0.04, 0, "3.96", "4.00"),      # highD's 25 Hz
    (0.1, 0, "0.00", "0.10")])
def test_fcd_relabel(dt, first, label, want):
    xml = f'<fcd-export>\n    <timestep time="{label}">\n    </timestep>\n</fcd-export>\n'.encode()
    assert f'<timestep time="{want}">'.encode() in fcd_on_scenario_clock(xml, dt, first)
