"""``sumo-pf validate`` on synthetic (development) scenes: the settings of the study and of
the exported types, chosen where the drivers are known.

Development data only (HELPERS.md; seeds declared here): ``sumo-pf synth`` recordings of
3 lanes x 300 m recorded with ``--lead-out 300`` (traffic beyond the camera's view), 60 s,
1,800 veh/h per lane, 0.3 m position noise; converted, every driver estimated with the
shipped default configuration (``sumo-pf estimate``), exported with ``sumo-pf
export-vtypes --speed absolute`` (the synthetic road has no posted limit) and validated
with ``validate(..., repeats=1)`` on the per-driver, population and sumo-default studies
(the machine was shared by eight sessions: the lean set). Compared:

* ``--unidentified population`` (the shipped default) against ``posterior``: what a
  parameter the filter did not identify takes in the exported type;
* ``--downstream recorded`` against ``open``: the study's boundary beyond the section;
* ``truth``: a type file of the generator's own drivers (every parameter the truth, sigma
  in ``sigma_idm``, which SUMO's IDM ignores): what the best per-driver types reach.

* ``--equilibrium filter`` (the filter's tau, estimated with a_max and b_pref held at 1
  and 1.5) against ``tau`` and ``tau-dmin`` (tau, or tau and d_min, refitted so that the
  type's IDM equilibrium gap matches the driver's recorded steady-state gaps), on the
  synthetic scenes (``--downstream open``) and, first, on the DEVELOPMENT I-80 pairs
  (17:00-17:30, :func:`sumo_pf.data.split.development_pair_files`): each pair's follower
  is estimated on the whole pair with the shipped default (``default_config()``, seed 0),
  its type exported by the one writer (``vtypes_tree`` with the pair's steady rows,
  ``steady_rows``), and the type driven behind the recorded leader from the recorded
  initial state (``simulate_pair``: SUMO's IDM as the one IDM, no noise, as a SUMO study
  drives it); pooled over pairs, the KS and Wasserstein distances of the follower's time
  headway (front-to-front spacing / speed, speed above 1 m/s) and speed to the recorded
  ones, and the median over pairs of the log ratio of simulated to recorded median
  headway (with a 90 % bootstrap interval over pairs). ``estimate --params all`` (all six
  parameters, flat priors) exported with ``filter`` is listed beside them, for
  the rule below (it is a setting of ``estimate``, not of the export), also with ``tau``
(for information).

Printed per scene and pooled (mean over scenes): KS and Wasserstein of speed and time
headway per study, and the goal ratio (per-driver / sumo-default; goal <= 0.5).
Decision rules (declared with the script): ``--downstream``: the boundary under which the
TRUTH types are nearer the recording (mean of the speed and headway KS of their
per-driver study: with the right drivers, the better boundary is the one whose study
reproduces the recording); ``--unidentified``: ``posterior``
replaces the default ``population`` if its mean goal ratio (four distances, scenes, under
the chosen boundary) is lower by more than 0.05 (both compared with ``--equilibrium
filter``, as when they were chosen); ``--equilibrium``: a refit mode replaces ``filter`` if
on the development pairs both its headway KS and its headway Wasserstein distance are
lower than ``filter``'s and its mean goal ratio on the synthetic scenes is at most
``filter``'s + 0.05; of several, the one with the lower pairs' headway Wasserstein. The
same rule decides whether the types should come from ``estimate --params all`` (row
``post+params-all`` of the scenes, ``params-all`` of the pairs; exported with
``--equilibrium filter``) rather than the shipped estimate (a recommendation for
``run.sh`` and the docs; the estimate's default is not the export's to change).

Usage: ``OMP_NUM_THREADS=1 python tools/validate_dev.py > tools/validate_dev.txt`` (the
committed output).

``--devsynth`` (committed output ``tools/validate_devsynth.txt``): what drives the distance
of the speed distribution, on the whole-scene development set ``devsynth``
(``tools/make_devsynth.py``, seeds ``DEVSYNTH_SEEDS`` 40-43: 5 lanes, a 200 m view with
300 m of road and traffic beyond it, 150 s, 2,000 veh/h/lane), in two kinds of scene
declared before the run: the WHOLE 150 s scene of seeds 40 and 41, and a WINDOW of 15 s of
every seed (``convert --time-range 40:55`` of the file's clock: a short view like the
US-101 scenes, 6-17 s, where every vehicle is on the road from the first frame and the
vehicles ahead of the view are not in the file); the machine's load allowed no more. The
synthetic road has no posted limit; the studies get the evaluation roads' 65 mph
(29.06 m/s, ``validate(lane_speed=)``) and the types are exported relative to it
(``--speed relative --speed-limit 29.06``: each driver's top speed is its v_des), so that
SUMO's default vType meets the cap it meets on US-101 and I-80 (on the network's 70 m/s it
drives at up to 55 m/s and every ratio to it is flattered). Each scene is converted and
estimated with the shipped defaults (``estimate --seed`` the devsynth seed), its types
exported as

* ``posterior``: the shipped default (``--unidentified posterior --equilibrium filter``),
* ``population``: ``--unidentified population``,
* ``recorded-max``: ``--unidentified recorded-max`` (an unidentified v_des = the driver's
  fastest recorded speed + 2 %),
* ``tau``: ``--equilibrium tau`` (posterior),
* ``truth``: the generator's own drivers (every parameter the truth),

and validated (``repeats=1``, seed 0) under both downstream boundaries, ``open`` and
``recorded`` (a property of the study, applied to every study alike: the sumo-default and
population studies are run once per scene and boundary and shared by all type files).
Printed: per kind of scene and boundary, the four distances (speed and headway, KS and
Wasserstein) of each type file's per-driver study, of the population and sumo-default
studies, and the goal ratios (per-driver / sumo-default).

Decision rules (declared before the run; a kind's figure is the mean over its scenes, the
pooled figure the mean of the two kinds' figures):

1. ``--downstream``: the boundary under which the TRUTH types' per-driver study is nearer
   the recording (pooled mean of its speed KS and headway KS). Note: in a whole devsynth
   scene the road beyond the view holds only vehicles the study has simulated itself, so
   the truth types' open study is exact there; the windows are where the boundary matters.
2. the exported types: under the chosen boundary, the estimated type file with the lowest
   pooled mean goal ratio (four distances) replaces the shipped default (``posterior``) if
   that ratio is lower than the default's by more than 0.05; ``tau``'s other condition (the
   development pairs' headway KS and Wasserstein lower than ``filter``'s) holds in the
   committed ``tools/validate_dev.txt``.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

SEEDS = (31, 32)  # development synthetic seeds (sumo_pf.data.split)
SCENE = ["--lanes", "3", "--length", "300", "--lead-out", "300", "--duration", "60", "--flow", "1800"]
DISTANCES = [("speed", "ks"), ("headway", "ks"), ("speed", "wasserstein"), ("headway", "wasserstein")]
PARAMS = ("v_des", "tau", "d_min", "a_max", "b_pref", "sigma")


def cli(argv: list[str]) -> None:
    from sumo_pf.cli import main

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        rc = main(argv)
    if rc != 0:
        raise SystemExit(f"sumo-pf {' '.join(argv)} exited {rc}")


def truth_table(truth: pd.DataFrame, path: Path) -> None:
    """The generator's drivers as a drivers table (every parameter identified)."""
    d = pd.DataFrame({"vehicle_id": truth["read_id"], "n_obs": truth["n_frames"], "ess": 1.0,
                      "log_evidence": 0.0, "estimable": True})
    for p in PARAMS:
        d[f"{p}_mean"] = truth[p]
        d[f"{p}_identified"] = True
    d["length"], d["width"] = truth["length"], truth["width"]
    d.to_csv(path, index=False)


