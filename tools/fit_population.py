"""Re-fit the committed ``idm-fit`` population on the DEVELOPMENT pairs only.

The I-80 pair folder's manifest lists the pairs the extraction kept, from all three I-80
periods; the split (:mod:`sumo_pf.data.split`) keeps the 17:00-17:15 and 17:15-17:30 ones.
This runs ``sumo-pf fit`` on exactly those files, so the population file records them by
name under ``inputs`` (``tests/test_split.py`` checks that none is evaluation data).

  OMP_NUM_THREADS=1 python tools/fit_population.py --pairs ../shared/data/cf_pairs/i80_teryzh \\
      --out sumo_pf/models/fitted/population_i80.json --force
"""
from __future__ import annotations

import argparse
import sys

from sumo_pf.cli import app
from sumo_pf.data import split
from sumo_pf.data.pairs import pair_files
from sumo_pf.errors import InputError


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="fit_population.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--pairs", required=True, help="the I-80 pair folder (its manifest.csv)")
    p.add_argument("--out", required=True, help="population JSON to write")
    p.add_argument("--seed", default="0")
    p.add_argument("--starts", default="3")
    p.add_argument("--force", action="store_true")
    args = p.parse_args(argv)
    try:
        files = split.development_pair_files(pair_files(args.pairs))
    except InputError as exc:
        print(f"fit_population: error: {exc.one_line()}", file=sys.stderr)
        return 2
    if not files:
        print(f"fit_population: error: no development pair files in {args.pairs}", file=sys.stderr)
        return 2
    print(f"fit_population: {len(files)} development pair files", file=sys.stderr)
    cmd = ["fit", "--pairs", *map(str, files), "--out", args.out, "--seed", args.seed,
           "--starts", args.starts] + (["--force"] if args.force else [])
    return app.main(cmd)


if __name__ == "__main__":
    sys.exit(main())
