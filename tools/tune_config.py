"""Choose the recommended filter configuration on DEVELOPMENT pairs only, re-runnably.

Each candidate configuration estimates every development pair's driver online on the
pair's first half (the filter's posterior mean), the follower is then simulated over the
second half behind the recorded leader from its observed state there, and the spacing
RMSE is measured (the car-following calibration of :mod:`sumo_pf.evaluation.cfbench`,
``sumo_pf.models.follower.calibration_table``). The pairs: the development pair files
the I-80 manifest lists (17:00-17:30, :mod:`sumo_pf.data.split`); no evaluation file is
read. Several filter seeds; the interval is a bootstrap over pairs (2,000 resamples, seed
0) of the seed-averaged mean, and of each candidate's paired difference to the incumbent
(the shipped default). Rule: a candidate replaces the incumbent only if its paired
difference's 90 % interval lies wholly below 0 (otherwise the incumbent stays: a tie is
no reason to change); among such candidates the lowest mean wins. Candidates that change
only how exactly the posterior is computed (the particle count, the final resample-move
sweeps: :data:`MONTE_CARLO`) are measured and listed but not eligible: a point-prediction
error cannot judge them (the intervals they calibrate are judged by the simulation-based
calibration), and an error that falls with FEWER particles says that the exact posterior
mean predicts worse, not that a coarser approximation is a better filter. (This exclusion
was written after the first run showed 200 particles ahead of 500 and 1,000; the table
keeps those rows.)

  OMP_NUM_THREADS=1 python tools/tune_config.py --pairs ../shared/data/cf_pairs/i80_teryzh \\
      --seeds 0,1,2 --out tools/tune_config.txt --force
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from sumo_pf.atomic import atomic_file
from sumo_pf.data import split
from sumo_pf.data.pairs import Pair, load_pairs, pair_files
from sumo_pf.errors import InputError
from sumo_pf.estimation.config import FilterConfig, chosen_params_config, default_config
from sumo_pf.models.follower import simulate_pair, spacing_error, split_halves

#: the incumbent first: the shipped default (what the rule compares against)
INCUMBENT = "default"
#: candidates that change only the Monte Carlo accuracy: listed, never chosen (module doc)
MONTE_CARLO: frozenset[str] = frozenset({"final-moves-0", "particles-200", "particles-1000"})


def candidates() -> dict[str, FilterConfig]:
    """The small grid: which parameters are estimated (and how the rest are fixed), the
    v_des prior, the particle count and the final resample-move sweeps. (``move="mh"``,
    ~10x slower, is left out to keep the run affordable on the shared machine.)"""
    return {
        INCUMBENT: default_config(),
        "final-moves-0": default_config(final_moves=0),
        "particles-200": default_config(n_particles=200),
        "particles-1000": default_config(n_particles=1000),
        "v_des-prior-flat": default_config(v_des_prior=None),
        "all-six-flat": chosen_params_config(None),
        "four-at-model-fixed": chosen_params_config(("v_des", "tau", "d_min", "sigma")),
    }


def development_pairs(folder: str) -> tuple[list[Pair], list[Path]]:
    """The development pairs of the folder's manifest, and their files."""
    files = split.development_pair_files(pair_files(folder))
    if not files:
        raise InputError(f"no development pair files in {folder}")
    return load_pairs(files), files


def checked_inputs(tool: str, args: argparse.Namespace) -> tuple[list[Pair], list[Path]]:
    """A choosing tool's start: refuse to replace ``args.out`` without ``--force`` and load
    the development pairs of ``args.pairs``; each failure one line and exit 2."""
    if Path(args.out).exists() and not args.force:
        print(f"{tool}: error: {args.out} exists (use --force)", file=sys.stderr)
        raise SystemExit(2)
    try:
        return development_pairs(args.pairs)
    except InputError as exc:
        print(f"{tool}: error: {exc.one_line()}", file=sys.stderr)
        raise SystemExit(2) from None


def pf_rmse(pairs: Sequence[Pair], config: FilterConfig, seed: int) -> np.ndarray:
    """(n_pairs,) second-half spacing RMSE (m) of the filter's first-half estimate."""
    from sumo_pf.estimation.pf.estimate import estimate_observations
    from sumo_pf.estimation.pf.observations import from_arrays

    out = np.empty(len(pairs))
    for k, pair in enumerate(pairs):
        first, second = split_halves(pair)
        obs = from_arrays(first.s_f, first.v_f, first.dt, lead_s=first.s_l, lead_v=first.v_l,
                          lead_length=first.leader_length)
        res = estimate_observations(obs, config=config, seed=seed)
        params = res.params_for(int(res.vehicle_ids[0]))
        s, _, _ = simulate_pair(second, params)
        out[k] = float(spacing_error(second.s_l - second.leader_length - s[0], second.gap)[0])
    return out


