"""Wall time of the paper's whole experiment (``sumo-pf bench``) on the real data, split by stage.

Runs what the README's benchmark command runs - the us101 CommonRoad folder and the I-80
Coifman-Li file, 15 scenarios x 20 targets per dataset, every model, both conditions of the
other vehicles - and prints the wall time of each stage: convert (cold cache by default),
draw, simulate (wall, and the seconds summed over the workers' runs spent estimating /
simulating; with N busy workers they add up to about N x the wall),
cf pairs (with ``--cf-pairs``), report. Goal: the whole table in < 60 s on 2 cores.
Other processes on the machine inflate the numbers; the CPU model and the load average are
printed with them.

    python tools/perf_benchmark.py [--workers 2] [--scenarios 15] [--targets 20] [--cf-pairs]
                               [--warm] [--out DIR]
"""
from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

from machine import describe  # tools/machine.py (tools/ is on sys.path)

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("SUMO_PF_SHARED_DATA", ROOT.parent / "shared" / "data"))
US101 = DATA / "commonroad" / "us101"
I80 = DATA / "ngsim" / "i80-0400-0415_camera6_coifman-li_part1.csv"
CF_PAIRS = DATA / "cf_pairs" / "i80_teryzh"
GOAL_S = 60.0


def _cpu() -> float:
    """CPU seconds of this process and of its finished children (the worker pool)."""
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scenarios", type=int, default=15)
    ap.add_argument("--targets", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--models", default=None, help="comma-separated (default: every model)")
    ap.add_argument("--cf-pairs", action="store_true", help=f"also the calibration table on {CF_PAIRS}")
    ap.add_argument("--warm", action="store_true", help="reuse the converted-scenario cache of --out")
    ap.add_argument("--out", type=Path, help="report folder (default: a temporary one)")
    args = ap.parse_args(argv)

    missing = [p for p in (US101, I80) + ((CF_PAIRS,) if args.cf_pairs else ()) if not p.exists()]
    if missing:
        print(f"perf_benchmark: skipped, real data not found: {', '.join(map(str, missing))} "
              "(set SUMO_PF_SHARED_DATA)", file=sys.stderr)
        return 0

    from sumo_pf.evaluation.benchmark import Dataset, bench
    from sumo_pf.evaluation.report import results_frame, summary_table
    from sumo_pf.evaluation.results import MODELS

    models = tuple(m for m in args.models.split(",") if m) if args.models else MODELS
    tmp = tempfile.TemporaryDirectory(prefix="perf-benchmark-")
    out = args.out or Path(tmp.name) / "bench"
    cache = out.with_name(out.name + ".cache") if args.warm else Path(tmp.name) / "cold-cache"
    datasets = [Dataset.parse(f"us101={US101}"), Dataset.parse(f"i80={I80}")]
    print(f"perf_benchmark: {describe()}", flush=True)
    print(f"perf_benchmark: {args.scenarios} scenarios x {args.targets} targets per dataset, "
          f"{len(models)} models x 2 conditions, --workers {args.workers}, "
          f"{'warm' if args.warm else 'cold'} cache; load average before "
          f"{os.getloadavg()[0]:.2f}", flush=True)
    cpu0, t0 = _cpu(), time.perf_counter()
    res = bench(datasets, out, n_scenarios=args.scenarios, n_targets=args.targets,
                seed=args.seed, workers=args.workers, models=models,
                cf_pairs=CF_PAIRS if args.cf_pairs else None, cache=cache, progress=False,
                command="tools/perf_benchmark.py")
    wall, cpu = time.perf_counter() - t0, _cpu() - cpu0
    tm = res.timings
    n_units = len(res.units)
    runs = n_units * len(models) * 2
    print(f"{'stage':<28}{'seconds':>9}")
    for key, label in (("convert", "convert"), ("draw", "draw"),
                       ("simulate_wall", "simulate (wall)"),
                       ("estimate_in_workers", "  estimate (sum in workers)"),
                       ("simulate_in_workers", "  simulate (sum in workers)"),
                       ("cf_pairs", "cf pairs"), ("report", "report")):
        if key in tm:
            print(f"{label:<28}{tm[key]:>9.1f}")
    print(f"{'total (wall)':<28}{wall:>9.1f}   goal < {GOAL_S:.0f} s: "
          f"{'met' if wall < GOAL_S else 'NOT met'}")
    print(f"{'total CPU (all processes)':<28}{cpu:>9.1f}")
    print(f"{n_units} scenarios, {runs} closed-loop runs, "
          f"{1e3 * tm['simulate_wall'] / max(1, runs):.0f} ms wall per run; "
          f"load average after {os.getloadavg()[0]:.2f}")
    table = summary_table(results_frame(res))
    cols = ["dataset", "model", "targets", "rmse_position_5s_pooled", "rmse_position_5s_vs_cs"]
    print(table[cols].to_string(index=False, float_format=lambda x: f"{x:.2f}"))
    if args.out:
        print(f"report: {out / 'REPORT.md'}")
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