def run_scene(seed: int, folder: Path) -> list[dict]:
    from sumo_pf.evaluation.validation import validate

    rec, truth = folder / "rec.txt", folder / "truth.csv"
    cli(["synth", "--out", str(rec), "--truth", str(truth), "--seed", str(seed), *SCENE])
    sc = folder / "sc"
    cli(["convert", str(rec), "--out", str(sc)])
    cli(["estimate", "--scenario", str(sc), "--out", str(folder / "drivers.csv"), "--seed", str(seed)])
    cli(["estimate", "--scenario", str(sc), "--out", str(folder / "drivers_all.csv"), "--seed", str(seed),
         "--params", "all"])
    truth_table(pd.read_csv(truth, comment="#"), folder / "truth_drivers.csv")
    types = {}
    for name, table, extra in (("population", "drivers.csv", ["--unidentified", "population"]),
                               ("posterior", "drivers.csv", ["--unidentified", "posterior"]),
                               ("truth", "truth_drivers.csv", []),
                               ("post+tau", "drivers.csv", ["--equilibrium", "tau"]),
                               ("post+tau-dmin", "drivers.csv", ["--equilibrium", "tau-dmin"]),
                               ("post+params-all", "drivers_all.csv", [])):
        types[name] = folder / f"{name}.types.xml"
        eq = [] if "--equilibrium" in extra else ["--equilibrium", "filter"]
        cli(["export-vtypes", str(folder / table), "--scenario", str(sc), "--speed", "absolute",
             "--out", str(types[name]), *extra, *eq])
    rows = []
    for name, tf in types.items():
        for down in (("open",) if name.startswith("post+") else ("recorded", "open")):
            res = validate(sc, tf, folder / f"v-{name}-{down}", seed=0, repeats=1, downstream=down,
                           models=("per-driver", "population", "sumo-default"))
            row = {"seed": seed, "types": name, "downstream": down,
                   "own": res["info"]["with_own_type"], "drawn": res["info"]["from_distribution"]}
            for q, dn in DISTANCES:
                for m in ("per-driver", "population", "sumo-default"):
                    v = res["models"][m][q][dn]
                    row[f"{m}|{q}.{dn}"] = np.nan if v is None else v["mean"]
                row[f"ratio|{q}.{dn}"] = row[f"per-driver|{q}.{dn}"] / row[f"sumo-default|{q}.{dn}"]
            rows.append(row)
    return rows


