"""``sumo-pf bench``: the paper's experiment on real data, one command."""
from __future__ import annotations

import argparse
import shlex
import time
from pathlib import Path

from sumo_pf.cli.args import add_model_choices, nonnegative_int, positive_float, positive_int, seed
from sumo_pf.errors import InputError
from sumo_pf.evaluation.results import DEFAULT_SAMPLES, MODELS


def histories(text: str) -> tuple[float, ...]:
    """``--history``: one positive number of seconds or a comma-separated list of them."""
    parts = [t.strip() for t in text.split(",")]
    if not all(parts):
        raise argparse.ArgumentTypeError(f"must be positive numbers separated by commas, got {text!r}")
    values = tuple(positive_float(t) for t in parts)
    if len(set(values)) != len(values):
        raise argparse.ArgumentTypeError(f"lists a history length twice: {text!r}")
    return values


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dataset", action="append", required=True, metavar="NAME=PATH",
                   help="a dataset: a scene file or a folder of scene files (repeatable); "
                        "a name starting with 'highd' reads a folder of highD recordings")
    p.add_argument("--scenarios", type=positive_int, default=15,
                   help="scenarios per dataset (default %(default)s)")
    p.add_argument("--targets", type=positive_int, default=20,
                   help="target vehicles per scenario (default %(default)s)")
    p.add_argument("--history", type=histories, default=(3.0,), metavar="S[,S...]",
                   help="estimation window before t0, s, or a comma-separated list (e.g. "
                        "0.4,1,3): the targets are drawn for the longest and every one is also "
                        "run with each shorter history (default 3)")
    p.add_argument("--horizon", type=positive_float, default=5.0,
                   help="prediction horizon, s (default %(default)g)")
    p.add_argument("--seed", type=seed, default=0,
                   help="declares every random choice (default %(default)s)")
    p.add_argument("--workers", type=positive_int, default=1,
                   help="processes (libsumo is one simulation per process; default %(default)s)")
    p.add_argument("--dask", metavar="ADDRESS",
                   help="run the work units on a Dask scheduler instead (default: local processes)")
    p.add_argument("--models", default=",".join(MODELS),
                   help="comma-separated models (default: all, %(default)s)")
    add_model_choices(p, several=True)
    p.add_argument("--others", default="replay,idm",
                   help="conditions for the non-target vehicles: replay (from the data) and/or "
                        "idm (all simulated); default %(default)s")
    p.add_argument("--others-preset", default="estimated",
                   help="the other vehicles' IDM in the all-simulated condition: estimated (each "
                        "its own particle-filter estimate on the history window; default), "
                        "default, nlfit, paper-code-default or fit")
    p.add_argument("--samples", type=nonnegative_int, default=DEFAULT_SAMPLES, metavar="K",
                   help="posterior samples per target of the models that can sample (idm-pf, "
                        "idm-pf-paper): K closed loops from one estimate, on the longest "
                        "history, for the K-sample section (minADE/FDE, NLL, 90 %% interval "
                        "coverage); 0 = none (default %(default)s)")
    p.add_argument("--cf-pairs", type=Path, metavar="DIR",
                   help="also run the car-following calibration benchmark on these pairs "
                        "(default: not run)")
    p.add_argument("--cache", type=Path,
                   help="where converted scenarios are kept (default OUT.cache)")
    p.add_argument("--out", type=Path, default=Path("bench"),
                   help="report folder (written atomically; default %(default)s)")
    p.add_argument("--force", action="store_true",
                   help="replace an existing --out (default: refuse)")
    p.add_argument("--no-progress", action="store_true",
                   help="do not show the progress bar (default: shown)")


def main(args: argparse.Namespace) -> int:
    from sumo_pf.evaluation.benchmark import Dataset, bench, model_variants
    from sumo_pf.evaluation.controllers import MODELS as KNOWN
    from sumo_pf.evaluation.report import results_frame, summary_table
    from sumo_pf.paths import check_new, check_outputs

    datasets = [Dataset.parse(d) for d in args.dataset]
    names = [d.name for d in datasets]
    if len(set(names)) != len(names):
        raise InputError(f"--dataset names must be unique, got {names}")
    models = [m.strip() for m in args.models.split(",") if m.strip()]
    unknown = [m for m in models if m not in KNOWN]
    if unknown:
        raise InputError(f"--models: unknown {unknown}; known: {', '.join(KNOWN)}")
    models = model_variants(models, noise=args.noise, lateral=args.lateral,
                            view_end=args.view_end)
    others = [o.strip() for o in args.others.split(",") if o.strip()]
    if not others or any(o not in ("replay", "idm") for o in others):
        raise InputError(f"--others must list replay and/or idm, not {args.others!r}")
    if args.others_preset not in ("estimated", "default", "nlfit", "paper-code-default", "fit"):
        raise InputError(f"--others-preset: unknown {args.others_preset!r}")
    if args.cf_pairs is not None and not args.cf_pairs.exists():
        raise InputError("no such file or directory", file=args.cf_pairs)
    cache = args.cache or args.out.with_name(args.out.name + ".cache")
    inputs = {f"--dataset {d.name}": d.path for d in datasets}
    check_outputs({"--out": args.out, "--cache": cache}, {**inputs, "--cf-pairs": args.cf_pairs})
    check_new(args.out, "--out", args.force)
    command = "sumo-pf " + " ".join(shlex.quote(a) for a in args.argv)
    t = time.perf_counter()
    res = bench(datasets, args.out, n_scenarios=args.scenarios, n_targets=args.targets,
                history=args.history, horizon=args.horizon, seed=args.seed,
                workers=args.workers, dask=args.dask, models=models, others=others,
                cf_pairs=args.cf_pairs, cache=cache, progress=not args.no_progress,
                command=command, others_preset=args.others_preset, force=args.force,
                samples=args.samples)
    table = summary_table(results_frame(res))
    cols = ["dataset", "model", "rmse_position_5s_pooled", "rmse_position_5s_vs_cs",
            "rmse_speed_5s_pooled", "rmse_speed_5s_vs_cs", "collisions_target",
            "collisions_other_other", "hard_brakes", "hard_brakes_recorded"]
    cols = [c for c in cols if c in table]
    print(table[cols].to_string(index=False, float_format=lambda x: f"{x:.2f}"))
    if res.samples:
        from sumo_pf.evaluation.report import samples_frame

        st = samples_frame(res)
        for _, r in st[st["K"] > 1].iterrows():
            cov = ", ".join(f"{c[8:]} {r[c]:.2f}" for c in st.columns
                            if c.startswith("cover_s_") and c.count("_") == 2)
            print(f"K = {int(r['K'])} samples, {r['dataset']} {r['model']}: "
                  f"{r['interval_level']:.0%} interval "
                  f"coverage of s {cov}; minADE {r['min_ade']:.2f} m, minFDE {r['min_fde']:.2f} m")
    print("timings (s): " + ", ".join(f"{k} {v:.1f}" for k, v in res.timings.items())
          + f"; wall {time.perf_counter() - t:.1f}")
    print(f"report: {args.out / 'REPORT.md'} (timings: {args.out / 'timings.json'})")
    return 0
