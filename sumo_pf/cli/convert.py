"""``sumo-pf convert``: data files -> a scenario folder (network, routes, FCD, sumocfg)."""
from __future__ import annotations

import argparse
from pathlib import Path

from sumo_pf.cli.args import time_range


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("inputs", nargs="+", type=Path, metavar="INPUT",
                   help="trajectory file(s) of one recording (several are concatenated)")
    p.add_argument("--out", type=Path, help="scenario folder to write (default scenarios/<name>)")
    p.add_argument("--format", default="auto", help="input format (default: detect from content)")
    p.add_argument("--location",
                   help="study area, e.g. us-101, i-80 (NGSIM CSV export; default: every "
                        "location in the file)")
    p.add_argument("--direction",
                   help="driving direction to keep (highD: upper / lower, 1 / 2; default 2, "
                        "the lower half)")
    p.add_argument("--smooth", choices=["none", "savgol", "ema"], help="smooth positions (default: none)")
    p.add_argument("--time-range", type=time_range, metavar="T0:T1",
                   help="keep only T0:T1, seconds on the input file's own clock (time = frame x dt, e.g. NGSIM Frame_ID x 0.1 s; not seconds from the scenario start; either side may be empty; default: all)")
    p.add_argument("--name", help="scenario name (default: the first input's stem)")
    p.add_argument("--force", action="store_true", help="replace an existing --out (default: refuse)")
    p.add_argument("--network", type=Path, metavar="FILE",
                   help="reuse this sumo-pf network (e.g. networks/i-80.net.xml) if its lanes "
                        "fit the recording's road, instead of building one (default: build one)")
    p.add_argument("--allow-implausible", action="store_true",
                   help="keep rows outside the plausible physical ranges (marked and counted in "
                        "the scenario's notes) instead of refusing them (default: refuse)")


def main(args: argparse.Namespace) -> int:
    from sumo_pf.paths import check_new, check_outputs
    from sumo_pf.scenario.folder import convert, safe_name, summary

    name = safe_name(args.name or args.inputs[0].stem)
    out = args.out or Path("scenarios") / name
    check_outputs({"--out": out}, {"file": args.inputs, "--network": args.network})
    check_new(out, "--out", args.force)
    direction = args.direction
    if direction is not None and direction.strip().isdigit():
        direction = int(direction)  # highD's drivingDirection 1 / 2
    smooth = None if args.smooth in (None, "none") else args.smooth
    sc = convert(args.inputs, out, format=args.format, force=args.force, name=name,
                 network=args.network, location=args.location, direction=direction, smooth=smooth,
                 time_range=args.time_range, allow_implausible=args.allow_implausible)
    print(summary(sc))
    return 0
