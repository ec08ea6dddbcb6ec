"""The benchmark's highD path (25 Hz, 125 prediction steps) on a GENERATED highD-format
recording: real highD data may never be committed or shipped (its licence)."""
from __future__ import annotations

import pytest

import pandas as pd

from sumo_pf.evaluation.benchmark import Dataset, bench
from tests.helpers import write_highd_recording

pytestmark = pytest.mark.usefixtures("sumo")


def test_bench_runs_highd_at_25_hz(tmp_path):
    rec = tmp_path / "highd"
    write_highd_recording(rec, 1, n_vehicles=18, seed=0)
    ds = Dataset.parse(f"highd={rec}")
    assert ds.format == "highd" and [p.name for p in ds.sources()] == ["01_tracks.csv"]
    res = bench([ds], tmp_path / "out", n_scenarios=2, n_targets=4, seed=3,
                models=("replay", "const-speed"), others=("replay",), progress=False)
    steps = {len(c["time_s"]) for c in res.curves}
    assert steps == {125}  # 5 s at 25 Hz
    assert abs(res.curves[0]["time_s"][-1] - 5.0) < 1e-9
    df = pd.read_csv(tmp_path / "out" / "results.csv")
    rep = df[(df["model"] == "replay") & df["metric"].isin(["rmse_position_5s", "rmse_speed_5s"])]
    assert len(rep) == 4 and (rep["value"].abs() < 1e-6).all()
    cs = df[(df["model"] == "const-speed") & (df["metric"] == "rmse_position_5s")]
    assert (cs["value"] > 0.01).all()  # the generated drivers do change speed
