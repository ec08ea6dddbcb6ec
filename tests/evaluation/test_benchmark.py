"""`sumo-pf bench` on the bundled real NGSIM sample: honest windows, determinism across
runs, workers and Dask, replay's zero error, the scenario draw, and one-line CLI errors.

One benchmark run (module fixture) is shared by most tests so the file stays fast.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from sumo_pf.cli import main
from sumo_pf.evaluation import benchmark as B
from sumo_pf.evaluation import controllers
from sumo_pf.evaluation.results import SCALARS, BenchResult
from sumo_pf.scenario.folder import Scenario
from tests.helpers import FIXTURES

pytestmark = pytest.mark.usefixtures("sumo")

CSV = FIXTURES / "ngsim" / "i80_coifman-li_frames1000-1299.csv"
MODELS = ("replay", "const-speed", "idm-default", "idm-pf")
KW: dict[str, Any] = dict(n_scenarios=2, n_targets=5, history=3.0, horizon=5.0,
                          others=("replay",), progress=False, samples=3)


def _bench(out: Path, cache: Path, models=MODELS, seed: int = 0, workers: int = 1,
           dask: Any = None) -> BenchResult:
    ds = B.Dataset.parse(f"i80={CSV}")
    return B.bench([ds], out, seed=seed, workers=workers, dask=dask, models=models,
                   cache=cache, **KW)


@pytest.fixture(scope="module")
def tmp(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("bench")


@pytest.fixture(scope="module")
def run_a(tmp) -> tuple[BenchResult, Path]:
    out = tmp / "a"
    return _bench(out, tmp / "cache"), out


# --------------------------------------------------------------------------- honesty
class _Spy(controllers.ConstSpeed):
    """Constant speed that records what the closed loop showed it."""

    name = "spy"
    seen: list[dict[str, Any]] = []

    def prepare(self, history_tracks, target_ids, rng) -> None:
        super().prepare(history_tracks, target_ids, rng)
        f = history_tracks.df["frame"].to_numpy()
        self.rec = {"min": int(f.min()), "max": int(f.max()), "targets": tuple(target_ids),
                    "steps": [], "s0": None}
        _Spy.seen.append(self.rec)

    def accelerations(self, obs):
        self.rec["steps"].append(obs.step)
        if obs.step == 0:
            self.rec["s0"] = dict(zip(obs.ids.tolist(), obs.s.tolist()))
        return super().accelerations(obs)


def test_estimation_window_ends_at_t0_and_errors_start_after_it(tmp):
    controllers.register("spy", lambda **kw: _Spy(**kw))
    _Spy.seen.clear()
    try:
        res = _bench(tmp / "spy", tmp / "cache", models=("spy",))
    finally:
        controllers.MODELS.pop("spy", None)
    assert len(_Spy.seen) == len(res.units) == 2
    for unit, rec, curve in zip(res.units, _Spy.seen, res.curves):
        sc = Scenario.load(unit.scenario_dir)
        dt = sc.dt
        t0_frame = sc.tracks.frames[0] + int(round(unit.t0 / dt))
        h, H = int(round(unit.history / dt)), int(round(unit.horizon / dt))
        # the controller saw exactly [t0 - history, t0]: nothing of the evaluation window
        assert rec["max"] == t0_frame
        assert rec["min"] == t0_frame - h
        assert rec["targets"] == unit.targets
        # it was asked for every horizon step, starting from the recorded state at t0
        assert rec["steps"] == list(range(H))
        df = sc.tracks.df
        at_t0 = df[df["frame"] == t0_frame].set_index("vehicle_id")["s"]
        for vid, s in rec["s0"].items():
            assert s == pytest.approx(float(at_t0[vid]), abs=1e-3)
        # the errors are measured after t0 only: first at t0 + dt, last at t0 + horizon
        assert curve["time_s"][0] == pytest.approx(dt)
        assert len(curve["time_s"]) == H
        assert curve["time_s"][-1] == pytest.approx(unit.horizon)


def test_history_list_runs_every_history_on_the_same_targets(tmp, run_a):
    """``--history 1,3``: drawn once for 3 s, each unit run again with 1 s; the tables are
    the 3 s run's, and the history table pools each history over the same targets."""
    ref, ref_out = run_a
    controllers.register("spy", lambda **kw: _Spy(**kw))
    _Spy.seen.clear()
    try:
        ds = B.Dataset.parse(f"i80={CSV}")
        out = tmp / "hist"
        res = B.bench([ds], out, seed=0, models=("spy",), cache=tmp / "cache",
                      **{**KW, "history": (1.0, 3.0)})
    finally:
        controllers.MODELS.pop("spy", None)
    key = lambda us: [(u.t0, u.targets, u.history) for u in us]  # noqa: E731
    assert key(res.units) == key(ref.units)  # the same draw as a 3 s run
    assert len(_Spy.seen) == 2 * len(res.units)
    for rec, (unit, h) in zip(_Spy.seen, [(u, 3.0) for u in res.units] + [(u, 1.0) for u in res.units]):
        sc = Scenario.load(unit.scenario_dir)
        t0_frame = sc.tracks.frames[0] + int(round(unit.t0 / sc.dt))
        assert rec["max"] == t0_frame and rec["min"] == t0_frame - int(round(h / sc.dt))
        assert rec["targets"] == unit.targets
    assert len(res.rows) == len(res.units) * len(SCALARS)  # the main history's rows only
    tg = pd.read_csv(out / "targets.csv")
    ids = {h: sorted(zip(g["scenario"], g["vehicle_id"])) for h, g in tg.groupby("history")}
    assert set(ids) == {1.0, 3.0} and ids[1.0] == ids[3.0] and len(ids[3.0]) == 10
    # the spy is constant speed: at 3 s its errors are the reference run's const-speed ones
    ref_tg = pd.read_csv(ref_out / "targets.csv")
    mine = tg[tg["history"] == 3.0].set_index(["scenario", "vehicle_id"]).sort_index()
    theirs = ref_tg[ref_tg["model"] == "const-speed"].set_index(["scenario", "vehicle_id"]).sort_index()
    assert np.allclose(mine["error_position_5s"], theirs["error_position_5s"])
    assert np.allclose(mine["dv_mps"], theirs["dv_mps"])
    hist = pd.read_csv(out / "history.csv")
    assert sorted(hist["history"]) == [1.0, 3.0] and (hist["targets"] == 10).all()
    assert "## History length" in (out / "REPORT.md").read_text()
    assert "## History length" not in (ref_out / "REPORT.md").read_text()


