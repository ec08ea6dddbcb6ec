"""The per-|dv| bin and per-history tables of the benchmark report, on hand-made per-target
records (no SUMO): the binning's edges, the pooled RMSE per bin (root of the mean square over
the bin's targets), the ratio to constant speed in the same bin and condition, and what
REPORT.md / the CSV files show."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from sumo_pf.evaluation.benchmark import checkpoints, histories_of, target_records
from sumo_pf.evaluation.report import (bin_table, dv_bin, history_table, markdown_bins,
                                       target_frame, write_report)
from sumo_pf.evaluation.results import BenchResult, Unit
from sumo_pf.errors import InputError
from tests.evaluation.test_report import _rows

# per target (scenario, vehicle): recorded dv (m/s); the edges are on purpose
DV = {(0, 1): 0.0, (0, 2): 0.999, (0, 3): 1.0, (1, 4): -1.0, (1, 5): -0.5, (1, 6): 3.2,
      (1, 7): -2.5}
BIN = {(0, 1): "steady", (0, 2): "steady", (0, 3): "accelerating", (1, 4): "braking",
       (1, 5): "steady", (1, 6): "accelerating", (1, 7): "braking"}
# position error at 5 s per model (and at 1 s: a fifth of it)
ERR = {"const-speed": [2.0, 1.0, 6.0, 4.0, 3.0, 8.0, 5.0],
       "idm-pf": [3.0, 2.0, 1.0, 2.0, 1.0, 2.0, 7.0],
       "const-speed@all-sim": [1.0, 1.0, 5.0, 4.0, 1.0, 5.0, 5.0],
       "idm-pf@all-sim": [2.0, 2.0, 3.0, 1.0, 2.0, 4.0, 2.0]}
KEYS = list(DV)


def _records(histories=(3.0,), scale: dict[float, float] | None = None) -> list[dict]:
    out = []
    for h in histories:
        f = (scale or {}).get(h, 1.0)
        for model, errs in ERR.items():
            for (scn, vid), e in zip(KEYS, errs):
                e = e * (f if not model.startswith("const-speed") else 1.0)
                out.append({"dataset": "ngsim-x", "scenario": scn, "history": h, "model": model,
                            "vehicle_id": vid, "dv_mps": DV[(scn, vid)],
                            "error_position_1s": e / 5, "error_position_5s": e})
    return out


def _pooled(model: str, b: str) -> float:
    e = [x for k, x in zip(KEYS, ERR[model]) if BIN[k] == b]
    return math.sqrt(sum(x * x for x in e) / len(e))


def test_dv_bins_have_their_edges_where_stated():
    dv = np.array([0.0, 0.999, -0.999, 1.0, -1.0, 7.0, -7.0, np.nan])
    assert dv_bin(dv).tolist() == ["steady", "steady", "steady", "accelerating", "braking",
                                   "accelerating", "braking", ""]


def test_pooled_rmse_per_bin_and_ratio_to_constant_speed_in_the_same_bin_and_condition():
    df = pd.DataFrame(_records()).sample(frac=1.0, random_state=5)  # order must not matter
    t = bin_table(df).set_index(["model", "bin"])
    assert len(t) == len(ERR) * 3
    for model in ERR:
        for b in ("steady", "accelerating", "braking"):
            r = t.loc[(model, b)]
            assert r["targets"] == sum(v == b for v in BIN.values())
            assert r["rmse_position_5s"] == pytest.approx(_pooled(model, b))
            assert r["rmse_position_1s"] == pytest.approx(_pooled(model, b) / 5)
            cs = "const-speed@all-sim" if model.endswith("@all-sim") else "const-speed"
            assert r["rmse_position_5s_vs_cs"] == pytest.approx(_pooled(model, b) / _pooled(cs, b))
    # steady idm-pf: sqrt((9 + 4 + 1) / 3) against constant speed's sqrt((4 + 1 + 9) / 3)
    assert t.loc[("idm-pf", "steady"), "rmse_position_5s_vs_cs"] == pytest.approx(1.0)
    assert t.loc[("idm-pf", "braking"), "rmse_position_5s"] == pytest.approx(math.sqrt((4 + 49) / 2))
    # a target without an error (absent) is not pooled, and not counted
    df2 = pd.DataFrame(_records())
    df2.loc[(df2["model"] == "idm-pf") & (df2["vehicle_id"] == 7), "error_position_5s"] = np.nan
    r = bin_table(df2).set_index(["model", "bin"]).loc[("idm-pf", "braking")]
    assert r["targets"] == 1 and r["rmse_position_5s"] == pytest.approx(2.0)


def test_bins_use_the_longest_history_and_history_table_pools_each_on_the_same_targets():
    df = pd.DataFrame(_records((0.4, 3.0), scale={0.4: 2.0}))
    t = bin_table(df).set_index(["model", "bin"])
    assert t.loc[("idm-pf", "steady"), "rmse_position_5s"] == pytest.approx(_pooled("idm-pf", "steady"))
    h = history_table(df).set_index(["model", "history"])
    allp = lambda m: math.sqrt(sum(x * x for x in ERR[m]) / len(ERR[m]))  # noqa: E731
    assert h.loc[("idm-pf", 3.0), "rmse_position_5s"] == pytest.approx(allp("idm-pf"))
    assert h.loc[("idm-pf", 0.4), "rmse_position_5s"] == pytest.approx(2 * allp("idm-pf"))
    assert h.loc[("idm-pf", 0.4), "rmse_position_5s_vs_cs"] == pytest.approx(
        2 * allp("idm-pf") / allp("const-speed"))
    assert h.loc[("idm-pf@all-sim", 3.0), "rmse_position_5s_vs_cs"] == pytest.approx(
        allp("idm-pf@all-sim") / allp("const-speed@all-sim"))
    assert (h["targets"] == len(KEYS)).all()


def test_checkpoints_are_the_whole_seconds_and_the_horizon():
    assert checkpoints([round(0.1 * (k + 1), 10) for k in range(50)]) == \
        [("1s", 9), ("2s", 19), ("3s", 29), ("4s", 39), ("5s", 49)]
    assert checkpoints([round(0.5 * (k + 1), 10) for k in range(5)]) == \
        [("1s", 1), ("2s", 3), ("2.5s", 4)]
    assert checkpoints([0.4, 0.8]) == [("0.8s", 1)]


def test_target_records_read_metrics_json():
    unit = Unit(dataset="d", index=3, scenario_dir="/nowhere", t0=1.0, targets=(7, 9), eligible=2,
                history=1.0, horizon=2.0, seed=0, models=("idm-pf",), others=("replay",))
    m = {"time_s": [0.5, 1.0, 1.5, 2.0], "targets": [7, 9], "dv_recorded_mps": [1.5, None],
         "error_position_m_per_target": [[0.1, 0.2], [0.3, 0.4], [0.5, 0.6], [0.7, None]]}
    r = target_records(m, unit, "idm-pf@all-sim")
    assert r[0] == {"dataset": "d", "scenario": 3, "history": 1.0, "model": "idm-pf@all-sim",
                    "vehicle_id": 7, "dv_mps": 1.5, "error_position_1s": 0.3,
                    "error_position_2s": 0.7}
    assert np.isnan(r[1]["dv_mps"]) and np.isnan(r[1]["error_position_2s"])
    assert r[1]["error_position_1s"] == 0.4


def test_history_list_is_sorted_distinct_positive():
    assert histories_of(3) == (3.0,)
    assert histories_of([3, 0.4, 1, 3]) == (0.4, 1.0, 3.0)
    with pytest.raises(InputError, match="--history"):
        histories_of([1.0, -1.0])
    with pytest.raises(InputError, match="--history"):
        histories_of([])


def _result(histories=(3.0,)) -> BenchResult:
    units = [Unit(dataset="ngsim-x", index=s, scenario_dir=f"/nowhere/scene{s}", t0=1.0,
                  targets=(1,), eligible=1, history=max(histories), horizon=5.0, seed=s,
                  models=("idm-pf",), others=("replay", "idm")) for s in range(2)]
    return BenchResult(units=units, rows=_rows(), curves=[], estimates=[],
                       targets=_records(histories, scale={0.4: 2.0}))


def test_report_has_the_bin_section_and_files_and_the_history_section_only_for_a_list(tmp_path):
    write_report(_result(), tmp_path / "one")
    text = (tmp_path / "one" / "REPORT.md").read_text()
    assert "## Per |dv| bin" in text and "steady (|dv| < 1 m/s)" in text
    assert "## History length" not in text and not (tmp_path / "one" / "history.csv").exists()
    section = text.split("## Per |dv| bin")[1].split("\n## ")[0]
    row = [ln for ln in section.splitlines() if ln.startswith("| idm-pf | ")]
    assert len(row) == 1
    cells = [c.strip() for c in row[0].strip("|").split("|")]
    assert cells == ["idm-pf", "3", f"{_pooled('idm-pf', 'steady'):.2f}", "1.00",
                     "2", f"{_pooled('idm-pf', 'accelerating'):.2f}",
                     f"{_pooled('idm-pf', 'accelerating') / _pooled('const-speed', 'accelerating'):.2f}",
                     "2", f"{_pooled('idm-pf', 'braking'):.2f}",
                     f"{_pooled('idm-pf', 'braking') / _pooled('const-speed', 'braking'):.2f}"]
    assert pd.read_csv(tmp_path / "one" / "bins.csv").shape[0] == 3 * len(ERR)
    assert pd.read_csv(tmp_path / "one" / "targets.csv").shape[0] == len(KEYS) * len(ERR)
    assert markdown_bins(bin_table(target_frame(_result()))) in text

    write_report(_result((0.4, 3.0)), tmp_path / "two")
    text = (tmp_path / "two" / "REPORT.md").read_text()
    assert "## History length" in text and "0.4, 3 s of history" in text
    h = pd.read_csv(tmp_path / "two" / "history.csv")
    assert sorted(set(h["history"])) == [0.4, 3.0]
    section = text.split("## History length")[1].split("\n## ")[0]
    row = [ln for ln in section.splitlines() if ln.startswith("| idm-pf | ")]
    allp = math.sqrt(sum(x * x for x in ERR["idm-pf"]) / len(ERR["idm-pf"]))
    assert len(row) == 1 and f"| {2 * allp:.2f} (" in row[0] and f"| {allp:.2f} (" in row[0]