PAIR_CANDIDATES = ("filter", "tau", "tau-dmin", "params-all", "params-all+tau")


def pair_types(cfg_name: str, equilibrium: str, tracks: list, seed: int = 0) -> list:
    """Per development pair: the IDMParams of the follower's exported type (the one
    writer's attributes, read back from its XML)."""
    from sumo_pf.data.pairs import pair_from_tracks
    from sumo_pf.estimation.config import chosen_params_config, default_config
    from sumo_pf.estimation.pf.estimate import estimate_observations
    from sumo_pf.estimation.pf.observations import from_arrays
    from sumo_pf.models.idm import IDMParams
    from sumo_pf.sumo.vtypes import steady_rows, vtypes_tree

    cfg = default_config() if cfg_name == "default" else chosen_params_config(None)
    key = (cfg_name, seed)
    if key not in _TABLES:
        rows = []
        for k, tr in enumerate(tracks):
            p = pair_from_tracks(tr)
            obs = from_arrays(p.s_f, p.v_f, p.dt, lead_s=p.s_l, lead_v=p.v_l,
                              lead_length=p.leader_length)
            res = estimate_observations(obs, config=cfg, seed=seed)
            d = res.drivers.iloc[0].copy()
            d["vehicle_id"] = k
            for q, v in res.fixed.items():  # what sumo-pf estimate writes for fixed ones
                if f"{q}_mean" not in d.index:
                    d[f"{q}_fixed"] = v
            rows.append(d)
        _TABLES[key] = pd.DataFrame(rows)
    steady, vmax = {}, {}
    for k, tr in enumerate(tracks):
        p = pair_from_tracks(tr)
        fol = int(tr.df.loc[tr.df["leader_id"] >= 0, "vehicle_id"].iloc[0])
        st = steady_rows(tr.df)
        if str(fol) in st:
            steady[str(k)] = st[str(fol)]
        vmax[str(k)] = float(p.v_f.max())
    tree, _ = vtypes_tree(_TABLES[key], "pairs", speed="absolute", recorded_max=vmax,
                          steady=steady, equilibrium=equilibrium)
    out = {}
    for e in tree.getroot().iter("vType"):
        if e.get("id", "").startswith("driver_"):
            out[int(e.get("id")[7:])] = IDMParams(
                v_des=float(e.get("desiredMaxSpeed")), tau=float(e.get("tau")),
                d_min=float(e.get("minGap")), a_max=float(e.get("accel")),
                b_pref=float(e.get("decel")))
    return [out.get(k) for k in range(len(tracks))]


