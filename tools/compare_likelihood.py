"""The filter's likelihood by evidence: clamped, plain and auto, in both configurations.

Three likelihoods (``FilterConfig.likelihood``, ``sumo-pf estimate --likelihood``):
``clamped``: the noisy acceleration a_IDM + sigma eps is clipped at SUMO's upper clamps
(a_max, the v_des cap) and the EKF predicts with that clipped Gaussian's moments.
``plain``: the paper's a = a_IDM + N(0, sigma^2) without them. ``auto``: each driver is
clamped or not, a latent indicator estimated per driver (prior P(clamped) 0.5;
docs/calibration.md "Now: a latent clamp indicator"). All keep the physical lower clamps
(emergency braking, no reversing). Each is run in the two configurations a user meets:
``recommended`` (``default_config(likelihood=...)``, ``sumo-pf estimate``) and
``params-all`` (``chosen_params_config(ESTIMABLE, likelihood=...)``, ``sumo-pf estimate
--params all``). The incumbent of a configuration is its shipped likelihood default.

1. Choose on DEVELOPMENT data only (I-80 17:00-17:30 pairs, :mod:`sumo_pf.data.split`;
   no evaluation file is read for the choice), separately per configuration, filter
   seeds 0,1,2, 90 % percentile bootstrap intervals over PAIRS (2,000 resamples, seed 0):
   a. spacing: second-half spacing RMSE of the first-half estimate per development pair
      (``tools/tune_config.py``'s protocol and its ``bootstrap_mean``);
   b. closed loop: 5 s prediction of the follower behind its recorded leader from 3 s of
      history on development pair windows (``tools/tune_memory.py``'s protocol, its
      ``windows``/``predict``/``pooled``/``bootstrap``, imported), pooled position RMSE per
      |dv| bin (steady, accelerating, braking, all).
   RULE (declared before the run): a candidate replaces the incumbent in a configuration
   only if (i) its paired spacing difference to the incumbent has a 90 % interval wholly
   below 0, and (ii) in no closed-loop bin (steady, accelerating, braking, all) is its
   difference to the incumbent's pooled RMSE wholly above 0 (worse beyond its interval).
   Among candidates passing both, the lowest spacing mean wins; otherwise the incumbent
   stays (a tie is no reason to change). Point error cannot judge interval calibration,
   which is what ``auto`` was built for (docs/calibration.md judges that); this rule asks
   only whether a likelihood predicts real drivers better.
2. Report on EVALUATION data, after the choice (nothing here feeds back): the same spacing
   error on the I-80 16:00-16:15 pairs, and the closed-loop 5 s position RMSE of
   ``idm-pf`` (others replayed) on scenarios drawn as ``sumo-pf bench`` draws them from
   the US-101 CommonRoad scenes and the I-80 Coifman-Li file.

  OMP_NUM_THREADS=1 nice -n 5 python tools/compare_likelihood.py --pairs ../shared/data/cf_pairs/i80_teryzh \\
      --us101 ../shared/data/commonroad/us101 \\
      --i80 ../shared/data/ngsim/i80-0400-0415_camera6_coifman-li_part1.csv \\
      --scenarios 4 --targets 10 --seeds 0,1,2 --stride 2 --cache /tmp/cl.cache \\
      --out tools/compare_likelihood.txt --force
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import sys
import time
from pathlib import Path
from typing import Sequence

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine import describe as cpu_description  # noqa: E402
from tune_config import bootstrap_mean, choose, run_grid  # noqa: E402
from tune_memory import BINS, bootstrap, interval, pooled, predict, windows  # noqa: E402

from sumo_pf.atomic import atomic_file  # noqa: E402
from sumo_pf.data import split  # noqa: E402
from sumo_pf.data.pairs import load_pairs, pair_files  # noqa: E402
from sumo_pf.errors import InputError  # noqa: E402
from sumo_pf.estimation.config import (ESTIMABLE, LIKELIHOODS, FilterConfig,  # noqa: E402
                                       chosen_params_config, default_config)

#: the configurations a user meets: ``sumo-pf estimate`` and ``sumo-pf estimate --params all``
CONFIGURATIONS: tuple[str, ...] = ("recommended", "params-all")


def configuration(name: str, likelihood: str | None = None) -> FilterConfig:
    """The configuration ``name`` as the CLI builds it, with ``likelihood`` (None = its default)."""
    changes = {} if likelihood is None else {"likelihood": likelihood}
    if name == "recommended":
        return default_config(**changes)
    if name == "params-all":
        return chosen_params_config(list(ESTIMABLE), **changes)
    raise InputError(f"unknown configuration {name!r}")


def candidates(name: str) -> tuple[str, dict[str, FilterConfig]]:
    """(incumbent, likelihood -> configuration), the incumbent (the shipped default) first."""
    inc = configuration(name).likelihood
    order = [inc] + [lk for lk in LIKELIHOODS if lk != inc]
    return inc, {lk: configuration(name, lk) for lk in order}


def loop_rows(w: dict[str, np.ndarray], errs: dict[str, list[np.ndarray]], n_pairs: int,
              inc: str) -> tuple[list[str], dict[str, dict[str, tuple[float, float, float]]]]:
    """Closed-loop table rows per bin (pooled RMSE, seed-averaged squared errors; each
    candidate's difference to the incumbent with its pair-bootstrap 90 % interval) and the
    verdict likelihood -> bin -> (diff, lo, hi)."""
    models = list(errs)
    others = [m for m in models if m not in ("const-speed", inc)]
    lines = ["| bin | windows (pairs) | " + " | ".join(f"{m} (m)" for m in models) + " | "
             + " | ".join(f"{m} - {inc} (m) [90 %]" for m in others) + " |",
             "|---|---|" + "---|" * (len(models) + len(others))]
    verdict: dict[str, dict[str, tuple[float, float, float]]] = {m: {} for m in others}
    for b, name in enumerate(BINS):
        sel = np.ones(len(w["bin"]), bool) if name == "all" else w["bin"] == b
        if not sel.any():
            continue
        sq, n = {}, None
        for m in models:
            parts = [pooled(e, w["pair"], sel, n_pairs) for e in errs[m]]
            sq[m] = np.mean([p[0] for p in parts], axis=0)
            n = parts[0][1]
        point = {m: float(np.sqrt(sq[m].sum() / n.sum())) for m in models}
        bs = bootstrap(sq, n)
        cells = []
        for m in others:
            lo, hi = interval(bs[m] - bs[inc])
            d = point[m] - point[inc]
            verdict[m][name] = (d, lo, hi)
            cells.append(f"{d:+.3f} [{lo:+.3f}, {hi:+.3f}]")
        used = int((np.bincount(w["pair"][sel], minlength=n_pairs) > 0).sum())
        lines.append(f"| {name} | {int(sel.sum())} ({used}) | " + " | ".join(f"{point[m]:.3f}" for m in models)
                     + " | " + " | ".join(cells) + " |")
    return lines, verdict


def decide(inc: str, spacing: list[dict], verdict: dict[str, dict[str, tuple[float, float, float]]]
           ) -> tuple[str, str]:
    """The rule of the module doc -> (chosen likelihood, why)."""
    passing, why = [], []
    for r in spacing:
        lk = r["name"]
        if lk == inc:
            continue
        worse = [b for b, (_, lo, _) in verdict.get(lk, {}).items() if lo > 0.0]
        ok_spacing = r["dhi"] < 0.0
        if ok_spacing and not worse:
            passing.append(r)
        why.append(f"{lk}: spacing diff interval [{r['dlo']:+.3f}, {r['dhi']:+.3f}] "
                   f"{'wholly below 0' if ok_spacing else 'not wholly below 0'}; closed-loop bins worse "
                   f"beyond the interval: {', '.join(worse) or 'none'}")
    if passing:
        best = min(passing, key=lambda r: r["mean"])["name"]
        return best, f"{best} passes the rule; " + "; ".join(why)
    return inc, f"no candidate passes the rule, {inc} stays; " + "; ".join(why)


def eval_closed_loop(datasets: list[tuple[str, Path]], cache: Path, n_scenarios: int, n_targets: int,
                     seed: int, configs: dict[tuple[str, str], FilterConfig]
                     ) -> dict[str, dict[tuple[str, str], list[float]]]:
    """dataset -> (configuration, likelihood) -> per-scenario 5 s position RMSE of idm-pf
    (others replayed), on the scenarios and targets ``sumo-pf bench --seed SEED`` would draw."""
    from sumo_pf.evaluation.benchmark import Dataset, convert_sources, draw_units
    from sumo_pf.evaluation.controllers import ParticleFilterIDM
    from sumo_pf.evaluation.prediction import predict as predict_scene
    from sumo_pf.scenario.folder import Scenario

    scen = convert_sources([Dataset(name, path) for name, path in datasets], cache)
    units, _ = draw_units(scen, n_scenarios, n_targets, 3.0, 5.0, seed, ["idm-pf"], ["replay"])
    out: dict[str, dict[tuple[str, str], list[float]]] = {}
    for u in units:
        sc = Scenario.load(u.scenario_dir)
        for key, cfg in configs.items():
            ctrl = ParticleFilterIDM()
            ctrl.config = cfg
            res = predict_scene(sc, ctrl, t0=u.t0, horizon=u.horizon, history=u.history,
                                targets=len(u.targets), target_ids=list(u.targets), seed=u.seed,
                                others="replay", progress=False, fcd_output=False)
            out.setdefault(u.dataset, {}).setdefault(key, []).append(
                float(res.metrics["rmse_position_m"][-1]))
    return out


def spacing_lines(rows: list[dict], inc: str) -> list[str]:
    out = ["| likelihood | mean (m) | 90 % interval | median (m) | per seed | "
           f"diff to {inc} (m) | diff 90 % interval |", "|---|---|---|---|---|---|---|"]
    out += [f"| {r['name']} | {r['mean']:.3f} | [{r['lo']:.3f}, {r['hi']:.3f}] | {r['median']:.3f} | "
            f"{' / '.join(f'{x:.3f}' for x in r['seeds'])} | {r['diff']:+.3f} | "
            f"[{r['dlo']:+.3f}, {r['dhi']:+.3f}] |" for r in rows]
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="compare_likelihood.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--pairs", required=True, help="the I-80 pair folder (its manifest.csv)")
    p.add_argument("--us101", type=Path, help="US-101 CommonRoad scene folder (evaluation)")
    p.add_argument("--i80", type=Path, help="the I-80 Coifman-Li file (evaluation)")
    p.add_argument("--scenarios", type=int, default=4)
    p.add_argument("--targets", type=int, default=10)
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--stride", type=float, default=2.0, help="seconds between closed-loop t0 of one pair")
    p.add_argument("--configurations", default=",".join(CONFIGURATIONS))
    p.add_argument("--max-pairs", type=int, default=0, help="only the first N pairs of each role (0 = all; for sizing)")
    p.add_argument("--no-eval", action="store_true", help="skip the evaluation report (for sizing)")
    p.add_argument("--cache", type=Path, default=Path("/tmp/compare_likelihood.cache"))
    p.add_argument("--out", default="tools/compare_likelihood.txt")
    p.add_argument("--force", action="store_true")
    args = p.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    names = [c.strip() for c in args.configurations.split(",") if c.strip()]
    if Path(args.out).exists() and not args.force:
        print(f"compare_likelihood: error: {args.out} exists (use --force)", file=sys.stderr)
        return 2
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    results: dict[str, dict] = {}
    try:
        for c in names:
            configuration(c)
        listed = pair_files(args.pairs)
        dev_files = split.development_pair_files(listed)
        eval_files = [f for f in listed if split.role_of_pair_file(f) == split.EVALUATION]
        if not dev_files or not eval_files:
            raise InputError(f"no development or no evaluation pair files in {args.pairs}")
        if args.max_pairs:
            dev_files, eval_files = dev_files[: args.max_pairs], eval_files[: args.max_pairs]
        dev_pairs = load_pairs(dev_files)
        w = windows(dev_pairs, args.stride)
        const = [predict(w, "const-speed", None, 0)] * len(seeds)
        # 1. the choice, on development data only, per configuration
        for c in names:
            inc, cfgs = candidates(c)
            spacing = run_grid(dev_pairs, cfgs, seeds)
            chosen_sp, sp_rows = choose(spacing, inc)
            errs: dict[str, list[np.ndarray]] = {"const-speed": const}
            for lk, cfg in cfgs.items():
                t = time.perf_counter()
                errs[lk] = [predict(w, lk, cfg, s) for s in seeds]
                print(f"{c} {lk} closed loop: {time.perf_counter() - t:.0f} s", file=sys.stderr)
            lrows, verdict = loop_rows(w, errs, len(dev_pairs), inc)
            chosen, why = decide(inc, sp_rows, verdict)
            results[c] = {"inc": inc, "cfgs": cfgs, "sp_rows": sp_rows, "loop": lrows,
                          "chosen": chosen, "why": why}
            print(f"{c}: chosen {chosen} ({time.perf_counter() - t_wall:.0f} s)", file=sys.stderr)
        # 2. the report on evaluation data, after the choice
        loops: dict[str, dict[tuple[str, str], list[float]]] = {}
        if not args.no_eval:
            eval_pairs = load_pairs(eval_files)
            for c in names:
                res = results[c]
                _, res["ev_rows"] = choose(run_grid(eval_pairs, res["cfgs"], seeds), res["inc"])
            sets = [(n, pth) for n, pth in (("us101", args.us101), ("i80", args.i80)) if pth]
            every = {(c, lk): cfg for c in names for lk, cfg in results[c]["cfgs"].items()}
            for s in seeds:
                if not sets:
                    break
                for d, m in eval_closed_loop(sets, args.cache, args.scenarios, args.targets, s, every).items():
                    for key, v in m.items():
                        loops.setdefault(d, {}).setdefault(key, []).extend(v)
    except InputError as exc:
        print(f"compare_likelihood: error: {exc.one_line()}", file=sys.stderr)
        return 2
    lines = ["# The filter's likelihood: clamped vs plain vs auto, recommended and --params all", "",
             "Generated by:", "  OMP_NUM_THREADS=1 nice -n 5 python tools/compare_likelihood.py "
             + " ".join(sys.argv[1:] if argv is None else argv),
             f"CPU: {cpu_description()}",
             f"Wall time: {time.perf_counter() - t_wall:.0f} s, CPU {time.process_time() - t_cpu:.0f} s "
             "(a shared, loaded machine)", "",
             "The rule (declared in the script's docstring before the run), per configuration: a "
             "candidate replaces the incumbent (the shipped default) only if its paired spacing "
             "difference has a 90 % interval wholly below 0 on the development pairs and no "
             "closed-loop bin is worse beyond its interval; the lowest spacing mean among those.", "",
             f"Spacing: second-half spacing RMSE (m) of the first-half estimate, mean over the "
             f"{len(dev_files)} development pairs of the seed-averaged value, 90 % bootstrap interval "
             f"over pairs; diff paired. Closed loop: {w['s'].shape[0]} windows (t0 every "
             f"{args.stride:g} s, 3 s history, 5 s horizon) of the same pairs, pooled position RMSE "
             "(squared errors averaged over seeds), bins by the recorded |dv| over the horizon "
             f"(steady < 1 m/s), 90 % bootstrap intervals over pairs. Seeds {','.join(map(str, seeds))}.", ""]
    for c in names:
        r = results[c]
        lines += [f"## {c}: choice on development data (I-80 17:00-17:30)", "",
                  f"Configuration: {c} ({'default_config' if c == 'recommended' else 'chosen_params_config(ESTIMABLE)'}"
                  f"(likelihood=...), {r['cfgs'][r['inc']].n_final_moves} final sweeps); incumbent {r['inc']}.", "",
                  "Spacing error on the development pairs:", "", *spacing_lines(r["sp_rows"], r["inc"]), "",
                  "Closed-loop 5 s prediction on development pair windows:", "", *r["loop"], "",
                  f"Chosen for {c}: **{r['chosen']}** ({r['why']}).", ""]
    if not args.no_eval:
        lines += ["## Reported on evaluation data, after the choice (nothing fed back)", ""]
        for c in names:
            r = results[c]
            lines += [f"{c}: spacing error on the {len(eval_files)} I-80 16:00-16:15 pairs of the manifest:", "",
                      *spacing_lines(r["ev_rows"], r["inc"]), ""]
        if loops:
            lines += [f"Closed-loop 5 s position RMSE (m) of idm-pf, others replayed, {args.scenarios} "
                      f"scenarios x {args.targets} targets per dataset and seed (drawn as sumo-pf bench "
                      "draws them, one draw per seed); mean over scenarios and seeds; diff to the "
                      "configuration's incumbent, paired, 90 % bootstrap interval over scenarios:", "",
                      "| dataset | configuration | " + " | ".join(LIKELIHOODS) + " | diffs to the incumbent [90 %] | scenarios |",
                      "|---|---|" + "---|" * len(LIKELIHOODS) + "---|---|"]
            for d, m in loops.items():
                for c in names:
                    inc = results[c]["inc"]
                    base = np.asarray(m[(c, inc)])
                    diffs = []
                    for lk in LIKELIHOODS:
                        if lk == inc:
                            continue
                        x = np.asarray(m[(c, lk)]) - base
                        lo, hi = bootstrap_mean(x)
                        diffs.append(f"{lk} {x.mean():+.3f} [{lo:+.3f}, {hi:+.3f}]")
                    lines.append(f"| {d} | {c} | " + " | ".join(f"{np.mean(m[(c, lk)]):.3f}" for lk in LIKELIHOODS)
                                 + f" | {'; '.join(diffs)} | {len(base)} |")
            lines.append("")
    lines += ["Inputs (development pairs, the only data the choice used; tests/test_split.py "
              "checks them):"]
    lines += [f"- {f.name}" for f in dev_files]
    if not args.no_eval:
        lines += ["", "Evaluation inputs (reported only): the I-80 16:00-16:15 pair files of the "
                  "manifest" + (f", {args.us101}" if args.us101 else "") + (f", {args.i80}" if args.i80 else "")]
    text = "\n".join(lines) + "\n"
    with atomic_file(args.out, force=True) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
