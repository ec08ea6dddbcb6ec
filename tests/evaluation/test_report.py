"""The benchmark report: the summary table's maths on a hand-made long table, and the
REPORT.md with its tables and PNG figures."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from sumo_pf.evaluation.results import SCALARS, BenchResult, Unit
from sumo_pf.evaluation.report import results_frame, summary_table, write_report

PNG = b"\x89PNG\r\n\x1a\n"
# (model, scenario) -> (n_targets, rmse_position_5s, rmse_speed_5s)
VALUES = {
    ("const-speed", 0): (4, 6.0, 2.0), ("const-speed", 1): (1, 2.0, 1.0), ("const-speed", 2): (5, 4.0, 3.0),
    ("idm-pf", 0): (4, 3.0, 1.0), ("idm-pf", 1): (1, 5.0, 2.0), ("idm-pf", 2): (5, 1.0, 0.5),
    ("const-speed@all-sim", 0): (4, 8.0, 2.0), ("const-speed@all-sim", 1): (1, 8.0, 2.0),
    ("const-speed@all-sim", 2): (5, 8.0, 2.0),
    ("idm-pf@all-sim", 0): (4, 2.0, 1.0), ("idm-pf@all-sim", 1): (1, 4.0, 1.0),
    ("idm-pf@all-sim", 2): (5, 6.0, 1.0),
}


def _rows() -> list[dict]:
    rows = []
    for (model, scn), (n, pos, spd) in VALUES.items():
        vals = dict.fromkeys(SCALARS, 0.0)
        vals.update(n_targets=float(n), rmse_position_5s=pos, rmse_speed_5s=spd,
                    mean_error_position_5s=pos / 2, mean_error_speed_5s=spd / 2,
                    collisions_target=float(scn), collisions_target_collider=float(scn),
                    collision_vehicle_steps_target=2.0 * scn, collisions_other_other=1.0,
                    collision_vehicle_steps_other_other=4.0, offroad=2.0, offroad_recorded=5.0,
                    hard_brakes=1.0, hard_brakes_recorded=7.0)
        rows += [{"dataset": "ngsim-x", "scenario": scn, "model": model, "metric": k, "value": v}
                 for k, v in vals.items()]
    return rows


def _pooled(model: str, k: int) -> float:
    """sqrt(sum n x^2 / sum n) over the scenarios of ``model`` (k: 0 position, 1 speed)."""
    cells = [(val[0], val[1 + k]) for (m, _), val in VALUES.items() if m == model]
    return math.sqrt(sum(n * x * x for n, x in cells) / sum(n for n, _ in cells))


@pytest.fixture()
def table() -> pd.DataFrame:
    df = pd.DataFrame(_rows()).sample(frac=1.0, random_state=3)  # order must not matter
    return summary_table(results_frame(BenchResult(units=[], rows=df.to_dict("records"),
                                                   curves=[], estimates=[])))


def test_summary_mean_std_pooled_and_ratio(table):
    t = table.set_index("model")
    assert set(t.index) == {m for m, _ in VALUES}
    for model in t.index:
        pos = [VALUES[(model, s)][1] for s in range(3)]
        spd = [VALUES[(model, s)][2] for s in range(3)]
        r = t.loc[model]
        assert r["scenarios"] == 3 and r["targets"] == 10
        assert r["rmse_position_5s_mean"] == pytest.approx(sum(pos) / 3)
        mu = sum(pos) / 3
        assert r["rmse_position_5s_std"] == pytest.approx(math.sqrt(sum((x - mu) ** 2 for x in pos) / 2))
        assert r["rmse_speed_5s_mean"] == pytest.approx(sum(spd) / 3)
        # pooled: the root of the mean square over every target of every scenario
        assert r["rmse_position_5s_pooled"] == pytest.approx(_pooled(model, 0))
        assert r["rmse_speed_5s_pooled"] == pytest.approx(_pooled(model, 1))
        assert r["collisions_target"] == 0 + 1 + 2 and r["hard_brakes"] == 3
        assert r["collisions_target_collider"] == 3 and r["collisions_target_victim"] == 0
        assert r["collision_vehicle_steps_target"] == 6
        assert (r["collisions_other_other"], r["collision_vehicle_steps_other_other"]) == (3, 12)
        assert (r["offroad"], r["offroad_recorded"], r["hard_brakes_recorded"]) == (6, 15, 21)
        assert r["mean_error_position_5s_halfrange"] == pytest.approx((max(pos) - min(pos)) / 4)
    # each condition is divided by constant speed in the SAME condition
    assert t.loc["idm-pf", "rmse_position_5s_vs_cs"] == pytest.approx(
        _pooled("idm-pf", 0) / _pooled("const-speed", 0))
    assert t.loc["idm-pf@all-sim", "rmse_position_5s_vs_cs"] == pytest.approx(
        _pooled("idm-pf@all-sim", 0) / _pooled("const-speed@all-sim", 0))
    assert t.loc["idm-pf@all-sim", "rmse_speed_5s_vs_cs"] == pytest.approx(
        _pooled("idm-pf@all-sim", 1) / 2.0)
    assert t.loc["const-speed", "rmse_speed_5s_vs_cs"] == pytest.approx(1.0)
    # the pooled value differs from the plain mean when scenarios have different sizes
    assert t.loc["idm-pf", "rmse_position_5s_pooled"] != pytest.approx(t.loc["idm-pf", "rmse_position_5s_mean"])


def _result() -> BenchResult:
    H = 5
    time_s = [0.1 * (k + 1) for k in range(H)]
    curves, estimates = [], []
    for (model, scn), (n, pos, spd) in VALUES.items():
        ramp = np.linspace(0.2, 1.0, H)
        curves.append({"dataset": "ngsim-x", "scenario": scn, "model": model, "time_s": time_s,
                       "rmse_position_m": (pos * ramp).tolist(), "rmse_speed_mps": (spd * ramp).tolist(),
                       "mean_error_position_m": (pos * ramp / 2).tolist(), "n_targets": n,
                       "events": {k: list(range(H)) for k in ("collisions", "collision_vehicle_steps",
                                                             "offroad", "hard_brakes", "emergency_braking")}})
    for scn in range(3):
        for vid in range(3):
            estimates.append({"dataset": "ngsim-x", "scenario": scn, "model": "idm-pf", "vehicle_id": vid,
                              "v_des_mean": 25.0 + vid + scn, "sigma_mean": 0.2 + 0.1 * vid,
                              "tau_mean": 1.0 + 0.2 * scn, "d_min_mean": 2.0, "a_max_mean": 1.0 + 0.1 * vid,
                              "b_pref_mean": 1.5})
        estimates.append({"dataset": "ngsim-x", "scenario": scn, "model": "idm-pf",
                          "convergence": {"step": [0, 1, 2], "v_des": [3.0, 1.0, 0.1], "tau": [0.5, 0.2, 0.05]}})
    units = [Unit(dataset="ngsim-x", index=s, scenario_dir=f"/nowhere/scene{s}", t0=1.0 + s,
                  targets=(1, 2), eligible=4, history=3.0, horizon=5.0, seed=s, models=("idm-pf",),
                  others=("replay", "idm")) for s in range(3)]
    return BenchResult(units=units, rows=_rows(), curves=curves, estimates=estimates,
                       timings={"convert": 1.0, "simulate_wall": 2.0},
                       notes=["ngsim-x: a note that must reach the report"])


def test_report_has_tables_figures_and_results(tmp_path):
    out = tmp_path / "report"
    out.mkdir()
    (out / "stale.txt").write_text("from a previous run")
    write_report(_result(), out, command="sumo-pf bench --dataset ngsim-x=somewhere",
                 settings={"scenarios": 3})
    assert not (out / "stale.txt").exists()  # the folder is replaced as a whole
    text = (out / "REPORT.md").read_text()
    assert "sumo-pf bench --dataset ngsim-x=somewhere" in text
    assert "### ngsim-x" in text and "| pos. RMSE 5 s (m) mean +- std | pooled | x const-speed |" in text
    t = summary_table(results_frame(_result())).set_index("model")
    for model in ("const-speed", "idm-pf", "idm-pf@all-sim"):
        row = [ln for ln in text.splitlines() if ln.startswith(f"| {model} | 3 | 10 |")]
        assert len(row) == 1, model
        r = t.loc[model]
        assert f"{r['rmse_position_5s_mean']:.2f} +- {r['rmse_position_5s_std']:.2f}" in row[0]
        assert f"{r['rmse_position_5s_pooled']:.2f}" in row[0]
    # the paper's metric stands beside the published NGSIM numbers
    paper = [ln for ln in text.splitlines() if ln.startswith("| idm-pf | ") and "5.9" in ln]
    assert len(paper) == 1
    assert "a note that must reach the report" in text
    for fig in ("fig_rmse.png", "fig_events.png", "fig_convergence.png", "fig_parameters.png"):
        assert f"]({fig})" in text
        assert (out / fig).read_bytes()[:8] == PNG
    res = pd.read_csv(out / "results.csv")
    assert len(res) == len(VALUES) * len(SCALARS)
    assert list(res.columns) == ["dataset", "scenario", "model", "metric", "value"]
    sc = pd.read_csv(out / "scenarios.csv")
    assert sc["scene"].tolist() == ["scene0", "scene1", "scene2"]
    summ = pd.read_csv(out / "summary.csv")
    assert set(summ["model"]) == {m for m, _ in VALUES}


def test_figures_leave_the_callers_matplotlib_backend_alone(tmp_path):
    """No ``matplotlib.use`` and no pyplot: a notebook's backend survives a report or a run."""
    import matplotlib

    from sumo_pf.evaluation import plots

    backend = lambda: dict.__getitem__(matplotlib.rcParams, "backend")  # noqa: E731 (no resolving)
    before = backend()
    write_report(_result(), tmp_path / "report")
    m = {"model": "idm-pf", "scenario": "x", "seed": 0, "targets": [1], "dt": 0.1,
         "rmse_position_m": [0.1, 0.2], "rmse_speed_mps": [0.1, 0.1],
         "mean_error_position_m": [0.1, 0.2], "events_per_step": {"collisions": [0, 1]}}
    plots.rmse_over_time(m, tmp_path / "rmse.png")
    plots.cumulative_events(m, tmp_path / "events.png")
    assert (tmp_path / "rmse.png").read_bytes()[:8] == PNG
    assert backend() == before


