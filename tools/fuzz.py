"""The long fuzz run of issue 12: every class of tests/fuzz, judged, as one table.

    OMP_NUM_THREADS=1 python tools/fuzz.py [--cases N] [--classes C ...] [--seed S]
                                         [--json out.json] [--markdown out.md] [--keep DIR]

``--cases N``: up to N cases per class (fixed ones first, hypothesis-drawn ones to fill;
default 16, ~400 cases, a few minutes on one core). Each case runs in a crash-isolated
forked child (interrupt cases in a fresh interpreter) in its own folder under --keep
(default: a temp folder); folders of failing cases are kept there to reproduce.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def warm() -> None:
    """Import sumo-pf and compile numba's kernels once, before forking, so each case pays
    only for its own work (what a user's second run pays)."""
    import numpy as np

    import sumo_pf.cli.app  # noqa: F401
    from sumo_pf.estimation.config import default_config
    from sumo_pf.estimation.pf.estimate import estimate_observations
    from sumo_pf.estimation.pf.observations import from_arrays

    t = np.arange(30) * 0.1
    obs = from_arrays(10.0 * t, np.full(30, 10.0), 0.1, lead_s=30.0 + 12.0 * t,
                      lead_v=np.full(30, 12.0), lead_length=4.5)
    for mode in ("default", "paper"):
        estimate_observations(obs, config=default_config(mode, n_particles=16), seed=0)


def run(cases, root: Path, progress: bool = True):
    from tests.fuzz.oracle import run_case

    out = []
    for k, case in enumerate(cases, 1):
        o = run_case(case, root)
        out.append(o)
        if progress:
            print(f"[{k}/{len(cases)}] {o.kind:24s} {case.id} ({o.seconds:.1f} s)", file=sys.stderr, flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cases", type=int, default=16, help="cases per class (default 16)")
    p.add_argument("--classes", nargs="+", help="only these classes (default: all)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path, help="write every outcome as JSON")
    p.add_argument("--markdown", type=Path, help="write the table and reproducers as markdown")
    p.add_argument("--keep", type=Path, help="folder for the cases' files (default: a temp folder)")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from tests.fuzz import corpus
    from tests.fuzz.report import reproducers, table

    cases = corpus.sample(corpus.generate(args.seed, args.cases, args.classes), args.cases, args.seed)
    warm()
    root = args.keep or Path(tempfile.mkdtemp(prefix="sumo-pf-fuzz-"))
    t0 = time.perf_counter()
    outcomes = run(cases, root, progress=not args.quiet)
    took = time.perf_counter() - t0
    skipped = corpus.skipped()
    command = "OMP_NUM_THREADS=1 python tools/fuzz.py " + " ".join(argv if argv is not None else sys.argv[1:])
    text = (f"`{command}` (seed {args.seed}, {len(outcomes)} cases, {took:.0f} s)\n\n{table(outcomes)}\n\n"
            f"First reproducer of each failure kind (case folders kept in {root}):\n\n{reproducers(outcomes)}\n")
    if skipped:
        text += "\nSkipped: " + "; ".join(f"{c}: {r}" for c, r in skipped.items()) + "\n"
    print(text)
    if args.markdown:
        args.markdown.write_text(text)
    if args.json:
        args.json.write_text(json.dumps([dataclasses.asdict(o) for o in outcomes], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
