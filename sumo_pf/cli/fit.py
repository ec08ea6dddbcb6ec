"""``sumo-pf fit``: least-squares IDM fits on car-following pairs (population + per driver).

The population parameters go to a JSON file (``sumo_pf.models.population.load_population``
reads it; the committed ``sumo_pf/models/fitted/population_i80.json`` is this command's
output on the I-80 development pairs, made by ``tools/fit_population.py``; every output lists
its pair files under ``inputs``). ``--per-driver`` also fits each pair alone and writes the drivers-table columns
that ``sumo-pf export-vtypes`` reads (the particle filter's ``estimate`` writes the same).
"""
from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from sumo_pf.cli.args import positive_int, seed

if TYPE_CHECKING:
    import pandas as pd

    from sumo_pf.estimation.calibration import FitResult
    from sumo_pf.data.pairs import Pair

Z90 = 1.6448536269514722  # two-sided 90 %: q05/q95 of the Gaussian approximation


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--pairs", nargs="+", required=True, metavar="DIR_OR_FILE",
                        help="pair files, or a folder (its manifest.csv if present)")
    parser.add_argument("--out", required=True, help="population JSON to write")
    parser.add_argument("--per-driver", metavar="CSV",
                        help="also fit each driver; write this table (default: population only)")
    parser.add_argument("--seed", type=seed, default=0, help="seed of the multi-start grid (default 0)")
    parser.add_argument("--split", choices=("first-half", "all"), default="first-half",
                        help="fit on each pair's first half (default; the second half is for "
                             "validation) or on all of it")
    parser.add_argument("--role", choices=("all", "development", "evaluation"), default="all",
                        help="use only the pair files of this role in the declared "
                             "development/evaluation split (docs/method.md; default: all given)")
    parser.add_argument("--starts", type=positive_int, default=3,
                        help="least-squares starts (default 3)")
    parser.add_argument("--force", action="store_true",
                        help="replace existing outputs (default: refuse)")


def _window(pair: Pair, split: str) -> Pair:
    from sumo_pf.models.follower import split_halves

    return split_halves(pair)[0] if split == "first-half" else pair


def driver_rows(pairs: list[Pair], results: list[FitResult]) -> pd.DataFrame:
    """The drivers-table convention: vehicle_id, n_obs, ess, log_evidence, estimable, then
    P_mean/P_std/P_q05/P_q95 per parameter (std from the Jacobian at the optimum, quantiles
    its Gaussian approximation clipped to the search box)."""
    import numpy as np
    import pandas as pd

    from sumo_pf.estimation.calibration import BOUNDS
    from sumo_pf.models.idm import PARAM_NAMES

    rows = []
    for i, (pair, r) in enumerate(zip(pairs, results)):
        sigma2 = max(r.rmse, 1e-12) ** 2
        row = {"vehicle_id": i, "pair": pair.name, "n_obs": r.n, "ess": float(r.n),
               "log_evidence": -0.5 * r.n * (np.log(2 * np.pi * sigma2) + 1.0),
               "estimable": bool(r.success and np.isfinite(r.rmse)),
               "rmse": r.rmse, "rel_rmse": r.rmspe}
        for k in PARAM_NAMES:
            m = float(getattr(r.params, k))
            sd = float((r.std or {}).get(k, np.nan))
            lo, hi = BOUNDS[k]
            row[f"{k}_mean"] = m
            row[f"{k}_std"] = sd
            row[f"{k}_q05"] = float(np.clip(m - Z90 * sd, lo, hi)) if np.isfinite(sd) else m
            row[f"{k}_q95"] = float(np.clip(m + Z90 * sd, lo, hi)) if np.isfinite(sd) else m
        rows.append(row)
    return pd.DataFrame(rows)


def main(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from sumo_pf.atomic import Outputs
    from sumo_pf.estimation import calibration as fit
    from sumo_pf.data.pairs import pair_files, pair_from_tracks
    from sumo_pf.data.readers.cfpairs import read_pairs
    from sumo_pf.paths import check_new, check_outputs

    outs = {"--out": args.out, "--per-driver": args.per_driver}
    check_outputs(outs, {"--pairs": args.pairs})
    for flag, path in outs.items():
        check_new(path, flag, args.force)
    missing: list = []
    files = pair_files(args.pairs, missing)
    if args.role != "all":
        from sumo_pf.data.split import development_pair_files
        from sumo_pf.errors import InputError

        # the split: development is declared file by file; everything else is evaluation
        dev = set(development_pair_files(files))
        files = [f for f in files if (f in dev) == (args.role == "development")]
        if not files:
            raise InputError(f"--role {args.role}: none of the given pair files is "
                             f"{args.role} data in the declared split (docs/method.md)")
    pairs = [pair_from_tracks(tr) for f in files for tr in read_pairs(f)]
    if missing:
        print(f"sumo-pf fit: skipped {len(missing)} manifest entr{'y' if len(missing) == 1 else 'ies'} "
              f"whose file is absent (e.g. {missing[0].name})", file=sys.stderr)
    windows = [_window(p, args.split) for p in pairs]
    pop = fit.fit_population(windows, seed=args.seed, n_starts=args.starts)
    # the inputs are recorded by name (tests/test_split.py checks them against the declared
    # split); a long explicit list is named in the command by its count only
    given = (" ".join(args.pairs) if len(args.pairs) <= 3
             else f"<{len(args.pairs)} files: see inputs>")
    role = f" --role {args.role}" if args.role != "all" else ""
    source = (f"sumo-pf fit --pairs {given}{role} --split {args.split} "
              f"--seed {args.seed} --starts {args.starts}; data: U.S. DOT FHWA NGSIM via the "
              "pair files (see shared/data/SOURCES.md)")
    doc = fit.population_dict(pop, source=source,
                              method="bounded TRF least squares on spacing, recorded leader "
                                     "replayed, ballistic IDM (SUMO semantics), multi-start")
    doc["inputs"] = [Path(f).name for f in files]
    per = None
    if args.per_driver:
        results = [fit.fit_driver(w, seed=args.seed, n_starts=args.starts) for w in windows]
        per = driver_rows(pairs, results)
    with Outputs(args.force) as out:  # the population and the table appear together
        out.file(args.out).write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n",
                                      encoding="utf-8")
        if per is not None:
            per.to_csv(out.file(args.per_driver), index=False, float_format="%.17g")
    print(f"population of {pop.n_drivers} drivers: spacing RMSE {pop.rmse:.3f} m "
          f"({100 * pop.rmspe:.1f} % of the mean gap) -> {args.out}")
    return 0