def test_per_target_records_match_the_recording_and_the_pooled_table(run_a):
    """targets.csv: dv is the recorded speed change over the horizon, and pooling its
    squared errors over all targets gives the summary's pooled RMSE."""
    res, out = run_a
    tg = pd.read_csv(out / "targets.csv")
    for u in res.units:
        sc = Scenario.load(u.scenario_dir)
        t0_frame = sc.tracks.frames[0] + int(round(u.t0 / sc.dt))
        v = sc.tracks.df.set_index(["frame", "vehicle_id"])["v"]
        g = tg[(tg["scenario"] == u.index) & (tg["model"] == "idm-pf")]
        assert sorted(g["vehicle_id"]) == list(u.targets)
        for vid, dv in zip(g["vehicle_id"], g["dv_mps"]):
            assert dv == pytest.approx(v[(t0_frame + 50, vid)] - v[(t0_frame, vid)], abs=1e-5)
    summ = pd.read_csv(out / "summary.csv").set_index("model")
    bins = pd.read_csv(out / "bins.csv")
    for model, g in tg.groupby("model"):
        e = g["error_position_5s"].to_numpy()
        assert np.sqrt(np.mean(e * e)) == pytest.approx(summ.loc[model, "rmse_position_5s_pooled"], rel=1e-4)
        b = bins[bins["model"] == model]
        assert b["targets"].sum() == len(g)
        assert np.sqrt(np.sum(b["targets"] * b["rmse_position_5s"] ** 2) / len(g)) == \
            pytest.approx(summ.loc[model, "rmse_position_5s_pooled"], rel=1e-4)


