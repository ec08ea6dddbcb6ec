"""Simulation-based calibration of the particle filter's 50 % / 90 % intervals.

Draws drivers (``--population``), simulates them behind real recorded I-80 leaders with
every generator of :mod:`sumo_pf.evaluation.calibration_check`, observes them at each
position noise, estimates them with ``--config`` (``all`` = ``sumo-pf estimate --params
all``; ``recommended`` = ``default_config()``), and writes a markdown table (coverage per
parameter x generator x noise x window with a 95 % Wilson interval, pooled over seeds and
drivers; rank-histogram chi-square) plus a rank-histogram figure.

Leaders: ``--leaders dev`` = the development pair files (17:00-17:30, for tuning),
``--leaders eval`` = the evaluation pair files (16:00-16:15, for the reported table); see
/work/HELPERS.md's declared split. Seeds: tuning runs use 100..; reported runs 1000..; the
test in tests/evaluation/test_calibration_check.py uses 777 (never tuned on).

    python tools/calibrate.py --leaders eval --seeds 1000-1004 --drivers 100 \
        --out docs/calibration/eval-all.md
"""
from __future__ import annotations

import argparse
import shlex
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sumo_pf.data.pairs import load_pairs  # noqa: E402
from sumo_pf.estimation.config import chosen_params_config, default_config  # noqa: E402
from sumo_pf.estimation.pf.estimate import estimate_observations  # noqa: E402
from sumo_pf.evaluation import calibration_check as cc  # noqa: E402

PAIRS = Path("/work/shared/data/cf_pairs/i80_teryzh/train")
PERIODS = {"dev": ("0500pm", "0515pm"), "eval": ("0400pm",)}
DT = 0.1
COLUMNS = ["seed", "window", "generator", "noise", "param", "driver", "ok", "cover50", "cover90",
           "cover90_raw", "rank", "width90_rel", "identified", "truth"]


def seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(x) for x in text.split(",")]


def floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",")]


def load_leader_pairs(which: str):
    files = sorted({f for per in PERIODS[which] for f in PAIRS.glob(f"*{per}*.csv")})  # a file can match two periods
    pairs, seen = [], set()
    for p in load_pairs(files):
        key = (round(float(p.s_l[0]), 3), round(float(p.t[0]), 1))
        if key in seen or abs(p.dt - DT) > 1e-9:
            continue  # the same recording extracted twice
        seen.add(key)
        pairs.append(p)
    return pairs


def config_of(name: str, particles: int, overrides: dict):
    if name == "all":
        return chosen_params_config(None, n_particles=particles, **overrides)
    if name == "recommended":
        return default_config(n_particles=particles, **overrides)
    raise SystemExit(f"unknown --config {name}")