_TABLES: dict = {}


def _follower_measures(p, s_f: np.ndarray, v_f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(time headways, speeds) of a follower, measured as validation.measure does."""
    from sumo_pf.evaluation.validation import MIN_HEADWAY_SPEED

    moving = v_f > MIN_HEADWAY_SPEED
    return (p.s_l - s_f)[moving] / v_f[moving], v_f


def run_pairs() -> tuple[str, dict[str, dict[str, float]]]:
    """The development-pairs comparison of the module doc: its text and figures."""
    from scipy.stats import ks_2samp, wasserstein_distance

    from sumo_pf.data.pairs import pair_files, pair_from_tracks
    from sumo_pf.data.readers.cfpairs import read_pairs
    from sumo_pf.data.split import development_pair_files
    from sumo_pf.models.follower import simulate_pair

    files = development_pair_files(pair_files(ROOT.parent / "shared" / "data" / "cf_pairs" / "i80_teryzh"))
    tracks = [tr for f in files for tr in read_pairs(f)]
    pairs = [pair_from_tracks(tr) for tr in tracks]
    rec = [_follower_measures(p, p.s_f, p.v_f) for p in pairs]
    figs, lines = {}, []
    rng = np.random.default_rng(0)
    for name in PAIR_CANDIDATES:
        cfg, eq = (("all", name.partition("+")[2] or "filter") if name.startswith("params-all")
                   else ("default", name))
        types = pair_types(cfg, eq, tracks)
        sims, used, bias = [], [], []
        for p, par, r in zip(pairs, types, rec):
            if par is None:
                continue
            s, v, _ = simulate_pair(p, par)
            m = _follower_measures(p, np.asarray(s).ravel(), np.asarray(v).ravel())
            sims.append(m)
            used.append(r)
            if len(m[0]) and len(r[0]):
                bias.append(np.log(np.median(m[0]) / np.median(r[0])))
        bias = np.asarray(bias)
        boot = np.median(bias[rng.integers(0, len(bias), (2000, len(bias)))], axis=1)
        f = {}
        for i, q in enumerate(("headway", "speed")):
            a = np.concatenate([u[i] for u in used])
            b = np.concatenate([u[i] for u in sims])
            f[f"{q}.ks"] = float(ks_2samp(a, b).statistic)
            f[f"{q}.wasserstein"] = float(wasserstein_distance(a, b))
        f["bias"], f["bias_lo"], f["bias_hi"] = (float(np.median(bias)), *np.quantile(boot, [0.05, 0.95]))
        taus = [t.tau for t in types if t is not None]
        figs[name] = f
        lines.append(f"{name:<10} ({len(sims)} pairs): headway KS {f['headway.ks']:.3f} W "
                     f"{f['headway.wasserstein']:.3f} s | speed KS {f['speed.ks']:.3f} W "
                     f"{f['speed.wasserstein']:.3f} m/s | median log(sim/rec median headway) "
                     f"{f['bias']:+.3f} [{f['bias_lo']:+.3f}, {f['bias_hi']:+.3f}] | exported tau "
                     f"median {np.median(taus):.2f} s")
    head = (f"## development I-80 pairs (17:00-17:30): {len(pairs)} pairs from {len(files)} files; "
            f"recorded time headway median {np.median(np.concatenate([r[0] for r in rec])):.2f} s")
    return head + "\n" + "\n".join(lines), figs


def show(df: pd.DataFrame) -> str:
    out = []
    for (t, down), g in df.groupby(["types", "downstream"], sort=False):
        r = g.mean(numeric_only=True)
        cells = []
        for q, dn in DISTANCES:
            k = f"{q}.{dn}"
            cells.append(f"{k}: ours {r[f'per-driver|{k}']:.3f} pop {r[f'population|{k}']:.3f} "
                         f"sumo {r[f'sumo-default|{k}']:.3f} ratio {r[f'ratio|{k}']:.2f}")
        out.append(f"types {t:<10} downstream {down:<8} (own {r['own']:.0f}, drawn {r['drawn']:.0f}); "
                   f"mean ratio {np.mean([r[f'ratio|{q}.{dn}'] for q, dn in DISTANCES]):.3f}\n    "
                   + "\n    ".join(cells))
    return "\n".join(out)


#: the devsynth part (see the module doc): windows of the file's clock, s; type files
WINDOWS = ((40.0, 55.0),)
WHOLE_SEEDS = (40, 41)
#: the evaluation roads' posted limit (65 mph), given to the synthetic studies
DS_LIMIT = 29.06
DS_TYPES = {"posterior": ["--unidentified", "posterior", "--equilibrium", "filter"],
            "population": ["--unidentified", "population", "--equilibrium", "filter"],
            "recorded-max": ["--unidentified", "recorded-max", "--equilibrium", "filter"],
            "tau": ["--unidentified", "posterior", "--equilibrium", "tau"],
            "truth": []}
BOUNDARIES = ("open", "recorded")


def _distances(res: dict, model: str) -> dict[str, float]:
    out = {}
    for q, dn in DISTANCES:
        v = res["models"][model][q][dn]
        out[f"{q}.{dn}"] = np.nan if v is None else v["mean"]
    return out


def devsynth_scene(path: Path, truth_csv: Path, seed: int, kind: str, window, folder: Path) -> list[dict]:
    """Every (type file, boundary) row of one devsynth scene (see the module doc)."""
    from sumo_pf.evaluation.validation import validate

    sc = folder / "sc"
    cli(["convert", str(path), "--out", str(sc)]
        + ([] if window is None else ["--time-range", f"{window[0]:g}:{window[1]:g}"]))
    cli(["estimate", "--scenario", str(sc), "--out", str(folder / "drivers.csv"), "--seed", str(seed)])
    truth_table(pd.read_csv(truth_csv, comment="#"), folder / "truth_drivers.csv")
    types = {}
    for name, extra in DS_TYPES.items():
        types[name] = folder / f"{name}.types.xml"
        table = "truth_drivers.csv" if name == "truth" else "drivers.csv"
        cli(["export-vtypes", str(folder / table), "--scenario", str(sc), "--speed", "relative",
             "--speed-limit", str(DS_LIMIT), "--out", str(types[name]), *extra])
    rows = []
    scene = f"s{seed}" + ("" if window is None else f"@{window[0]:g}-{window[1]:g}")
    for down in BOUNDARIES:
        base = validate(sc, types["posterior"], folder / f"v-base-{down}", seed=0, repeats=1,
                        downstream=down, models=("population", "sumo-default"), lane_speed=DS_LIMIT)
        ref = {m: _distances(base, m) for m in ("population", "sumo-default")}
        for name, tf in types.items():
            res = validate(sc, tf, folder / f"v-{name}-{down}", seed=0, repeats=1, downstream=down,
                           models=("per-driver",), lane_speed=DS_LIMIT)
            row = {"scene": scene, "kind": kind, "types": name, "downstream": down,
                   "own": res["info"]["with_own_type"], "drawn": res["info"]["from_distribution"]}
            ours = _distances(res, "per-driver")
            for k in ours:
                row[f"per-driver|{k}"] = ours[k]
                for m in ref:
                    row[f"{m}|{k}"] = ref[m][k]
                row[f"ratio|{k}"] = ours[k] / ref["sumo-default"][k]
            rows.append(row)
    return rows


def run_devsynth() -> int:
    """The ``--devsynth`` part of the module doc: its tables and the rules' choices."""
    from machine import describe  # tools/machine.py

    import make_devsynth
    from sumo_pf.data.split import DEVSYNTH_SEEDS

    print("# what drives validate's speed distance, on devsynth (tools/validate_dev.py --devsynth)")
    print(f"# {describe()} (a loaded shared machine)")
    print(f"# devsynth seeds {list(DEVSYNTH_SEEDS)} (tools/make_devsynth.py); whole 150 s scenes and "
          f"windows {[f'{a:g}:{b:g}' for a, b in WINDOWS]} s; type files {list(DS_TYPES)}; "
          f"boundaries {list(BOUNDARIES)}")
    rows = []
    with tempfile.TemporaryDirectory(prefix="validate-devsynth-") as tmp:
        tmp = Path(tmp)
        with contextlib.redirect_stdout(io.StringIO()):
            make_devsynth.main(["--out", str(tmp / "ds")])
        for seed in DEVSYNTH_SEEDS:
            rec = tmp / "ds" / f"devsynth-s{seed:02d}.txt"
            truth = tmp / "ds" / "truth" / f"devsynth-s{seed:02d}.csv"
            for kind, window in (*(("window", w) for w in WINDOWS),
                                 *((("whole", None),) if seed in WHOLE_SEEDS else ())):
                folder = tmp / f"s{seed}-{kind}-{0 if window is None else int(window[0])}"
                folder.mkdir()
                r = devsynth_scene(rec, truth, seed, kind, window, folder)
                rows += r
                d = pd.DataFrame(r)
                print(f"{r[0]['scene']:<12} " + "; ".join(
                    f"{t}/{b}: speed KS {g['per-driver|speed.ks'].iloc[0]:.3f} ratio "
                    f"{g['ratio|speed.ks'].iloc[0]:.2f}"
                    for (t, b), g in d.groupby(["types", "downstream"], sort=False)), flush=True)
    df = pd.DataFrame(rows)
    cols = [f"{q}.{dn}" for q, dn in DISTANCES]
    print("\n## per kind of scene (mean over its scenes): per-driver distance (ratio to sumo-default)")
    for kind, g in df.groupby("kind", sort=False):
        print(f"\n### {kind} scenes ({g['scene'].nunique()}: {', '.join(g['scene'].unique())})")
        print("| types | downstream | own/drawn | " + " | ".join(cols) + " | mean ratio [min, max over scenes] |")
        print("|---|---|---|" + "---|" * len(cols) + "---|")
        for down in BOUNDARIES:
            ref = g[g["downstream"] == down].mean(numeric_only=True)
            for m in ("sumo-default", "population"):
                print(f"| ({m}) | {down} | | " + " | ".join(f"{ref[f'{m}|{c}']:.3f}" for c in cols) + " | |")
            for t in DS_TYPES:
                gt = g[(g["types"] == t) & (g["downstream"] == down)]
                r = gt.mean(numeric_only=True)
                per_scene = gt[[f"ratio|{c}" for c in cols]].mean(axis=1)
                print(f"| {t} | {down} | {r['own']:.0f}/{r['drawn']:.0f} | " + " | ".join(
                    f"{r[f'per-driver|{c}']:.3f} ({r[f'ratio|{c}']:.2f})" for c in cols)
                      + f" | {np.mean([r[f'ratio|{c}'] for c in cols]):.3f} "
                        f"[{per_scene.min():.2f}, {per_scene.max():.2f}] |")
    kinds = df.groupby(["kind", "types", "downstream"]).mean(numeric_only=True)
    pooled = kinds.groupby(["types", "downstream"]).mean()
    truth_ks = pooled.loc["truth"][["per-driver|speed.ks", "per-driver|headway.ks"]].mean(axis=1)
    print("\nrule 1: truth types, pooled mean of speed KS and headway KS: "
          + ", ".join(f"{b} {truth_ks[b]:.3f}" for b in BOUNDARIES))
    down = min(BOUNDARIES, key=lambda b: truth_ks[b])
    ratio = pooled[[f"ratio|{c}" for c in cols]].mean(axis=1)
    est = [t for t in DS_TYPES if t != "truth"]
    print(f"rule 2 (downstream {down}): pooled mean goal ratio "
          + ", ".join(f"{t} {ratio[(t, down)]:.3f}" for t in est)
          + f" (truth {ratio[('truth', down)]:.3f})")
    best = min(est, key=lambda t: ratio[(t, down)])
    types = best if ratio[(best, down)] < ratio[("posterior", down)] - 0.05 else "posterior"
    print(f"\nchoice (the docstring's rules): --downstream {down}; types {types} "
          f"({' '.join(DS_TYPES[types])})")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--devsynth", action="store_true",
                    help="the devsynth part (tools/validate_devsynth.txt) instead of the pairs and synth part")
    if ap.parse_args().devsynth:
        return run_devsynth()
    from machine import describe  # tools/machine.py

    print("# sumo-pf validate on synthetic development scenes (tools/validate_dev.py)")
    print(f"# {describe()} (a loaded shared machine)")
    print(f"# scene: sumo-pf synth {' '.join(SCENE)} --seed S; seeds {list(SEEDS)}")
    pairs_text, pf = run_pairs()
    print(pairs_text)
    sys.stdout.flush()
    rows = []
    for seed in SEEDS:
        with tempfile.TemporaryDirectory(prefix="validate-dev-") as tmp:
            r = run_scene(seed, Path(tmp))
        rows += r
        print(f"\n## seed {seed}\n{show(pd.DataFrame(r))}")
    df = pd.DataFrame(rows)
    print(f"\n## mean over seeds {list(SEEDS)}\n{show(df)}")
    ratio_cols = [f"ratio|{q}.{dn}" for q, dn in DISTANCES]
    m = df.groupby(["types", "downstream"])[ratio_cols].mean().mean(axis=1)
    ks = df[df["types"] == "truth"].groupby("downstream")[
        ["per-driver|speed.ks", "per-driver|headway.ks"]].mean().mean(axis=1)
    print(f"\ntruth types, mean of speed and headway KS per downstream boundary:\n"
          f"{ks.to_string(float_format=lambda x: f'{x:.3f}')}")
    down = "recorded" if ks["recorded"] <= ks["open"] else "open"
    unid = "posterior" if m[("posterior", down)] < m[("population", down)] - 0.05 else "population"
    print(f"\nmean goal ratio per (types, downstream):\n{m.to_string(float_format=lambda x: f'{x:.3f}')}")
    base = pf["filter"]
    ok = [e for e in ("tau", "tau-dmin")
          if pf[e]["headway.ks"] < base["headway.ks"]
          and pf[e]["headway.wasserstein"] < base["headway.wasserstein"]
          and m[(f"post+{e}", "open")] <= m[("posterior", "open")] + 0.05]
    eq = min(ok, key=lambda e: pf[e]["headway.wasserstein"]) if ok else "filter"
    allp = (pf["params-all"]["headway.ks"] < base["headway.ks"]
            and pf["params-all"]["headway.wasserstein"] < base["headway.wasserstein"]
            and m[("post+params-all", "open")] <= m[("posterior", "open")] + 0.05)
    print(f"\nchoice (the docstring's rules): --downstream {down}; --unidentified {unid}; "
          f"--equilibrium {eq}; the types' estimate: "
          f"{'sumo-pf estimate --params all' if allp else 'the shipped default'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