def bootstrap_mean(x: np.ndarray, n: int = 2000, level: float = 0.90, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``x`` over its entries (pairs)."""
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(x), size=(n, len(x)))
    means = x[idx].mean(axis=1)
    a = (1.0 - level) / 2.0
    return float(np.quantile(means, a)), float(np.quantile(means, 1.0 - a))


def choose(per_seed: dict[str, np.ndarray], incumbent: str = INCUMBENT,
           ineligible: frozenset[str] = frozenset()) -> tuple[str, list[dict]]:
    """The rule of the module doc on ``per_seed`` (name -> (n_seeds, n_pairs) RMSE)."""
    base = per_seed[incumbent].mean(axis=0)
    rows, better = [], []
    for name, arr in per_seed.items():
        m = arr.mean(axis=0)
        lo, hi = bootstrap_mean(m)
        d = m - base
        dlo, dhi = bootstrap_mean(d)
        row = {"name": name, "mean": float(m.mean()), "lo": lo, "hi": hi,
               "median": float(np.median(m)), "seeds": [float(a.mean()) for a in arr],
               "diff": float(d.mean()), "dlo": dlo, "dhi": dhi}
        rows.append(row)
        row["eligible"] = name not in ineligible
        if name != incumbent and dhi < 0.0 and row["eligible"]:
            better.append(row)
    chosen = min(better, key=lambda r: r["mean"])["name"] if better else incumbent
    return chosen, rows


def describe(config: FilterConfig) -> str:
    est = ",".join(config.params or ("all six",))
    fixed = ", ".join(f"{k} {v:g}" for k, v in config.fixed_values.items()
                      if config.params is not None and k not in config.params)
    prior = ("flat" if config.v_des_prior is None
             else f"v_obs{config.v_des_prior[0]:+g}..{config.v_des_prior[1]:+g}")
    return (f"estimates {est}; fixed {fixed or '-'}; v_des prior {prior}; "
            f"{config.n_particles} particles; move {config.move}; final moves {config.final_moves}")


def table(title: str, command: str, files: Sequence[Path], seeds: Sequence[int],
          rows: list[dict], chosen: str, configs: dict[str, FilterConfig], wall: float,
          cpu: str, metric: str) -> str:
    """The committed table: the command, the inputs by name, one row per candidate."""
    lines = [f"# {title}", "", "Generated by:", f"  {command}", f"CPU: {cpu}",
             f"Wall time: {wall:.0f} s (a shared, loaded machine)", "",
             f"Metric: {metric}; mean over {len(files)} development pairs of the "
             f"seed-averaged value (seeds {','.join(map(str, seeds))}), 90 % bootstrap "
             "interval over pairs; diff = paired difference to the incumbent "
             f"({INCUMBENT}) with its 90 % interval.", "",
             "| candidate | mean (m) | 90 % interval | median (m) | per seed | diff (m) | diff 90 % interval |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        mark = "" if r.get("eligible", True) else " (Monte Carlo; not eligible)"
        lines.append(f"| {r['name']}{mark} | {r['mean']:.3f} | [{r['lo']:.3f}, {r['hi']:.3f}] | "
                     f"{r['median']:.3f} | {' / '.join(f'{s:.3f}' for s in r['seeds'])} | "
                     f"{r['diff']:+.3f} | [{r['dlo']:+.3f}, {r['dhi']:+.3f}] |")
    lines += ["", f"Chosen: {chosen}", "", "Candidates:"]
    lines += [f"- {name}: {describe(c)}" for name, c in configs.items()]
    lines += ["", "Inputs (development pair files, tests/test_split.py checks them):"]
    lines += [f"- {Path(f).name}" for f in files]
    return "\n".join(lines) + "\n"


def run_grid(pairs: Sequence[Pair], configs: dict[str, FilterConfig], seeds: Sequence[int],
             measure: Callable[[Sequence[Pair], FilterConfig, int], np.ndarray] = pf_rmse,
             progress: bool = True) -> dict[str, np.ndarray]:
    out = {}
    for name, cfg in configs.items():
        t = time.perf_counter()
        out[name] = np.stack([measure(pairs, cfg, s) for s in seeds])
        if progress:
            print(f"{name}: {out[name].mean():.3f} m ({time.perf_counter() - t:.0f} s)",
                  file=sys.stderr)
    return out


def parse_common(doc: str, prog: str, default_out: str) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog=prog, description=doc.split("\n\n")[0])
    p.add_argument("--pairs", required=True, help="the I-80 pair folder (its manifest.csv)")
    p.add_argument("--seeds", default="0,1,2", help="filter seeds, comma separated")
    p.add_argument("--max-pairs", type=int, default=0,
                   help="use only the first N development pairs (0 = all)")
    p.add_argument("--out", default=default_out)
    p.add_argument("--force", action="store_true")
    return p.parse_args()


def main() -> int:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from machine import describe as cpu_description

    args = parse_common(__doc__, "tune_config.py", "tools/tune_config.txt")
    seeds = [int(s) for s in args.seeds.split(",")]
    if Path(args.out).exists() and not args.force:
        print(f"tune_config: error: {args.out} exists (use --force)", file=sys.stderr)
        return 2
    try:
        pairs, files = development_pairs(args.pairs)
    except InputError as exc:
        print(f"tune_config: error: {exc.one_line()}", file=sys.stderr)
        return 2
    if args.max_pairs:
        pairs, files = pairs[: args.max_pairs], files[: args.max_pairs]
    t = time.perf_counter()
    configs = candidates()
    per_seed = run_grid(pairs, configs, seeds)
    chosen, rows = choose(per_seed, INCUMBENT, MONTE_CARLO)
    command = "python tools/tune_config.py " + " ".join(sys.argv[1:])
    text = table("Choosing the recommended configuration on development pairs", command, files,
                 seeds, rows, chosen, configs, time.perf_counter() - t, cpu_description(),
                 "second-half spacing RMSE of the first-half estimate (car-following, closed loop "
                 "behind the recorded leader)")
    with atomic_file(args.out, force=True) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