def test_report_tables_split_collisions_put_recorded_baselines_and_leave_off_road_out(tmp_path):
    """Collisions with a target (collider / victim, target-steps) stand apart from
    collisions between two non-targets; hard brakes stand beside the recorded baseline;
    off-road is no comparison column, and one sentence under the table says why."""
    write_report(_result(), tmp_path / "report")
    text = (tmp_path / "report" / "REPORT.md").read_text()
    header = [ln for ln in text.splitlines() if ln.startswith("| model | scen. |")]
    assert len(header) == 1
    cols = [c.strip() for c in header[0].strip("|").split("|")]
    assert cols[-3:] == ["collisions with a target: events (target ran into / was hit) / target-steps",
                         "hard brakes: model / recorded", "other-other collisions: events / veh-steps"]
    assert not any("off-road" in c for c in cols)
    row = [ln for ln in text.splitlines() if ln.startswith("| idm-pf | 3 | 10 |")]
    assert len(row) == 1
    cells = [c.strip() for c in row[0].strip("|").split("|")]
    assert len(cells) == len(cols)
    assert cells[-3:] == ["3 (3 / 0) / 6", "3 / 21", "3 / 12"]
    assert ("Off-road is compared in the lateral table below (targets move sideways with "
            "their model's lateral model) (here 6 target-steps per model against 15 for the "
            "recorded targets") in text
    # off-road and the baselines stay in results.csv / summary.csv
    res = pd.read_csv(tmp_path / "report" / "results.csv")
    assert {"offroad", "offroad_recorded", "hard_brakes_recorded", "collisions_other_other",
            "collision_vehicle_steps_other_other"} <= set(res["metric"])
    assert "collisions" not in set(res["metric"])  # no ambiguous total
    summ = pd.read_csv(tmp_path / "report" / "summary.csv")
    assert {"offroad", "offroad_recorded", "hard_brakes_recorded"} <= set(summ.columns)
