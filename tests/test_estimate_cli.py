"""End to end: `sumo-pf estimate` on the bundled real sample, then `export-vtypes`."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from lxml import etree

from sumo_pf.cli import main
from sumo_pf.scenario.folder import Scenario

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "scenarios" / "i80-sample"


def test_estimate_then_export_carries_fixed_values_and_sizes(tmp_path, capsys):
    drivers = tmp_path / "drivers.csv"
    assert main(["estimate", "--scenario", str(SAMPLE), "--window", "0:3", "--out", str(drivers)]) == 0
    d = pd.read_csv(drivers)
    # the default configuration estimates v_des, tau, d_min, sigma and holds a_max, b_pref
    assert {"v_des_mean", "tau_mean", "d_min_mean", "sigma_mean"} <= set(d.columns)
    assert "a_max_mean" not in d and (d["a_max_fixed"] == 1.0).all() and (d["b_pref_fixed"] == 1.5).all()
    tracks = Scenario.load(SAMPLE).tracks.df
    size = tracks.groupby("vehicle_id")["length"].median()
    assert (d["length"].to_numpy() == size.loc[d["vehicle_id"]].to_numpy()).all()
    out = tmp_path / "drivers.add.xml"
    assert main(["export-vtypes", str(drivers), "--out", str(out)]) == 0
    vts = etree.parse(str(out)).getroot().findall("vType")
    est = d[d["estimable"]]
    assert len(vts) == len(est) > 0
    first = est.iloc[0]
    vt = next(v for v in vts if v.get("id") == f"driver_{first['vehicle_id']}")
    assert float(vt.get("accel")) == 1.0 and float(vt.get("decel")) == 1.5
    assert float(vt.get("length")) == first["length"]
    assert abs(float(vt.get("tau")) - first["tau_mean"]) < 1e-6


def test_estimate_bad_prior_is_one_line_exit_2(tmp_path, capsys):
    rc = main(["estimate", "--scenario", str(SAMPLE), "--v-des-prior", "3:1",
               "--out", str(tmp_path / "d.csv")])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "--v-des-prior" in err
    assert not (tmp_path / "d.csv").exists()


def test_final_moves_is_passed_to_the_filter(tmp_path):
    """--final-moves K reaches the filter: the default equals the filter's own default
    (same bytes), 0 (filter only) gives a different posterior."""
    from sumo_pf.estimation.pf.estimate import DEFAULT_FINAL_MOVES

    base = ["estimate", "--scenario", str(SAMPLE), "--window", "0:2", "--particles", "200",
            "--vehicles", ",".join(str(v) for v in _first_vehicles(4))]
    out = {}
    for name, extra in (("default", []), ("same", ["--final-moves", str(DEFAULT_FINAL_MOVES)]),
                        ("zero", ["--final-moves", "0"])):
        out[name] = tmp_path / f"{name}.csv"
        assert main(base + extra + ["--out", str(out[name])]) == 0
    assert out["default"].read_bytes() == out["same"].read_bytes()
    a, b = pd.read_csv(out["default"]), pd.read_csv(out["zero"])
    assert (a["vehicle_id"] == b["vehicle_id"]).all()
    ok = a["estimable"].to_numpy()
    assert ok.sum() >= 2
    assert not np.allclose(a.loc[ok, "tau_q95"], b.loc[ok, "tau_q95"])


def _first_vehicles(n: int) -> list[int]:
    """n vehicles seen over most of the first 2 s with a leader (so they are estimable)."""
    df = Scenario.load(SAMPLE).tracks.df
    w = df[(df["time"] <= df["time"].min() + 2.0) & (df["leader_id"] >= 0)]
    counts = w.groupby("vehicle_id").size()
    return sorted(counts[counts >= 15].index)[:n]


@pytest.mark.parametrize("bad", ["-1", "1.5", "many"])
def test_final_moves_bad_value_is_one_line_exit_2(tmp_path, capsys, bad):
    rc = main(["estimate", "--scenario", str(SAMPLE), "--final-moves", bad,
               "--out", str(tmp_path / "d.csv")])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "--final-moves" in err
    assert not (tmp_path / "d.csv").exists()


def test_final_moves_refused_in_paper_mode(tmp_path, capsys):
    rc = main(["estimate", "--scenario", str(SAMPLE), "--mode", "paper", "--final-moves", "2",
               "--out", str(tmp_path / "d.csv")])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "--final-moves" in err
    assert not (tmp_path / "d.csv").exists()
