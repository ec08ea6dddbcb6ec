"""End to end: `sumo-pf estimate` on the bundled real sample, then `export-vtypes`."""
from __future__ import annotations

from pathlib import Path

import pandas as pd
from lxml import etree

from sumo_pf.cli import main
from sumo_pf.scenario import Scenario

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
