"""The filter's likelihood by evidence: clamped (censored) against the paper's plain Gaussian.

``clamped``: the noisy acceleration a_IDM + sigma eps is clipped at SUMO's upper clamps
(a_max, the v_des cap) and the EKF predicts with that clipped Gaussian's moments.
``plain``: the paper's a = a_IDM + N(0, sigma^2) without them. Both keep the physical
lower clamps (emergency braking, no reversing) and run in the recommended configuration
otherwise (``default_config(likelihood=...)``: the option ``FilterConfig.likelihood``,
``sumo-pf estimate --likelihood``).

1. Choose on DEVELOPMENT pairs only (I-80 17:00-17:30, :mod:`sumo_pf.data.split`):
   second-half spacing RMSE of the first-half estimate, several seeds, the rule of
   ``tools/tune_config.py`` (the incumbent, ``clamped``, is replaced only if the other's
   paired difference has a 90 % bootstrap interval wholly below 0).
2. Report on EVALUATION data, after the choice (nothing here feeds back): the same spacing
   error on the I-80 16:00-16:15 pairs, and the closed-loop 5 s position RMSE of
   ``idm-pf`` (others replayed) on scenarios drawn as ``sumo-pf bench`` draws them from
   the US-101 CommonRoad scenes and the I-80 Coifman-Li file.

  OMP_NUM_THREADS=1 python tools/compare_likelihood.py --pairs ../shared/data/cf_pairs/i80_teryzh \\
      --us101 ../shared/data/commonroad/us101 \\
      --i80 ../shared/data/ngsim/i80-0400-0415_camera6_coifman-li_part1.csv \\
      --scenarios 4 --targets 10 --seeds 0,1,2 --cache /tmp/cl.cache --out tools/compare_likelihood.txt --force
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine import describe as cpu_description  # noqa: E402
from tune_config import bootstrap_mean, choose, run_grid  # noqa: E402

from sumo_pf.atomic import atomic_file  # noqa: E402
from sumo_pf.data import split  # noqa: E402
from sumo_pf.data.pairs import load_pairs, pair_files  # noqa: E402
from sumo_pf.errors import InputError  # noqa: E402
from sumo_pf.estimation.config import default_config  # noqa: E402

#: the incumbent (the shipped default) first
LIKELIHOODS: tuple[str, ...] = ("clamped", "plain")
INCUMBENT = LIKELIHOODS[0]


def closed_loop(datasets: list[tuple[str, Path]], cache: Path, n_scenarios: int, n_targets: int,
                seed: int) -> dict[str, dict[str, np.ndarray]]:
    """dataset -> likelihood -> (n_scenarios,) 5 s position RMSE of idm-pf (others
    replayed), on the scenarios and targets ``sumo-pf bench --seed SEED`` would draw."""
    from sumo_pf.evaluation.benchmark import Dataset, convert_sources, draw_units
    from sumo_pf.evaluation.controllers import ParticleFilterIDM
    from sumo_pf.evaluation.prediction import predict
    from sumo_pf.scenario.folder import Scenario

    ds = [Dataset(name, path) for name, path in datasets]
    scen = convert_sources(ds, cache)
    units, _ = draw_units(scen, n_scenarios, n_targets, 3.0, 5.0, seed, ["idm-pf"], ["replay"])
    out: dict[str, dict[str, list[float]]] = {}
    for u in units:
        sc = Scenario.load(u.scenario_dir)
        for lk in LIKELIHOODS:
            ctrl = ParticleFilterIDM()
            ctrl.config = default_config(likelihood=lk)
            res = predict(sc, ctrl, t0=u.t0, horizon=u.horizon, history=u.history,
                          targets=len(u.targets), target_ids=list(u.targets), seed=u.seed,
                          others="replay", progress=False, fcd_output=False)
            out.setdefault(u.dataset, {}).setdefault(lk, []).append(
                float(res.metrics["rmse_position_m"][-1]))
    return {d: {k: np.array(v) for k, v in m.items()} for d, m in out.items()}


def main() -> int:
    p = argparse.ArgumentParser(prog="compare_likelihood.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--pairs", required=True, help="the I-80 pair folder (its manifest.csv)")
    p.add_argument("--us101", type=Path, help="US-101 CommonRoad scene folder (evaluation)")
    p.add_argument("--i80", type=Path, help="the I-80 Coifman-Li file (evaluation)")
    p.add_argument("--scenarios", type=int, default=4)
    p.add_argument("--targets", type=int, default=10)
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--cache", type=Path, default=Path("/tmp/compare_likelihood.cache"))
    p.add_argument("--out", default="tools/compare_likelihood.txt")
    p.add_argument("--force", action="store_true")
    args = p.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    if Path(args.out).exists() and not args.force:
        print(f"compare_likelihood: error: {args.out} exists (use --force)", file=sys.stderr)
        return 2
    t = time.perf_counter()
    try:
        listed = pair_files(args.pairs)
        dev_files = split.development_pair_files(listed)
        eval_files = [f for f in listed if split.role_of_pair_file(f) == split.EVALUATION]
        if not dev_files or not eval_files:
            raise InputError(f"no development or no evaluation pair files in {args.pairs}")
        configs = {lk: default_config(likelihood=lk) for lk in LIKELIHOODS}
        assert list(configs)[0] == INCUMBENT
        # 1. the choice, on development pairs only
        dev = run_grid(load_pairs(dev_files), configs, seeds)
        chosen, dev_rows = choose(dev, INCUMBENT)
        # 2. the report on evaluation data
        ev = run_grid(load_pairs(eval_files), configs, seeds)
        _, ev_rows = choose(ev, INCUMBENT)
        loops = {}
        sets = [(n, pth) for n, pth in (("us101", args.us101), ("i80", args.i80)) if pth]
        for s in seeds:
            for d, m in closed_loop(sets, args.cache, args.scenarios, args.targets, s).items():
                for lk, v in m.items():
                    loops.setdefault(d, {}).setdefault(lk, []).append(v)
    except InputError as exc:
        print(f"compare_likelihood: error: {exc.one_line()}", file=sys.stderr)
        return 2
    lines = ["# The filter's likelihood: clamped (SUMO's upper clamps, censored) vs the paper's plain Gaussian", "",
             "Generated by:", "  python tools/compare_likelihood.py " + " ".join(sys.argv[1:]),
             f"CPU: {cpu_description()}",
             f"Wall time: {time.perf_counter() - t:.0f} s (a shared, loaded machine)", "",
             "Both in the recommended configuration otherwise. Spacing: second-half spacing RMSE "
             "(m) of the first-half estimate, mean over pairs of the seed-averaged value, 90 % "
             f"bootstrap interval over pairs; diff = plain - clamped, paired. Seeds "
             f"{','.join(map(str, seeds))}.", "",
             "## Choice on development pairs (I-80 17:00-17:30)", "",
             "| likelihood | mean (m) | 90 % interval | median (m) | per seed | diff (m) | diff 90 % interval |",
             "|---|---|---|---|---|---|---|"]

    def rows_of(rows: list[dict]) -> list[str]:
        return [f"| {r['name']} | {r['mean']:.3f} | [{r['lo']:.3f}, {r['hi']:.3f}] | {r['median']:.3f} | "
                f"{' / '.join(f'{x:.3f}' for x in r['seeds'])} | {r['diff']:+.3f} | "
                f"[{r['dlo']:+.3f}, {r['dhi']:+.3f}] |" for r in rows]

    lines += rows_of(dev_rows)
    lines += ["", f"Chosen (kept as the default): {chosen}", "",
              "## Reported on evaluation data, after the choice", "",
              f"Spacing error on the {len(eval_files)} I-80 16:00-16:15 pairs of the manifest:", "",
              "| likelihood | mean (m) | 90 % interval | median (m) | per seed | diff (m) | diff 90 % interval |",
              "|---|---|---|---|---|---|---|"]
    lines += rows_of(ev_rows)
    lines += ["", f"Closed-loop 5 s position RMSE (m) of idm-pf, others replayed, {args.scenarios} "
              f"scenarios x {args.targets} targets per dataset and seed (drawn as sumo-pf bench "
              "draws them, one draw per seed); mean over scenarios and seeds, 90 % bootstrap "
              "interval over scenarios; diff = plain - clamped, paired:", "",
              "| dataset | clamped | plain | diff | diff 90 % interval | scenarios |",
              "|---|---|---|---|---|---|"]
    for d, m in loops.items():
        c, g = np.concatenate(m["clamped"]), np.concatenate(m["plain"])
        lo, hi = bootstrap_mean(g - c)
        lines.append(f"| {d} | {c.mean():.3f} | {g.mean():.3f} | {(g - c).mean():+.3f} | "
                     f"[{lo:+.3f}, {hi:+.3f}] | {len(c)} |")
    lines += ["", "Inputs (development pairs, the only data the choice used; tests/test_split.py "
              "checks them):"]
    lines += [f"- {f.name}" for f in dev_files]
    lines += ["", "Evaluation inputs (reported only): the I-80 16:00-16:15 pair files of the "
              "manifest" + (f", {args.us101}" if args.us101 else "") + (f", {args.i80}" if args.i80 else "")]
    text = "\n".join(lines) + "\n"
    with atomic_file(args.out, force=True) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