# --------------------------------------------------------------------------- determinism
def test_same_seed_gives_identical_files(run_a, tmp):
    _, out = run_a
    _bench(tmp / "a2", tmp / "cache2")  # fresh cache: conversion redone too
    for f in ("results.csv", "summary.csv", "scenarios.csv", "targets.csv", "bins.csv",
              "samples.csv"):
        assert (tmp / "a2" / f).read_bytes() == (out / f).read_bytes(), f


def test_different_seed_draws_different_scenarios(tmp, run_a):
    res, _ = run_a
    scen = {"i80": [Path(res.units[0].scenario_dir)]}
    draws = [B.draw_units(scen, 2, 5, 3.0, 5.0, seed, MODELS, ("replay",))[0] for seed in (0, 1)]
    key = lambda us: [(u.t0, u.targets) for u in us]  # noqa: E731
    assert key(draws[0]) == key(res.units)  # the draw is the run's
    assert key(draws[0]) != key(draws[1])
    assert [u.seed for u in draws[0]] != [u.seed for u in draws[1]]


def test_two_workers_give_identical_results(run_a, tmp):
    _, out = run_a
    _bench(tmp / "w2", tmp / "cache", workers=2)
    for f in ("results.csv", "targets.csv", "samples.csv"):
        assert (tmp / "w2" / f).read_bytes() == (out / f).read_bytes(), f


def test_dask_cluster_gives_identical_results(run_a, tmp):
    distributed = pytest.importorskip("distributed", reason="the 'distributed' package is not installed")
    _, out = run_a
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        _bench(tmp / "dask", tmp / "cache", dask=client)
    assert (tmp / "dask" / "results.csv").read_bytes() == (out / "results.csv").read_bytes()


# --------------------------------------------------------------------------- replay
def test_replay_has_zero_error_inside_the_benchmark(run_a):
    res, out = run_a
    df = pd.read_csv(out / "results.csv")
    rep = df[df["model"] == "replay"].set_index(["scenario", "metric"])["value"]
    for scn in (0, 1):
        assert rep[(scn, "rmse_position_5s")] < 1e-6
        assert rep[(scn, "rmse_speed_5s")] < 1e-6
        assert rep[(scn, "n_targets")] == 5
    curves = [c for c in res.curves if c["model"] == "replay"]
    assert len(curves) == 2
    for c in curves:
        assert np.max(c["rmse_position_m"]) < 1e-6 and np.max(c["rmse_speed_mps"]) < 1e-6
    # the check is not vacuous: a real model on the same units does have an error
    cs = df[(df["model"] == "const-speed") & (df["metric"] == "rmse_position_5s")]["value"]
    assert (cs > 0.01).all()


# --------------------------------------------------------------------------- the draw
def _present_all_window(df: pd.DataFrame, t0_frame: int, h: int, H: int) -> set[int]:
    """Vehicles with a row at every frame of [t0 - h, t0 + H], counted from the table."""
    w = df[(df["frame"] >= t0_frame - h) & (df["frame"] <= t0_frame + H)]
    n = w.groupby("vehicle_id")["frame"].nunique()
    return set(n[n == h + H + 1].index.astype(int))


def test_every_drawn_unit_has_its_targets_present_over_both_windows(run_a):
    res, _ = run_a
    for u in res.units:
        sc = Scenario.load(u.scenario_dir)
        t0_frame = sc.tracks.frames[0] + int(round(u.t0 / sc.dt))
        present = _present_all_window(sc.tracks.df, t0_frame, 30, 50)
        assert len(u.targets) == 5 and len(set(u.targets)) == 5
        assert set(u.targets) <= present
        assert u.eligible == len(present)
    assert not res.notes


