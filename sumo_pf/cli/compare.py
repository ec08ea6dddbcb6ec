"""``sumo-pf compare``: several ``sumo-pf run`` folders of the same targets on one figure
and one table (compare.png, compare.md, compare.json)."""
from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR",
                   help="run folders (sumo-pf run --out) made with the same --scenario, --seed, "
                        "--targets, --history and --horizon")
    p.add_argument("--out", type=Path, required=True,
                   help="folder to write compare.png, compare.md and compare.json into")
    p.add_argument("--force", action="store_true", help="replace an existing --out (default: refuse)")


def main(args: argparse.Namespace) -> int:
    from sumo_pf.atomic import atomic_dir
    from sumo_pf.errors import InputError
    from sumo_pf.evaluation import comparison, plots
    from sumo_pf.paths import check_new, check_outputs

    if len(set(p.resolve() for p in args.runs)) != len(args.runs):
        raise InputError("a RUN_DIR is named twice")
    check_outputs({"--out": args.out}, {"RUN_DIR": args.runs})
    check_new(args.out, "--out", args.force)
    runs = [comparison.load_run(p) for p in args.runs]
    comparison.check_comparable(runs, args.runs)
    rows = comparison.table(runs, args.runs)
    with atomic_dir(args.out, force=args.force) as tmp:
        plots.compare_figure(runs, tmp / "compare.png")
        (tmp / "compare.md").write_text(comparison.markdown(runs, rows, "compare.png"), encoding="utf-8")
        (tmp / "compare.json").write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
    m = runs[0]
    print(f"sumo-pf compare: {len(runs)} runs on {m['scenario']}, the same {len(m['targets'])} "
          f"target(s), t0 = {float(m['t0']):.2f} s from the scenario start (recording time "
          f"{float(m['t0_time']):.2f} s); RMSE at t0 + {float(m['horizon']):g} s:")
    width = max(len(r["run"]) for r in rows)
    for r in rows:
        ratio = r["ratio_to_const_speed"]
        vs = "" if ratio is None else f"  = {ratio:.2f} x constant speed"
        print(f"  {r['run']:<{width}}  position {r['rmse_position_m']:7.3f} m  speed "
              f"{r['rmse_speed_mps']:6.3f} m/s{vs}")
    print(f"  figure {args.out / 'compare.png'}, table {args.out / 'compare.md'}")
    return 0
