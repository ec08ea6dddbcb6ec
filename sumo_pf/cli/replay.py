"""``sumo-pf replay``: replay a scenario exactly in libsumo and report the replay error."""
from __future__ import annotations

import argparse
from pathlib import Path

from sumo_pf.cli.args import finite_float


def time_span(t0: float, t1: float, origin: float) -> str:
    """``t = A..B s from the scenario start (recording time C..D s)``: a window in the one
    clock of every time option and, beside it, in the recording's own clock (``origin`` =
    the recording time of the scenario's first frame)."""
    return (f"t = {t0:.6g}..{t1:.6g} s from the scenario start (recording time "
            f"{origin + t0:.6g}..{origin + t1:.6g} s)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", type=Path, required=True, help="scenario folder (sumo-pf convert)")
    p.add_argument("--t0", type=finite_float,
                   help="start, s from the scenario's start (the clock of every time option; a "
                        "time outside the scenario is refused; default: 0, the first frame)")
    p.add_argument("--t1", type=finite_float,
                   help="end, s from the scenario's start, not before --t0 (default: the last frame)")
    p.add_argument("--out", type=Path,
                   help="write per (vehicle, frame) recorded vs SUMO values as CSV, with time (s "
                        "from the scenario start) and recording_time (default: not written)")
    p.add_argument("--force", action="store_true", help="replace an existing --out (default: refuse)")


def main(args: argparse.Namespace) -> int:
    from sumo_pf.atomic import atomic_file
    from sumo_pf.paths import check_new, check_outputs
    from sumo_pf.sumo.replay import replay
    from sumo_pf.scenario.folder import Scenario

    check_outputs({"--out": args.out}, {"--scenario": args.scenario})
    check_new(args.out, "--out", args.force)
    sc = Scenario.load(args.scenario)
    res = replay(sc, t0=args.t0, t1=args.t1, names=("--t0", "--t1"))
    a = res.attrs
    print(f"replayed {res['vehicle_id'].nunique()} vehicles, {len(res)} vehicle-frames of {sc.name}, "
          f"{time_span(res['time'].min(), res['time'].max(), sc.tracks.frames[0] * sc.tracks.dt)}: "
          f"max position error {a['max_error']:.3g} m; teleports {a['teleports']}, "
          f"pending {a['pending']}, collisions {a['collisions']} "
          f"({a['collisions_in_data']} in the data, {a['collisions_lane_change_artefact']} "
          f"lane-change artefacts, {a['collisions_not_in_data']} unexplained), "
          f"rows where SUMO's lane differs from the data's {a['lane_mismatch']}")
    if args.out is not None:
        with atomic_file(args.out, force=args.force) as tmp:
            res.to_csv(tmp, index=False, float_format="%.6f")
    return 0
