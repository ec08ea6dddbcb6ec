"""Several ``sumo-pf run`` folders of the same targets side by side: one table, one figure.

Why a check first: a comparison means something only when the runs predicted the same
vehicles from the same t0 over the same horizon on the same scenario (same ``--seed``,
``--targets``, ``--history``, ``--horizon``); runs that differ are refused, naming what
differs. The table gives each run's RMSE at the horizon's end and its ratio to constant
speed (the baseline a driver model must beat), when a const-speed run is among them.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from sumo_pf.errors import InputError

#: what must agree between compared runs
SAME = ("scenario", "t0_frame", "horizon", "dt", "targets")
BASELINE = "const-speed"


def load_run(folder: str | Path) -> dict[str, Any]:
    """The metrics.json of a run folder, refused as one line when it is not one."""
    path = Path(folder) / "metrics.json"
    if not path.is_file():
        raise InputError("not a sumo-pf run folder (no metrics.json; see sumo-pf run --out)",
                         file=folder)
    try:
        m = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputError(f"metrics.json is not valid JSON ({exc})", file=path) from None
    need = ("model", "rmse_position_m", "rmse_speed_mps", *SAME)
    missing = [k for k in need if k not in m] if isinstance(m, dict) else list(need)
    if missing:
        raise InputError(f"metrics.json lacks {', '.join(missing)}", file=path)
    return m


def check_comparable(runs: list[dict[str, Any]], folders: list[Path]) -> None:
    """Refuse runs that did not predict the same targets from the same t0 (module doc)."""
    first = runs[0]
    for m, folder in zip(runs[1:], folders[1:]):
        for key in SAME:
            if m[key] != first[key]:
                shown = (f"{len(m[key])} targets vs {len(first[key])}" if key == "targets"
                         and len(m[key]) != len(first[key]) else f"{m[key]!r} vs {first[key]!r}")
                raise InputError(f"{folder} and {folders[0]} differ in {key} ({shown}): compare "
                                 "runs made with the same --scenario, --seed, --targets, "
                                 "--history and --horizon")


def table(runs: list[dict[str, Any]], folders: list[Path]) -> list[dict[str, Any]]:
    """One row per run: RMSE at the horizon's end, its ratio to constant speed, events."""
    from sumo_pf.evaluation.plots import label

    base = next((m for m in runs if m["model"] == BASELINE), None)
    rows = []
    for m, folder in zip(runs, folders):
        pos, speed = float(m["rmse_position_m"][-1]), float(m["rmse_speed_mps"][-1])
        ratio = None
        if base is not None and float(base["rmse_position_m"][-1]) > 0:
            ratio = pos / float(base["rmse_position_m"][-1])
        rows.append({"run": label(m), "folder": str(folder), "rmse_position_m": pos,
                     "rmse_speed_mps": speed, "ratio_to_const_speed": ratio,
                     "collisions_target": m.get("collisions_target"),
                     "hard_brakes": m.get("hard_brakes"), "offroad": m.get("offroad")})
    return rows


def markdown(runs: list[dict[str, Any]], rows: list[dict[str, Any]], figure: str) -> str:
    """The comparison as a short markdown page (what is compared, the table, the figure)."""
    m = runs[0]
    horizon = float(m["horizon"])
    head = (f"# {len(runs)} runs compared\n\n"
            f"Scenario {m['scenario']}, the same {len(m['targets'])} target vehicle(s), predicted "
            f"for {horizon:g} s from t0 = {float(m.get('t0', 0)):.2f} s from the scenario start "
            f"(recording time {float(m.get('t0_time', 0)):.2f} s), seed {m.get('seed')}.\n"
            f"RMSE over the targets at t0 + {horizon:g} s; ratio = position RMSE / constant "
            "speed's (below 1: better than constant speed).\n\n")
    lines = ["| run | position RMSE (m) | speed RMSE (m/s) | ratio to const-speed | "
             "collisions with a target | hard braking | off-road |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        ratio = "-" if r["ratio_to_const_speed"] is None else f"{r['ratio_to_const_speed']:.2f}"
        lines.append(f"| {r['run']} | {r['rmse_position_m']:.3f} | {r['rmse_speed_mps']:.3f} | "
                     f"{ratio} | {r['collisions_target']} | {r['hard_brakes']} | {r['offroad']} |")
    return head + "\n".join(lines) + f"\n\n![RMSE over the horizon]({figure})\n"