def run(args: argparse.Namespace) -> pd.DataFrame:
    pairs = load_leader_pairs(args.leaders)
    cfg = config_of(args.config, args.particles, args.override)
    rows = []
    for seed in args.seeds:
        for w in args.windows:
            n_frames = int(round(w / DT)) + 1
            for gen in args.generators:
                # leaders, drivers and noise depend on (seed, window) only: every generator
                # drives the same drivers behind the same leaders with the same noise
                rng = np.random.default_rng([seed, int(round(w * 10))])
                leaders = cc.leader_windows(pairs, n_frames, args.drivers, rng)
                truth = cc.draw_drivers(args.population, leaders, rng)
                sim_rng = np.random.default_rng([seed, int(round(w * 10)), 1])
                with tempfile.TemporaryDirectory() as tmp:
                    x = cc.simulate(gen, leaders, truth, DT, sim_rng, workdir=tmp)
                for r in args.noises:
                    obs_rng = np.random.default_rng([seed, int(round(w * 10)), 2, int(round(r * 1000))])
                    obs = cc.observe(leaders, x, r, DT, obs_rng)
                    fit = estimate_observations(obs, cfg, seed=seed)
                    sc = cc.score(truth, fit, np.random.default_rng([seed, 3]))
                    rel = cc.prior_coverage_floor(fit)
                    pc = cc.clamp_posterior(fit)
                    if pc is not None:  # the latent clamp indicator: its truth is the generator's
                        for i in range(len(leaders)):
                            rows.append((seed, w, gen, r, "P(clamped)", i, bool(fit.has_posterior[i]),
                                         False, False, False, -1, float(pc[i]), False,
                                         cc.CLAMPED_TRUTH[gen]))
                    for p, d in sc.items():
                        ident = fit.drivers[f"{p}_identified"].to_numpy()
                        for i in range(len(leaders)):
                            rows.append((seed, w, gen, r, p, i, bool(d["ok"][i]), bool(d["cover50"][i]),
                                         bool(d["cover90"][i]), bool(d["cover90_raw"][i]),
                                         int(d["rank"][i]), float(rel[p][i]),
                                         bool(ident[i]), float(truth[p][i])))
                print(f"seed {seed} window {w:g} s {gen}: done ({time.perf_counter() - T0:.0f} s)",
                      flush=True)
        if args.rows is not None:  # a checkpoint per seed: a stopped run keeps its finished seeds
            _save_rows(pd.DataFrame(rows, columns=COLUMNS), args.rows)
    return pd.DataFrame(rows, columns=COLUMNS)


def _save_rows(df: pd.DataFrame, path: Path) -> None:
    from sumo_pf.atomic import atomic_file

    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(path) as tmp:
        df.to_csv(tmp, index=False)


def _ci(k: int, n: int) -> str:
    lo, hi = cc.wilson(k, n)
    return f"{k / n:.2f} [{lo:.2f}, {hi:.2f}]" if n else "-"


def table(df: pd.DataFrame, keys: list[str]) -> list[str]:
    head = keys + ["n", "90 % coverage [95 % CI]", "50 % coverage [95 % CI]", "90 % particles",
                   "rank chi2 (p)", "median w90 / prior w90", "identified"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key, g in df.groupby(keys, sort=False):
        key = key if isinstance(key, tuple) else (key,)
        n = len(g)
        stat, pv = cc.rank_chi2(g["rank"].to_numpy())
        flag = "" if 0.85 <= g["cover90"].mean() <= 0.95 else " **"
        out.append("| " + " | ".join(
            [f"{k:g}" if isinstance(k, float) else str(k) for k in key]
            + [str(n), _ci(int(g["cover90"].sum()), n) + flag, _ci(int(g["cover50"].sum()), n),
               f"{g['cover90_raw'].mean():.2f}",
               f"{stat:.0f} ({pv:.3f})", f"{g['width90_rel'].median():.2f}",
               f"{g['identified'].mean():.2f}"]) + " |")
    return out


def figure(df: pd.DataFrame, path: Path, title: str) -> None:
    from matplotlib.figure import Figure

    gens = list(dict.fromkeys(df["generator"]))
    params = list(dict.fromkeys(df["param"]))
    fig = Figure(figsize=(2.2 * len(params), 1.9 * len(gens)))
    axes = fig.subplots(len(gens), len(params), squeeze=False)
    for i, gname in enumerate(gens):
        for j, p in enumerate(params):
            ax = axes[i][j]
            r = df[(df["generator"] == gname) & (df["param"] == p)]["rank"].to_numpy()
            ax.hist(r, bins=np.linspace(0, 100, 21), color="0.4")
            ax.axhline(len(r) / 20, color="r", lw=0.8)
            ax.set_yticks([])
            ax.set_xticks([0, 50, 100])
            if i == 0:
                ax.set_title(p, fontsize=9)
            if j == 0:
                ax.set_ylabel(gname, fontsize=9)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=80)


