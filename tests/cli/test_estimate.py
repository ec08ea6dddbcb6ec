"""End to end: `sumo-pf estimate` on the bundled real sample, then `export-vtypes`; the
command and the Python API share one configuration."""
from __future__ import annotations


import numpy as np
import pandas as pd
import pytest
from lxml import etree

from sumo_pf.cli import main
from sumo_pf.estimation.config import ESTIMABLE, default_config
from sumo_pf.scenario.folder import Scenario

from tests.helpers import ROOT
SAMPLE = ROOT / "scenarios" / "i80-sample"


def test_estimate_then_export_carries_fixed_values_and_sizes(tmp_path, capsys):
    drivers = tmp_path / "drivers.csv"
    assert main(["estimate", "--scenario", str(SAMPLE), "--window", "0:3", "--out", str(drivers)]) == 0
    d = pd.read_csv(drivers)
    # the default configuration estimates v_des, tau, d_min, sigma and holds a_max, b_pref
    assert {"v_des_mean", "tau_mean", "d_min_mean", "sigma_mean"} <= set(d.columns)
    assert "a_max_mean" not in d and (d["a_max_fixed"] == 1.0).all() and (d["b_pref_fixed"] == 1.5).all()
    # ... and says its intervals are conditional on them (docs/calibration.md)
    assert (d["conditional_on"] == "a_max=1;b_pref=1.5").all()
    assert "intervals are conditional on the fixed a_max = 1, b_pref = 1.5" in capsys.readouterr().out
    tracks = Scenario.load(SAMPLE).tracks.df
    size = tracks.groupby("vehicle_id")["length"].median()
    assert (d["length"].to_numpy() == size.loc[d["vehicle_id"]].to_numpy()).all()
    out = tmp_path / "drivers.add.xml"
    assert main(["export-vtypes", str(drivers), "--out", str(out), "--scenario", str(SAMPLE),
                 "--speed-limit", "29.06"]) == 0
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
    (same bytes), 0 (filter only) gives a different posterior. (With the iid noise: in
    2 s the ar1 mode's deviation absorbs what tau explains, and no driver is estimable.)"""
    final_moves = default_config().final_moves
    base = ["estimate", "--scenario", str(SAMPLE), "--window", "0:2", "--particles", "200",
            "--noise", "iid", "--vehicles", ",".join(str(v) for v in _first_vehicles(4))]
    out = {}
    for name, extra in (("default", []), ("same", ["--final-moves", str(final_moves)]),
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


def test_python_api_default_is_the_cli_default(tmp_path, capsys):
    """``estimate(tracks, window)`` with no configuration gives the drivers table of
    ``sumo-pf estimate`` without flags, byte for byte (the README's snippet once gave
    v_des 28-34 m/s where the command gave ~20)."""
    import sumo_pf
    from sumo_pf.cli.estimate import drivers_with_context

    ids = _first_vehicles(3)
    cli_out, api_out = tmp_path / "cli.csv", tmp_path / "api.csv"
    assert main(["estimate", "--scenario", str(SAMPLE), "--window", "0:2",
                 "--vehicles", ",".join(map(str, ids)), "--out", str(cli_out)]) == 0
    tracks = sumo_pf.Scenario.load(SAMPLE).tracks
    est = sumo_pf.estimate(tracks, window=(0, 2), vehicles=ids)
    assert est.param_names == default_config().params  # iid noise: no rho
    drivers_with_context(est, tracks)
    est.write_csv(api_out)
    assert api_out.read_bytes() == cli_out.read_bytes()


def test_config_defaults_are_the_models_own():
    """The configuration repeats a few of the model's defaults (so --help needs no numpy);
    they must agree, and the named parameter sets must be the model's."""
    from sumo_pf.estimation.pf import model as pf_model
    from sumo_pf.estimation.pf.paper_model import PaperModel
    from sumo_pf.estimation.pf.estimate import make_model

    assert ESTIMABLE == pf_model.ALL_PARAMS
    # the model's own noise is iid (the recommended configuration's is ar1)
    flat = default_config(params=None, v_des_prior=None, fixed_values=pf_model.FIXED_DEFAULTS,
                          noise="iid")
    assert make_model(flat) == pf_model.KalmanIDMModel()
    assert make_model(flat.with_(noise="ar1")) == pf_model.KalmanIDMModel(noise="ar1")
    assert make_model(default_config("paper")) == PaperModel()


@pytest.mark.parametrize("extra, option", [
    (["--window", "0:1e12"], "--window"), (["--window", "0:3", "--vehicles", "-1"], "--vehicles"),
    (["--window", "0:3", "--vehicles", str(2**63)], "--vehicles"),
    (["--window", "0:3", "--meas-std", "1e12"], "--meas-std")])
def test_estimate_refuses_what_the_scenario_cannot_give(tmp_path, capsys, extra, option):
    """One line naming the option, exit 2, nothing written (fuzz corpus, issue 12)."""
    out = tmp_path / "d.csv"
    try:
        rc = main(["estimate", "--scenario", str(SAMPLE), *extra, "--particles", "20", "--out", str(out)])
    except SystemExit as exc:  # argparse's refusal
        rc = exc.code
    assert rc == 2 and not out.exists()
    assert option in capsys.readouterr().err


def test_noise_flag_chooses_driver_memory(tmp_path, capsys):
    """--noise ar1 adds driver memory (rho and the deviation at the end in the table); the
    default is the paper's iid noise; the paper mode refuses the flag in one line."""
    ids = ",".join(map(str, _first_vehicles(2)))
    common = ["estimate", "--scenario", str(SAMPLE), "--window", "0:2", "--vehicles", ids,
              "--particles", "50"]
    assert main(common + ["--noise", "ar1", "--out", str(tmp_path / "ar1.csv")]) == 0
    assert main(common + ["--out", str(tmp_path / "iid.csv")]) == 0
    ar1, iid = pd.read_csv(tmp_path / "ar1.csv"), pd.read_csv(tmp_path / "iid.csv")
    assert {"rho_mean", "rho_q05", "rho_q95", "e_mean", "e_std"} <= set(ar1.columns)
    assert not {"rho_mean", "e_mean"} & set(iid.columns)
    capsys.readouterr()
    assert main(common + ["--mode", "paper", "--noise", "ar1", "--out", str(tmp_path / "p.csv")]) == 2
    assert "--noise applies to --mode default only" in capsys.readouterr().err
