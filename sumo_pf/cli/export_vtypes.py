"""``sumo-pf export-vtypes``: a drivers table -> SUMO additional file of IDM vTypes."""
from __future__ import annotations

import argparse
import sys

from sumo_pf.cli.args import step_length, vehicle_length, vehicle_width


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("drivers", help="drivers table (sumo-pf estimate, or fit --per-driver)")
    parser.add_argument("--out", required=True, help="additional file to write (drivers.add.xml)")
    # ranges: sumo_pf.cli.args._ranges (the Tracks schema's bounds); shown when refused
    parser.add_argument("--length", type=vehicle_length, default=4.5,
                        help="vehicle length, m, for drivers without their own; a length the data "
                        "may hold (default 4.5)")
    parser.add_argument("--width", type=vehicle_width, default=1.8,
                        help="vehicle width, m, for drivers without their own; a width the data "
                        "may hold (default 1.8)")
    parser.add_argument("--step-length", type=step_length, default=0.1,
                        help="simulation step the types are for, s: stepping and actionStepLength; "
                        "a time step the data may have (default 0.1)")
    parser.add_argument("--weights", choices=("equal", "n_obs"), default="equal",
                        help="vTypeDistribution probabilities (default equal)")
    parser.add_argument("--source", default="",
                        help="text naming the source data, put in the comment (default: none)")
    parser.add_argument("--force", action="store_true",
                        help="replace an existing --out (default: refuse)")


def main(args: argparse.Namespace) -> int:
    from sumo_pf.atomic import atomic_file
    from sumo_pf.paths import check_new, check_outputs
    from sumo_pf.sumo.vtypes import export_vtypes

    check_outputs({"--out": args.out}, {"file": args.drivers})
    check_new(args.out, "--out", args.force)
    with atomic_file(args.out, force=args.force) as tmp:  # refuses a writer that came first
        info = export_vtypes(args.drivers, tmp, step_length=args.step_length, length=args.length,
                             width=args.width, weights=args.weights, source=args.source)
    print(f"{len(info.type_ids)} driver type(s) -> {args.out}")
    if info.skipped:
        ids = ", ".join(v for v, _ in info.skipped[:10]) + (" ..." if len(info.skipped) > 10 else "")
        print(f"skipped {len(info.skipped)} non-estimable driver(s): {ids}", file=sys.stderr)
    return 0
