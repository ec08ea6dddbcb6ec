"""The report's lateral section: pooled longitudinal / lateral RMSE and lane-change
precision / recall summed over scenarios, from results rows made by hand."""
from __future__ import annotations

import math

from sumo_pf.evaluation.report import lateral_section
from sumo_pf.evaluation.results import SCALARS, BenchResult

#: scenario -> (n_targets, long, lat, lc: targets, recorded, predicted, TP, end lane correct)
ROWS = {0: (4, 3.0, 1.0, (4, 2, 1, 1, 3)), 1: (2, 6.0, 2.0, (2, 1, 3, 1, 1))}


def _result(with_lateral: bool = True) -> BenchResult:
    rows = []
    for scn, (n, lg, lt, lc) in ROWS.items():
        vals = dict.fromkeys(SCALARS, 0.0)
        vals.update(n_targets=float(n), rmse_position_5s=math.hypot(lg, lt),
                    rmse_position_long_5s=lg, rmse_lateral_5s=lt, offroad=float(scn),
                    offroad_recorded=5.0, **{f"lc_{k}": float(v) for k, v in zip(
                        ("targets", "recorded", "predicted", "true_positive", "end_lane_correct"), lc)})
        if not with_lateral:
            vals = {k: v for k, v in vals.items() if k != "rmse_lateral_5s"}
        rows += [{"dataset": "us101", "scenario": scn, "model": "idm-pf", "metric": k, "value": v}
                 for k, v in vals.items()]
    return BenchResult(units=[], rows=rows, curves=[], estimates=[])


def test_lateral_section_pools_errors_and_sums_lane_changes():
    text = lateral_section(_result())
    row = [ln for ln in text.splitlines() if ln.startswith("| idm-pf |")]
    assert len(row) == 1
    cells = [c.strip() for c in row[0].strip("|").split("|")]
    lat = math.sqrt((4 * 1.0 + 2 * 4.0) / 6)
    lg = math.sqrt((4 * 9.0 + 2 * 36.0) / 6)
    assert cells[1] == "6"
    assert cells[3] == f"{lg:.2f}" and cells[4] == f"{lat:.2f}"
    # recorded 3, predicted 4, TP 2: precision 0.50, recall 0.67; end lane 4 / 6
    assert cells[5:9] == ["3 / 4 / 2", "0.50", "0.67", "0.67"]
    assert cells[9] == "1 / 10"


def test_lateral_section_is_empty_for_results_without_lateral_metrics():
    assert lateral_section(_result(with_lateral=False)) == ""
