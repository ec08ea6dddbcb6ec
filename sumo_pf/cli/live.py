"""``sumo-pf live``: estimate the drivers of a running SUMO simulation while it runs.

Starts SUMO on ``-c study.sumocfg`` through libsumo (in an isolated child process), or
attaches with ``--port`` to a SUMO started with ``--remote-port``, reads the watched
vehicles each step and writes ``drivers.csv``, ``drivers.add.xml`` and ``live.json`` to
``--out`` every ``--every`` simulated seconds and at the end (see
:mod:`sumo_pf.evaluation.live`).
"""
from __future__ import annotations

import argparse

from sumo_pf.cli.args import positive_float, positive_int, seed
from sumo_pf.estimation.config import default_config

DEFAULTS = default_config()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-c", "--sumocfg", help="SUMO configuration to run through libsumo (default: none; give it or --port)")
    parser.add_argument("--port", type=positive_int,
                        help="attach through TraCI to a SUMO started with --remote-port PORT "
                        "(default: none, start SUMO with -c)")
    parser.add_argument("--host", default="localhost", help="host of --port (default localhost)")
    who = parser.add_mutually_exclusive_group()
    who.add_argument("--vehicles", help="comma-separated SUMO ids to watch (default: every vehicle)")
    who.add_argument("--vtype", help="watch the vehicles of this vType (default: every vehicle)")
    parser.add_argument("--out", required=True, help="folder for drivers.csv, drivers.add.xml, live.json")
    parser.add_argument("--every", type=positive_float, default=10.0,
                        help="write the outputs every this many simulated seconds (default 10)")
    parser.add_argument("--end", type=positive_float,
                        help="stop at this SUMO time, s (default: the configuration's end, else when the simulation ends)")
    parser.add_argument("--particles", type=positive_int, default=DEFAULTS.n_particles,
                        help=f"particles per driver (default {DEFAULTS.n_particles})")
    parser.add_argument("--seed", type=seed, default=0, help="random seed (default 0)")
    parser.add_argument("--force", action="store_true", help="replace an existing --out (default: refuse)")


def main(args: argparse.Namespace) -> int:
    from pathlib import Path

    from sumo_pf.errors import InputError
    from sumo_pf.evaluation.live import run_live
    from sumo_pf.paths import check_new, check_outputs
    from sumo_pf.sumo.live import check_ids

    if (args.sumocfg is None) == (args.port is None):
        raise InputError("give either -c SUMOCFG (start SUMO) or --port N (attach to a running SUMO)")
    if args.sumocfg is not None and not Path(args.sumocfg).is_file():
        raise InputError("no such file", file=args.sumocfg)
    vehicles = check_ids(args.vehicles)
    cfg = default_config(n_particles=args.particles)
    inputs = {} if args.sumocfg is None else {"-c": args.sumocfg}
    check_outputs({"--out": args.out}, inputs)
    check_new(args.out, "--out", args.force)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    st = run_live(args.sumocfg, out, port=args.port, vehicles=vehicles, vtype=args.vtype,
                  every=args.every, end=args.end, config=cfg, seed=args.seed, host=args.host)
    print(f"{st['vehicles_seen']} vehicle(s) over {st['steps']} steps to SUMO time "
          f"{st['sumo_time'] or 0:g} s: {st['estimable']} estimable driver(s) -> {out}")
    skipped = {k: v for k, v in st["skipped"].items() if v}
    if skipped:
        import sys
        print("skipped rows: " + ", ".join(f"{k} {v}" for k, v in skipped.items()), file=sys.stderr)
    return 0
