"""``sumo-pf replay``: replay a scenario exactly in libsumo and report the replay error."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sumo_pf.cli.args import finite_float


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", type=Path, required=True, help="scenario folder (sumo-pf convert)")
    p.add_argument("--t0", type=finite_float, help="start time (s, Tracks time; default: first frame)")
    p.add_argument("--t1", type=finite_float, help="end time (s; default: last frame)")
    p.add_argument("--out", type=Path, help="write per (vehicle, frame) recorded vs SUMO values as CSV (default: not written)")
    p.add_argument("--force", action="store_true", help="replace an existing --out (default: refuse)")


def main(args: argparse.Namespace) -> int:
    from sumo_pf.atomic import atomic_file
    from sumo_pf.paths import check_new, check_outputs
    from sumo_pf.sumo.replay import replay
    from sumo_pf.scenario.folder import Scenario

    check_outputs({"--out": args.out}, {"--scenario": args.scenario})
    check_new(args.out, "--out", args.force)
    sc = Scenario.load(args.scenario)
    res = replay(sc, t0=args.t0, t1=args.t1)
    for note in res.attrs.get("notes", ()):  # e.g. a window clipped to the data
        print(f"sumo-pf replay: note: {note}", file=sys.stderr)
    a = res.attrs
    print(f"replayed {res['vehicle_id'].nunique()} vehicles, {len(res)} vehicle-frames of {sc.name}: "
          f"max position error {a['max_error']:.3g} m; teleports {a['teleports']}, "
          f"pending {a['pending']}, collisions {a['collisions']} "
          f"({a['collisions_in_data']} in the data, {a['collisions_lane_change_artefact']} "
          f"lane-change artefacts, {a['collisions_not_in_data']} unexplained), "
          f"rows where SUMO's lane differs from the data's {a['lane_mismatch']}")
    if args.out is not None:
        with atomic_file(args.out, force=args.force) as tmp:
            res.to_csv(tmp, index=False, float_format="%.6f")
    return 0