def main() -> int:
    global T0
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--leaders", choices=tuple(PERIODS), default="dev")
    ap.add_argument("--config", choices=("all", "recommended"), default="all")
    ap.add_argument("--population", choices=cc.POPULATIONS, default="prior")
    ap.add_argument("--seeds", type=seeds, default=seeds("100-104"))
    ap.add_argument("--drivers", type=int, default=100)
    ap.add_argument("--windows", type=floats, default=floats("3,20,60"))
    ap.add_argument("--noises", type=floats, default=floats("0.02,0.1,0.5"))
    ap.add_argument("--generators", type=lambda s: s.split(","), default=list(cc.GENERATORS))
    ap.add_argument("--particles", type=int, default=500)
    ap.add_argument("--set", dest="override", action="append", default=[],
                    help="FilterConfig field=value (python literal), e.g. shrink=0.9")
    ap.add_argument("--out", type=Path, required=True, help="markdown table (figure beside it)")
    ap.add_argument("--rows", type=Path, default=None,
                    help="also write the per-driver rows (csv) after every seed")
    ap.add_argument("--from-rows", type=Path, default=None,
                    help="make the table from such a csv instead of running (the other options "
                         "must be the run's)")
    args = ap.parse_args()
    import ast
    args.override = {k: ast.literal_eval(v) for k, v in (s.split("=", 1) for s in args.override)}
    T0 = time.perf_counter()
    if args.from_rows is not None:  # the table of a (possibly stopped) run's checkpoint
        df = pd.read_csv(args.from_rows)
        args.seeds = sorted(int(x) for x in df["seed"].unique())
    else:
        df = run(args)
    sys.path.insert(0, str(ROOT / "tools"))
    from machine import describe  # tools/machine.py
    cmd = "python tools/calibrate.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    lines = [f"<!-- generated by: {cmd} ; do not edit by hand -->",
             f"# Calibration: config {args.config}, population {args.population}, "
             f"{args.leaders} leaders",
             "", f"Command: `{cmd}`", "",
             f"Seeds {args.seeds}, {args.drivers} drivers per seed and window, windows "
             f"{args.windows} s, position noise {args.noises} m, {args.particles} particles, "
             f"overrides {args.override or 'none'}. Wall {time.perf_counter() - T0:.0f} s on "
             f"{describe()} (shared, loaded machine).",
             "", "`**` = 90 % coverage outside [0.85, 0.95]. Rank chi2: 10 bins, 9 dof.",
             "`median w90 / prior w90`: the particles' 90 % interval's width over the prior's.",
             "Coverage columns: the intervals the drivers table reports (an unidentified v_des "
             "widened to its prior's); `90 % particles`: the particles' own 90 % quantiles.", "",
             "## Pooled over windows and noise: parameter x generator", ""]
    clamp = df[df["param"] == "P(clamped)"]
    df = df[df["param"] != "P(clamped)"]
    lines += table(df, ["param", "generator"])
    lines += ["", "## Parameter x generator x noise (pooled over windows)", ""]
    lines += table(df, ["param", "generator", "noise"])
    lines += ["", "## Parameter x generator x window (pooled over noise)", ""]
    lines += table(df, ["param", "generator", "window"])
    if len(clamp):
        lines += ["", "## The latent clamp indicator: posterior P(clamped) (truth: ballistic 1, "
                  "euler and sumo 0)", "",
                  "| generator | noise | window | n | mean P(clamped) | share > 0.5 | share > 0.9 |",
                  "|---|---|---|---|---|---|---|"]
        for (g, r, w), grp in clamp[clamp["ok"]].groupby(["generator", "noise", "window"], sort=False):
            p = grp["width90_rel"].to_numpy()  # the column holds P(clamped) for these rows
            lines.append(f"| {g} | {r:g} | {w:g} | {len(p)} | {p.mean():.2f} | "
                         f"{(p > 0.5).mean():.2f} | {(p > 0.9).mean():.2f} |")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig_path = args.out.with_suffix(".png")
    figure(df, fig_path, f"rank histograms: {args.config}, {args.population}, {args.leaders}")
    lines += ["", f"![rank histograms]({fig_path.name})", ""]
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines[:40]))
    return 0


T0 = 0.0
if __name__ == "__main__":
    raise SystemExit(main())
