"""Choose the IDM models' lateral default on whole development scenes WITH lane changes.

Why: ``IDM_LATERAL`` (sumo_pf/evaluation/controllers.py) was chosen by tools/tune_scene.py
on ``devsynth``, where none of the 144 tuning targets changed lanes, so "none" beat
"intent" by 2 mm on a set that cannot tell them apart. ``devsynth-lc``
(``tools/make_devsynth.py --set devsynth-lc``, seeds
:data:`sumo_pf.data.split.DEVSYNTH_LC_SEEDS`: below capacity, LC2013 parameters per driver,
~0.04-0.06 lane changes per vehicle and 5 s) has them.

The variants: ``idm-pf`` with the prediction defaults of this session named in full
(``noise=iid``, ``view_end=unknown``: tools/tune_scene.txt stage 2) and ``lateral`` =
none | const | intent (:mod:`sumo_pf.models.lateral`), and const-speed as the reference;
``sumo-pf bench`` with others replayed, 3 s history, 5 s horizon, bench seeds 0, 1, 2, each
12 scenarios x up to 12 targets, on devsynth-lc and on the old devsynth (seeds 40-43).
Per variant and set: the pooled 5 s 2-D position RMSE (lateral error included) over all
targets, x const speed, and the paired difference to lateral=none with a 90 % bootstrap
interval over scenarios (2,000 resamples, seed 0; tools/tune_scene.py's ``table``); the
pooled lateral RMSE at 5 s and the lane changes in the horizon (recorded / predicted /
true positive, precision, recall: :func:`sumo_pf.evaluation.metrics.lane_changes`), summed
over the scenarios.

The rule, declared before the first run: the default changes from ``none`` to a candidate
only if the candidate's all-targets paired interval on devsynth-lc lies wholly below 0 AND
on devsynth it is not worse beyond its interval (the interval's lower end is not above 0);
among several such candidates the one with the lowest pooled RMSE on devsynth-lc. Lateral
RMSE and lane-change precision/recall are reported, not part of the rule.

Stage 2, declared while stage 1 was running and before any of its figures was read: one
more lateral model, ``intent-cos`` (:class:`sumo_pf.models.lateral.CosineLateral`: intent's
decision, executed as the rest of a raised-cosine lane change whose phase and duration are
read off the t0 offset and lateral speed, instead of intent's bounded-acceleration move),
run with the three others in the same bench settings (same seeds, so the same scenarios and
targets); the same rule, with stage 1's choice in place of ``none``.

Stage 3, declared after stage 1's table had been read and before any of stage 2's figures
was: on devsynth (no lane changes) intent was 2 mm worse than none, as its *keep* intent
brakes the t0 lateral speed (noise there) at a_lat instead of holding the offset. The
candidates ``intent-hold`` and ``intent-cos-hold`` (``hold=True``: a keep target holds its
offset at once) run in the same settings; the same rule, with stage 2's choice in place of
``none``. Three stages on one development set make the last choice mildly optimistic.

    python tools/make_devsynth.py --out /tmp/lat/devsynth
    python tools/make_devsynth.py --set devsynth-lc --out /tmp/lat/devsynth-lc
    OMP_NUM_THREADS=1 nice -n 5 python tools/tune_lateral_scene.py --data-lc /tmp/lat/devsynth-lc \\
        --data /tmp/lat/devsynth --runs /tmp/lat/runs > tools/tune_lateral_scene.txt
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np
import pandas as pd

SEEDS = (0, 1, 2)
#: more than tune_scene's 6 x 8: lane changes are a few % of targets, and a run is cheap
SCENARIOS = 12
TARGETS = 12
LATERAL = ("none", "const", "intent")
#: every option named, so a later change of a default cannot change a row
BASE = "idm-pf[noise=iid,lateral={},view_end=unknown]"
DEFAULT = BASE.format("none")
REFERENCE = "const-speed"
MODELS = tuple(BASE.format(m) for m in LATERAL) + (REFERENCE,)
#: stage 2's candidate (declared in the module docstring before stage 1 was read)
STAGE2 = BASE.format("intent-cos")
#: stage 3's candidates (declared in the module docstring before stage 2 was read)
STAGE3 = (BASE.format("intent-hold"), BASE.format("intent-cos-hold"))
LC_KEYS = ("lc_targets", "lc_recorded", "lc_predicted", "lc_true_positive", "lc_end_lane_correct")


def run(name: str, data: Path, runs: Path, seeds=SEEDS, scenarios: int = SCENARIOS,
        targets: int = TARGETS, models: tuple[str, ...] = MODELS, tag: str = "") -> list[Path]:
    """One bench run per seed into ``runs/<name>-seed<k><tag>`` (re-used when its settings
    match)."""
    from sumo_pf.evaluation.benchmark import Dataset, bench

    out = []
    for seed in seeds:
        folder = runs / f"{name}-seed{seed}{tag}"
        settings = {"data": name, "models": list(models), "seed": seed, "scenarios": scenarios,
                    "targets": targets}
        done = folder / "tune_settings.json"
        if not (done.exists() and json.loads(done.read_text()) == settings):
            bench([Dataset.parse(f"{name}={data}")], folder, n_scenarios=scenarios,
                  n_targets=targets, history=3.0, horizon=5.0, seed=seed, workers=1,
                  models=list(models), others=("replay",), cache=runs / f"cache-{name}",
                  progress=False, command="tools/tune_lateral_scene.py", force=True, samples=0)
            done.write_text(json.dumps(settings))
        out.append(folder)
    return out


def lateral_table(folders: list[Path], seed: int = 0, b: int = 2000) -> pd.DataFrame:
    """Per model: pooled 5 s lateral RMSE (per-scenario RMSEs pooled by their targets) with
    a 90 % bootstrap interval over scenarios, and the lane-change counts summed."""
    parts = []
    for f in folders:
        r = pd.read_csv(f / "results.csv")
        r["cluster"] = f.name + ":" + r["scenario"].astype(str)
        parts.append(r)
    r = pd.concat(parts, ignore_index=True)
    wide = r.pivot_table(index=["cluster", "model"], columns="metric", values="value").reset_index()
    wide["se_lat"] = wide["rmse_lateral_5s"] ** 2 * wide["n_targets"]
    names = np.sort(wide["cluster"].unique())
    rng = np.random.default_rng(seed)
    counts = np.stack([np.bincount(d, minlength=len(names))
                       for d in rng.integers(0, len(names), size=(b, len(names)))])
    rows = []
    for model, g in wide.groupby("model", sort=True):
        g = g.set_index("cluster").reindex(names)
        se, n = g["se_lat"].to_numpy(), g["n_targets"].to_numpy()
        boot = np.sqrt((counts * se).sum(1) / (counts * n).sum(1))
        row = {"model": model, "targets": int(n.sum()),
               "rmse_lat": float(np.sqrt(se.sum() / n.sum())),
               "rmse_lat_lo": float(np.quantile(boot, 0.05)),
               "rmse_lat_hi": float(np.quantile(boot, 0.95))}
        for k in LC_KEYS:
            row[k] = int(g[k].sum())
        tp, pr, rc = row["lc_true_positive"], row["lc_predicted"], row["lc_recorded"]
        row["precision"] = tp / pr if pr else float("nan")
        row["recall"] = tp / rc if rc else float("nan")
        row["end_lane"] = row["lc_end_lane_correct"] / max(1, row["lc_targets"])
        rows.append(row)
    return pd.DataFrame(rows)


def _wall(folders: list[Path]) -> float:
    """Wall seconds the bench runs in ``folders`` took (from their timings.json)."""
    out = 0.0
    for f in folders:
        t = json.loads((f / "timings.json").read_text())
        out += t["convert"] + t["draw"] + t["simulate_wall"]
    return out


def markdown(pos: pd.DataFrame, lat: pd.DataFrame, models: tuple[str, ...] = MODELS,
             default: str = DEFAULT) -> str:
    pos = pos[pos["bin"] == "all"].set_index("model")
    lat = lat.set_index("model")
    ref = "lateral=" + default.split("lateral=")[1].split(",")[0]
    lines = [f"| variant | targets | pos. RMSE 5 s (m) | x const speed [90 %] | - {ref} (m) "
             "[90 %] | lateral RMSE 5 s (m) [90 %] | lane changes rec / pred / TP | precision "
             "| recall | end lane |", "|---|---|---|---|---|---|---|---|---|---|"]
    for m in models:
        p, q = pos.loc[m], lat.loc[m]
        f2 = (lambda x: "-" if not np.isfinite(x) else f"{x:.2f}")
        lines.append(
            f"| {m} | {int(p['targets'])} | {p['rmse']:.3f} | {p['x_cs']:.2f} [{p['x_cs_lo']:.2f}, "
            f"{p['x_cs_hi']:.2f}] | {p['diff']:+.3f} [{p['diff_lo']:+.3f}, {p['diff_hi']:+.3f}] | "
            f"{q['rmse_lat']:.3f} [{q['rmse_lat_lo']:.3f}, {q['rmse_lat_hi']:.3f}] | "
            f"{int(q['lc_recorded'])} / {int(q['lc_predicted'])} / {int(q['lc_true_positive'])} | "
            f"{f2(q['precision'])} | {f2(q['recall'])} | {q['end_lane']:.3f} |")
    return "\n".join(lines)


def choose(pos_lc: pd.DataFrame, pos_old: pd.DataFrame, models: tuple[str, ...] = MODELS,
           default: str = DEFAULT) -> tuple[str, list[str]]:
    """The declared rule (module docstring): (chosen variant, the reasons)."""
    a = pos_lc[pos_lc["bin"] == "all"].set_index("model")
    o = pos_old[pos_old["bin"] == "all"].set_index("model")
    ok, why = [], []
    for m in models:
        if m in (default, REFERENCE):
            continue
        better = a.loc[m, "diff_hi"] < 0
        worse_old = o.loc[m, "diff_lo"] > 0
        if better and not worse_old:
            ok.append(m)
        why.append(f"{m}: devsynth-lc {a.loc[m, 'diff']:+.3f} m [{a.loc[m, 'diff_lo']:+.3f}, "
                   f"{a.loc[m, 'diff_hi']:+.3f}]{' (wholly below 0)' if better else ''}; devsynth "
                   f"{o.loc[m, 'diff']:+.3f} m [{o.loc[m, 'diff_lo']:+.3f}, {o.loc[m, 'diff_hi']:+.3f}]"
                   f"{' (worse beyond its interval)' if worse_old else ''}")
    if not ok:
        return default, why
    return min(ok, key=lambda m: a.loc[m, "rmse"]), why



def stage(n: int, title: str, models: tuple[str, ...], default: str, args: argparse.Namespace,
          seeds: tuple[int, ...], last: bool = False) -> str:
    """Stage ``n`` (2, 3): ``models`` against the previous stage's choice ``default`` on both
    development sets, same seeds and settings; prints its tables and returns its choice."""
    from tools.tune_scene import load, table

    sets, all_folders = {}, []
    for name, data in (("devsynth-lc", args.data_lc), ("devsynth", args.data)):
        folders = run(name, data, args.runs, seeds, args.scenarios, models=models, tag=f"-stage{n}")
        all_folders += folders
        t = load(folders)
        sets[name] = (t, table(t, default=default), lateral_table(folders))
    chosen, why = choose(sets["devsynth-lc"][1], sets["devsynth"][1], models=models,
                         default=default)
    print(f"\n# Stage {n}: {title} against stage {n - 1}'s choice (same seeds and settings)\n")
    for name, (t, pos, lat) in sets.items():
        print(f"## {name}: {t['cluster'].nunique()} scenarios, "
              f"{t.drop_duplicates(['cluster', 'vehicle_id']).shape[0]} targets\n")
        print(markdown(pos, lat, models=models, default=default))
        print()
    for w in why:
        print(f"- {w}")
    label = "Chosen" if last else f"Stage {n} chosen"
    print(f"\n{label}: {chosen}" + (" (the default stays)" if chosen == DEFAULT else "")
          + f"; stage {n}'s bench runs took {_wall(all_folders):.0f} s wall")
    return chosen


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data-lc", type=Path, required=True,
                    help="tools/make_devsynth.py --set devsynth-lc's folder")
    ap.add_argument("--data", type=Path, required=True, help="tools/make_devsynth.py's folder")
    ap.add_argument("--runs", type=Path, required=True, help="where the bench runs go (kept)")
    ap.add_argument("--seeds", default=",".join(map(str, SEEDS)), help="(a timing run only)")
    ap.add_argument("--scenarios", type=int, default=SCENARIOS, help="(a timing run only)")
    args = ap.parse_args(argv)
    from sumo_pf.data import split
    from tools.machine import describe
    from tools.tune_scene import load, table

    seeds = tuple(int(s) for s in args.seeds.split(","))
    sets, all_folders = {}, []
    for name, data in (("devsynth-lc", args.data_lc), ("devsynth", args.data)):
        folders = run(name, data, args.runs, seeds, args.scenarios)
        all_folders += folders
        t = load(folders)
        sets[name] = (data, t, table(t, default=DEFAULT), lateral_table(folders))
    chosen, why = choose(sets["devsynth-lc"][2], sets["devsynth"][2])
    print("# tools/tune_lateral_scene.py: the IDM models' lateral default on development "
          "scenes with lane changes\n")
    print(f"Inputs (development: devsynth-lc, seeds {list(split.DEVSYNTH_LC_SEEDS)}, and "
          f"devsynth, seeds {list(split.DEVSYNTH_SEEDS)}; tools/make_devsynth.py):")
    for name, (data, *_rest) in sets.items():
        for f in sorted(p.name for p in data.iterdir() if p.is_file()):
            role = getattr(split.period_of_source(f), "role", None)
            print(f"- {f}" + ("" if role == split.DEVELOPMENT else f"  NOT DEVELOPMENT ({role})"))
    print(f"\nbench seeds {list(seeds)}, {args.scenarios} scenarios x up to {TARGETS} targets "
          "each, others replayed, 3 s history, 5 s horizon; bootstrap 2000 resamples over "
          f"scenarios; machine: {describe()}; stage 1's bench runs took {_wall(all_folders):.0f} s "
          "wall (their timings.json; a shared, loaded machine)\n")
    for name, (data, t, pos, lat) in sets.items():
        n_sc = t["cluster"].nunique()
        n_t = t.drop_duplicates(["cluster", "vehicle_id"]).shape[0]
        print(f"## {name}: {n_sc} scenarios, {n_t} targets\n")
        print(markdown(pos, lat))
        print()
    print("Rule: the default (lateral=none) changes only if a candidate's all-targets paired "
          "interval on devsynth-lc lies wholly below 0 and on devsynth it is not worse beyond "
          "its interval; among several, the lowest pooled RMSE on devsynth-lc.\n")
    for w in why:
        print(f"- {w}")
    print(f"\nStage 1 chosen: {chosen}" + (" (the default stays)" if chosen == DEFAULT else ""))

    # stage 2 (declared before stage 1 was read): intent-cos against stage 1's choice
    final = stage(2, STAGE2, tuple(dict.fromkeys((DEFAULT, chosen, BASE.format("intent"), STAGE2,
                                                  REFERENCE))), chosen, args, seeds)
    # stage 3 (declared before stage 2 was read): a keep target holds its offset at once
    stage(3, ", ".join(STAGE3), tuple(dict.fromkeys((DEFAULT, final, *STAGE3, REFERENCE))), final,
          args, seeds, last=True)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    sys.exit(main())
