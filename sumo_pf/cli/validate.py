"""``sumo-pf validate``: does a calibrated SUMO study reproduce the recording?"""
from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from sumo_pf.cli.args import positive_float, positive_int, seed

#: the study's boundary beyond the section (sumo_pf.evaluation.validation.DOWNSTREAM_DEFAULT;
#: a test checks they agree: the module is not imported to build the parser)
DOWNSTREAM_DEFAULT = "open"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", type=Path, required=True, help="scenario folder (sumo-pf convert)")
    p.add_argument("--types", type=Path, required=True,
                   help="driver-type file (sumo-pf export-vtypes), loaded by SUMO as an additional file")
    p.add_argument("--out", type=Path, required=True,
                   help="folder to write: REPORT.md, metrics.json, figures, the studies' files")
    p.add_argument("--seed", type=seed, default=0,
                   help="first SUMO seed (distribution draws, Krauss' dawdling; default 0)")
    p.add_argument("--repeats", type=positive_int, default=3,
                   help="seeds per random study (seed, seed+1, ...; default 3)")
    p.add_argument("--type-prefix", default="driver_",
                   help="a vehicle's own type id is PREFIX<vehicle_id> (export-vtypes' scheme; "
                   "default driver_)")
    p.add_argument("--distribution", default=None,
                   help="vTypeDistribution id to draw from (default: the file's first; with none, "
                   "every vType of the file equally likely)")
    p.add_argument("--lane-speed", type=positive_float, default=None,
                   help="the study's lane speed limit, m/s (for types whose desired speed is "
                   "relative to the road, speedFactor; default: the recording's speed limit when "
                   "it has one (highD), else the scenario network's, 70 m/s)")
    p.add_argument("--downstream", choices=("recorded", "open"), default=DOWNSTREAM_DEFAULT,
                   help="beyond the recorded section's end: recorded = vehicles held at the "
                   "speed the recording's vehicles left the section at (its lane, that frame; the "
                   "congestion ahead of the camera), open = free road (as a plain sumo run of the "
                   "study's files) (default %(default)s)")
    p.add_argument("--bin", type=positive_float, default=None,
                   help="flow/density time bin, s (default: about 12 bins, 1 to 30 s)")
    p.add_argument("--force", action="store_true", help="replace an existing --out (default: refuse)")


def main(args: argparse.Namespace) -> int:
    from sumo_pf.evaluation.validation import validate
    from sumo_pf.paths import check_new, check_outputs

    check_outputs({"--out": args.out}, {"--scenario": args.scenario, "--types": args.types})
    check_new(args.out, "--out", args.force)
    command = "sumo-pf " + shlex.join(getattr(args, "argv", []) or [])
    res = validate(args.scenario, args.types, args.out, seed=args.seed, repeats=args.repeats,
                   prefix=args.type_prefix, distribution=args.distribution,
                   lane_speed=args.lane_speed, bin_s=args.bin, force=args.force, command=command,
                   downstream=args.downstream,
                   warn=lambda s: print(f"sumo-pf validate: warning: {s}", file=sys.stderr),
                   progress=lambda s: print(f"sumo-pf validate: running {s}", file=sys.stderr))
    info, g = res["info"], res["goal"]
    print(f"{info['vehicles']} vehicles of {info['scenario']}: {info['with_own_type']} with their "
          f"own type, {info['from_distribution']} drawn from the distribution")
    print(f"{'study':<14} {'speed KS':>9} {'headway KS':>11} {'gap KS':>8} {'speed W':>8} {'headway W':>10}")
    for m, r in res["models"].items():
        f = (lambda k, d: "n/a" if r[k][d] is None else f"{r[k][d]['mean']:.3f}")
        print(f"{m:<14} {f('speed', 'ks'):>9} {f('headway', 'ks'):>11} {f('gap', 'ks'):>8} "
              f"{f('speed', 'wasserstein'):>8} {f('headway', 'wasserstein'):>10}")
    print(f"goal (per-driver <= {g['ratio']:g} x sumo-default on speed and headway, KS and "
          f"Wasserstein): {'met' if g['met'] else 'not met'}; page: {Path(args.out) / 'REPORT.md'}")
    return 0
