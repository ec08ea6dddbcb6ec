"""Choose the prediction defaults of ``idm-pf`` on whole development scenes (``devsynth``).

The variants (driver memory: ``--noise iid|ar1``; the lateral model: ``--lateral
none|const|intent``) run through ``sumo-pf bench`` on the synthetic camera views of
``tools/make_devsynth.py`` (development data, :data:`sumo_pf.data.split.DEVSYNTH_SEEDS`),
others replayed, 3 s history, 5 s horizon, with several bench seeds (each draws its own
scenarios, targets and filter seeds). Per variant: the pooled 5 s position RMSE over all
targets of all seeds, per |dv| bin (steady |dv| < 1 m/s, accelerating, braking), divided by
constant speed's, and the paired difference to the shipped default (ar1 + intent) with a
90 % bootstrap interval over scenarios (targets of one scenario share its traffic).

The rule, declared before the first run: a default changes only if the paired interval of
the difference in the pooled RMSE (all targets) lies wholly on the better side (below 0),
and the candidate is not worse beyond its interval in any |dv| bin; among several such
candidates the one with the lowest pooled RMSE. Otherwise the default stays.

Stage 2 was added after stage 1's table had been read (same seeds, settings and rule): on
stage 1's answer (:data:`STAGE2_DEFAULT`), a leader that left the view either frees the
road (``view_end=free``, the scene as replayed) or stays a leader at its last speed
(``view_end=unknown``, :mod:`sumo_pf.evaluation.view_end`), with memory and with i.i.d.
noise; the i.i.d. candidate was named because stage 1 had rejected it for one bin only.

    python tools/make_devsynth.py --out /tmp/pred-devsynth
    python tools/tune_scene.py --data /tmp/pred-devsynth --runs /tmp/pred-tune \\
        > tools/tune_scene.txt
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np
import pandas as pd

#: bench seeds (each its own scenarios, targets and filter seeds)
SEEDS = (0, 1, 2)
SCENARIOS = 6
TARGETS = 8
NOISE = ("iid", "ar1")
LATERAL = ("none", "const", "intent")
#: every label names all three options, so a later change of a default cannot change a
#: row (view_end=free: the scene as replayed, the only behaviour before stage 2)
DEFAULT = "idm-pf[noise=ar1,lateral=intent,view_end=free]"  # the default before this tool
REFERENCE = "const-speed"
B = 2000  # bootstrap resamples
BINS = (("steady", lambda dv: np.abs(dv) < 1.0), ("accelerating", lambda dv: dv >= 1.0),
        ("braking", lambda dv: dv <= -1.0), ("all", lambda dv: np.isfinite(dv)))


#: stage 2, on stage 1's answer: a leader that left the view is free road (SUMO's scene) or
#: still there at its last speed (``view_end``, sumo_pf.evaluation.view_end)
STAGE2_DEFAULT = "idm-pf[noise=ar1,lateral=none,view_end=free]"
STAGE2 = (STAGE2_DEFAULT, "idm-pf[noise=ar1,lateral=none,view_end=unknown]",
          "idm-pf[noise=iid,lateral=none,view_end=unknown]", REFERENCE)


def run(data: Path, runs: Path, seeds=SEEDS, models: list[str] | None = None,
        tag: str = "") -> list[Path]:
    """One bench run per seed into ``runs/seed<k><tag>`` (kept: re-running the tool re-uses
    a finished run with the same settings)."""
    from sumo_pf.evaluation.benchmark import Dataset, bench, model_variants

    if models is None:
        models = model_variants(["idm-pf", REFERENCE], noise=NOISE, lateral=LATERAL,
                                view_end=("free",))
    out = []
    for seed in seeds:
        folder = runs / f"seed{seed}{tag}"
        settings = {"models": models, "seed": seed, "scenarios": SCENARIOS, "targets": TARGETS}
        done = folder / "tune_settings.json"
        if not (done.exists() and json.loads(done.read_text()) == settings):
            bench([Dataset.parse(f"devsynth={data}")], folder, n_scenarios=SCENARIOS,
                  n_targets=TARGETS, history=3.0, horizon=5.0, seed=seed, workers=1,
                  models=models, others=("replay",), cache=runs / "cache", progress=False,
                  command="tools/tune_scene.py", force=True, samples=0)
            done.write_text(json.dumps(settings))
        out.append(folder)
    return out


def load(folders: list[Path]) -> pd.DataFrame:
    """Per target and model: squared 5 s error, dv, and a cluster key (seed, scenario)."""
    parts = []
    for f in folders:
        t = pd.read_csv(f / "targets.csv")
        t = t[t["history"] == t["history"].max()]
        t["cluster"] = f.name + ":" + t["scenario"].astype(str)
        parts.append(t)
    t = pd.concat(parts, ignore_index=True)
    t["se"] = t["error_position_5s"] ** 2
    return t


def table(t: pd.DataFrame, default: str = DEFAULT, seed: int = 0) -> pd.DataFrame:
    """Per model and bin: targets, pooled RMSE, x const speed with its interval, the paired
    difference to ``default`` with its 90 % interval (bootstrap over scenarios)."""
    rng = np.random.default_rng(seed)
    wide = t.pivot_table(index=["cluster", "vehicle_id"], columns="model", values="se")
    dv = t.drop_duplicates(["cluster", "vehicle_id"]).set_index(["cluster", "vehicle_id"])["dv_mps"]
    dv = dv.reindex(wide.index).to_numpy()
    clusters = wide.index.get_level_values(0).to_numpy()
    names, inv = np.unique(clusters, return_inverse=True)
    draws = rng.integers(0, len(names), size=(B, len(names)))
    counts = np.stack([np.bincount(d, minlength=len(names)) for d in draws])  # B x clusters
    rows = []
    for bin_name, pick in BINS:
        m = pick(dv)
        if not m.any():
            continue
        w = counts[:, inv[m]]  # B x targets: each target weighted by its cluster's count
        def pooled(col: str) -> tuple[float, np.ndarray]:
            x = wide[col].to_numpy()[m]
            return float(np.sqrt(x.mean())), np.sqrt((w * x).sum(1) / np.maximum(w.sum(1), 1))
        cs, cs_b = pooled(REFERENCE)
        d0, d0_b = pooled(default)
        for col in wide.columns:
            r, r_b = pooled(col)
            ratio = r_b / cs_b
            diff = r_b - d0_b
            rows.append({"bin": bin_name, "model": col, "targets": int(m.sum()), "rmse": r,
                         "x_cs": r / cs, "x_cs_lo": np.quantile(ratio, 0.05),
                         "x_cs_hi": np.quantile(ratio, 0.95), "diff": r - d0,
                         "diff_lo": np.quantile(diff, 0.05), "diff_hi": np.quantile(diff, 0.95)})
    return pd.DataFrame(rows)


def choose(tab: pd.DataFrame, default: str = DEFAULT) -> tuple[str, list[str]]:
    """The declared rule (module docstring): (chosen model, the reasons)."""
    allb = tab[tab["bin"] == "all"].set_index("model")
    ok = []
    why = []
    for model in allb.index:
        if model == default or not model.startswith("idm-pf"):
            continue
        r = tab[tab["model"] == model].set_index("bin")
        better = allb.loc[model, "diff_hi"] < 0
        worse_bins = [b for b in r.index if b != "all" and r.loc[b, "diff_lo"] > 0]
        if better and not worse_bins:
            ok.append(model)
        why.append(f"{model}: all-targets difference {allb.loc[model, 'diff']:+.3f} m "
                   f"[{allb.loc[model, 'diff_lo']:+.3f}, {allb.loc[model, 'diff_hi']:+.3f}]"
                   f"{' (wholly below 0)' if better else ''}"
                   + (f"; worse beyond its interval in {', '.join(worse_bins)}" if worse_bins else ""))
    if not ok:
        return default, why
    best = min(ok, key=lambda m: allb.loc[m, "rmse"])
    return best, why


def markdown(tab: pd.DataFrame) -> str:
    lines = ["| variant | bin | targets | pooled RMSE 5 s (m) | x const speed [90 %] | "
             "- default (m) [90 %] |", "|---|---|---|---|---|---|"]
    for _, r in tab.sort_values(["bin", "model"], kind="stable").iterrows():
        lines.append(f"| {r['model']} | {r['bin']} | {r['targets']} | {r['rmse']:.3f} | "
                     f"{r['x_cs']:.2f} [{r['x_cs_lo']:.2f}, {r['x_cs_hi']:.2f}] | "
                     f"{r['diff']:+.3f} [{r['diff_lo']:+.3f}, {r['diff_hi']:+.3f}] |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="tools/make_devsynth.py's folder")
    ap.add_argument("--runs", type=Path, required=True, help="where the bench runs go (kept)")
    args = ap.parse_args(argv)
    from sumo_pf.data import split
    from tools.machine import describe  # noqa: F401  (the CPU line below)

    folders = run(args.data, args.runs)
    t = load(folders)
    tab = table(t)
    chosen, why = choose(tab)
    files = sorted(p.name for p in args.data.iterdir() if p.is_file())
    print("# tools/tune_scene.py: prediction defaults on whole development scenes (devsynth)\n")
    print(f"Inputs (development: devsynth, seeds {list(split.DEVSYNTH_SEEDS)}, "
          "tools/make_devsynth.py):")
    for f in files:
        role = getattr(split.period_of_source(f), "role", None)
        print(f"- {f}" + ("" if role == split.DEVELOPMENT else f"  NOT DEVELOPMENT ({role})"))
    print(f"\nbench seeds {list(SEEDS)}, {SCENARIOS} scenarios x up to {TARGETS} targets each, "
          f"others replayed, 3 s history, 5 s horizon; {len(t['cluster'].unique())} scenarios, "
          f"{t.drop_duplicates(['cluster', 'vehicle_id']).shape[0]} targets; bootstrap {B} "
          "resamples over scenarios; machine: " + describe() + "\n")
    print(markdown(tab))
    print("\nRule: change the default only if the all-targets paired interval lies wholly "
          "below 0 and no bin is worse beyond its interval.\n")
    for w in why:
        print(f"- {w}")
    print(f"\nChosen: {chosen}" + (" (the default stays)" if chosen == DEFAULT else ""))

    # stage 2 (added after stage 1 had chosen; its rule is the same)
    folders = run(args.data, args.runs, models=list(STAGE2), tag="-view")
    t = load(folders)
    tab = table(t, default=STAGE2_DEFAULT)
    chosen2, why = choose(tab, default=STAGE2_DEFAULT)
    print("\n## Stage 2: a leader that left the view (view_end free = SUMO's free road, "
          "unknown = still there at its last speed), on stage 1's answer\n")
    print(f"the same seeds and settings; {len(t['cluster'].unique())} scenarios, "
          f"{t.drop_duplicates(['cluster', 'vehicle_id']).shape[0]} targets\n")
    print(markdown(tab))
    print()
    for w in why:
        print(f"- {w}")
    print(f"\nChosen: {chosen2}" + (" (the default stays)" if chosen2 == STAGE2_DEFAULT else ""))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    sys.exit(main())