def test_too_many_targets_takes_all_present_with_a_note(run_a):
    res, _ = run_a
    scen = {"i80": [Path(res.units[0].scenario_dir)]}
    units, notes = B.draw_units(scen, 3, 500, 3.0, 5.0, 0, MODELS, ("replay",))
    sc = Scenario.load(units[0].scenario_dir)
    assert len(units) == 3
    for u in units:
        t0_frame = sc.tracks.frames[0] + int(round(u.t0 / sc.dt))
        present = _present_all_window(sc.tracks.df, t0_frame, 30, 50)
        assert set(u.targets) == present and 0 < len(present) < 500
    assert len(notes) == 1 and "3 of 3" in notes[0] and "fewer than 500" in notes[0]


# --------------------------------------------------------------------------- CLI errors
@pytest.mark.parametrize("args,message", [
    (["--dataset", "i80"], "expected NAME=PATH"),
    (["--dataset", "i80={tmp}/nowhere.csv"], "no such file"),
    (["--dataset", f"i80={CSV}", "--models", "const-speed,no-such-model"], "unknown"),
    (["--dataset", f"i80={CSV}", "--scenarios", "0"], "argument --scenarios: must be a positive integer"),
    (["--dataset", "i80={tmp}/bad.csv"], "bad.csv"),
    (["--dataset", f"i80={CSV}", "--history", "0.4,,3"], "argument --history: must be positive numbers"),
    (["--dataset", f"i80={CSV}", "--history", "1,-3"], "argument --history: must be positive"),
    (["--dataset", f"i80={CSV}", "--history", "1,1"], "argument --history: lists a history length twice"),
])
def test_cli_bad_input_is_one_line_exit_2_and_no_output(tmp_path, capsys, args, message):
    (tmp_path / "bad.csv").write_text("this,is,not\nngsim,data,at all\n", encoding="utf-8")
    out = tmp_path / "report"
    rc = main(["bench", "--no-progress", *[a.replace("{tmp}", str(tmp_path)) for a in args],
               "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sumo-pf bench: error:"), err
    assert message in lines[0]
    assert not out.exists()


def test_particle_filter_estimates_reach_the_report(run_a):
    res, out = run_a
    est = [e for e in res.estimates if "convergence" not in e]
    assert est and {e["model"] for e in est} == {"idm-pf"}
    for e in est:
        unit = res.units[e["scenario"]]
        assert e["vehicle_id"] in unit.targets
        assert np.isfinite(e["v_des_mean"]) and e["v_des_mean"] > 0
    assert (out / "fig_parameters.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "](fig_parameters.png)" in (out / "REPORT.md").read_text()


def test_k_samples_reach_the_report(run_a):
    """K = 3 samples of idm-pf per target, the deterministic models' one run beside them
    (K = 1, no spread; its minFDE is its 5 s error of targets.csv)."""
    res, out = run_a
    t = pd.read_csv(out / "samples.csv").set_index("model")
    n = sum(len(u.targets) for u in res.units)
    assert t.loc["idm-pf", "K"] == 3 and t.loc["idm-pf", "targets"] == n
    assert 0 <= t.loc["idm-pf", "cover_s_5s"] <= 1 and np.isfinite(t.loc["idm-pf", "nll_s_5s"])
    assert t.loc["idm-pf", "min_fde"] <= t.loc["idm-pf", "mean_fde"]
    assert t.loc["const-speed", "K"] == 1 and np.isnan(t.loc["const-speed", "nll_s_5s"])
    per = pd.read_csv(out / "targets.csv")
    cs = per[per["model"] == "const-speed"]
    assert t.loc["const-speed", "min_fde"] == pytest.approx(cs["error_position_5s"].mean(), rel=1e-5)
    assert t.loc["replay", "min_ade"] == 0.0
    text = (out / "REPORT.md").read_text()
    assert "## K posterior samples per target (K = 3" in text and "1 (no spread)" in text
