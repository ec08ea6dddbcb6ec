"""Choose idm-pf's prediction settings (driver memory, rho, a v_des cap, sigma's prior) on
BOTH development sets, re-runnably; the steady |dv| bin is the one under attack.

Why both: the development pairs (``tools/tune_memory.py``: real I-80 17:00-17:30 drivers
behind their recorded leaders, reconstructed smooth trajectories) prefer driver memory
(ar1), the synthetic whole scenes (``tools/tune_scene.py``, devsynth: view ends, many
vehicles, video-like correlated position noise) prefer iid. One rule over both decides.

Variants (:data:`VARIANTS`, declared before the run; each is a label that ``sumo-pf bench``
reads, so the pairs and the scenes run the same controller, ``ParticleFilterIDM``):
the shipped default (iid), ar1, ar1 with rho halved, iid with v_des capped at the
history's highest speed + 2 m/s, iid with sigma's prior ending at 1 m/s^2.

1. Pairs: the windows of ``tools/tune_memory.py`` (t0 every 2 s, 3 s history, 5 s closed-
   loop horizon behind the recorded leader); filter seeds 0, 1, 2; estimates cached per
   (filter configuration, seed) in ``--cache``. Pooled position RMSE per |dv| bin; 90 %
   percentile bootstrap over PAIRS (2,000 resamples) of the paired difference to the default.
2. devsynth: ``tools/tune_scene.py``'s bench runs (bench seeds 0, 1, 2; 6 scenarios x 8
   targets; others replayed), the same variants; bootstrap over scenarios.
3. Diagnosis only (no part of the rule): the pairs again with devsynth's measurement noise
   added to follower and leader (``tools/make_devsynth.py``'s NOISE_S: white 0.10 m plus
   AR(1) 0.40 m with a 2 s time constant; speeds carry its derivative), filter seed 0,
   noise generator seed ``default_rng([0, 10])``: is the disagreement the noise model's?

Stage 2 (:data:`STAGE2`), added after stage 1's pair table and part 3 had been read, with
the same seeds, windows and rule: driver memory gated by the i.i.d. sigma (its own devsynth
bench runs beside the default).

Rule (declared before the first run): a variant replaces the default only if (a) on the
pairs its overall paired difference to the default has a 90 % interval wholly below 0,
(b) on the pairs no |dv| bin's difference has its interval wholly above 0, and (c) on
devsynth its overall difference's interval is not wholly above 0. Among several, the one
with the lowest pooled pair RMSE. Otherwise the default stays.

  OMP_NUM_THREADS=1 python tools/tune_prediction.py --pairs ../shared/data/cf_pairs/i80_teryzh \\
      --devsynth /tmp/pred-devsynth --runs /tmp/pred-runs --cache /tmp/pred-cache \\
      --out tools/tune_prediction.txt --force
(``python tools/make_devsynth.py --out /tmp/pred-devsynth`` makes the scenes.)
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import hashlib
import pickle
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from sumo_pf.atomic import write_text  # noqa: E402

SEEDS = (0, 1, 2)
STRIDE_S = 2.0
BASE = "lateral=none,view_end=unknown"
#: name -> bench label (the default first: what every difference is taken against)
VARIANTS: dict[str, str] = {
    "default (iid)": f"idm-pf[noise=iid,{BASE}]",
    "ar1": f"idm-pf[noise=ar1,{BASE}]",
    "ar1, rho x0.5": f"idm-pf[noise=ar1,{BASE},rho_scale=0.5]",
    "iid, v_des <= v_max + 2": f"idm-pf[noise=iid,{BASE},v_des_cap=2]",
    "iid, sigma <= 1": f"idm-pf[noise=iid,{BASE},sigma_max=1]",
}
DEFAULT = "default (iid)"
#: stage 2, added after stage 1's pair table had been read (same seeds, windows, rule):
#: memory only where the i.i.d. estimate's sigma is at most 1.5 m/s^2 (both estimates per
#: target). Why: part 3's diagnosis showed memory losing only where positions carry video-
#: like noise, which inflates the i.i.d. sigma (median 0.66 on the pairs, 2.0 with the
#: noise); the gate 1.5 was read off a seed-0 sweep (0.8-2.0) on the pairs with and
#: without the noise, BEFORE any devsynth run of it
STAGE2: dict[str, str] = {"ar1 gated (iid sigma <= 1.5)": f"idm-pf[noise=ar1,{BASE},memory_gate=1.5]"}
BINS = ("steady", "accelerating", "braking", "all")


def make_controller(label: str):
    """The bench's controller of ``label`` (parse_variant + make: one code path)."""
    from sumo_pf.evaluation.benchmark import parse_variant
    from sumo_pf.evaluation.controllers import make

    name, options = parse_variant(label)
    return make(name, **options)


def estimates(w: dict, ctrl, seed: int, cache: Path, tag: str = ""):
    """The filter's estimate of every window with ``ctrl``'s configuration, cached on disk
    per (configuration, seed)."""
    from sumo_pf.estimation.pf.estimate import estimate_observations
    from sumo_pf.estimation.pf.observations import from_arrays

    key = f"{tag}{hashlib.sha1(repr(ctrl.config).encode()).hexdigest()[:16]}-s{seed}.pkl"
    path = cache / key
    if path.exists():
        got = pickle.loads(path.read_bytes())
        if got[0] == repr(ctrl.config):
            return got[1]
    h = int(w["h"])
    sl = slice(0, h + 1)
    obs = from_arrays(w["s"][:, sl], w["v"][:, sl], float(w["dt"]), lead_s=w["ls"][:, sl],
                      lead_v=w["lv"][:, sl], lead_length=w["ll"][:, sl])
    est = estimate_observations(obs, config=ctrl.config, seed=seed)
    est.particles = est.history = None
    cache.mkdir(parents=True, exist_ok=True)
    path.write_bytes(pickle.dumps((repr(ctrl.config), est)))
    return est


def pair_errors(w: dict, label: str, seed: int, cache: Path, tag: str = "") -> np.ndarray:
    """(W, F) closed-loop errors of variant ``label`` on the windows (tune_memory's loop)."""
    import tune_memory as TM
    from sumo_pf.evaluation.controllers import _fallback_params

    ctrl = make_controller(label)
    est = estimates(w, ctrl, seed, cache, tag)
    if ctrl.memory_gate is not None:  # the i.i.d. estimate that gates (the same seed here)
        iid = SimpleNamespace(config=ctrl.config.with_(noise="iid"))
        ctrl.gate_estimates = estimates(w, iid, seed, cache, tag)
    W, h = w["s"].shape[0], int(w["h"])
    ctrl.ids = np.arange(W, dtype=np.int64)
    ctrl.v_max = w["v"][:, : h + 1].max(axis=1)
    ctrl.hidden = None  # a pair's leader is always in view
    ctrl._draw(est, _fallback_params()[0], np.random.default_rng(0))
    return TM.closed_loop(ctrl, w, label)


def pair_table(w: dict, errs: dict[str, list[np.ndarray]], n_pairs: int) -> tuple[list[str], dict]:
    """Per variant and bin: pooled RMSE (seed-averaged squares), x const speed, the paired
    difference to the default with its 90 % interval over pairs."""
    import tune_memory as TM

    lines = ["| variant | bin | windows | pooled RMSE 5 s horizon (m) | x const speed | "
             "- default (m) [90 %] |", "|---|---|---|---|---|---|"]
    verdict: dict[str, dict[str, tuple[float, float, float]]] = {}
    for b, bn in enumerate(BINS):
        sel = np.ones(len(w["bin"]), bool) if bn == "all" else w["bin"] == b
        sq, n = {}, None
        for m, runs in errs.items():
            parts = [TM.pooled(e, w["pair"], sel, n_pairs) for e in runs]
            sq[m] = np.mean([p[0] for p in parts], axis=0)
            n = parts[0][1]
        bs = TM.bootstrap(sq, n)
        point = {m: float(np.sqrt(sq[m].sum() / n.sum())) for m in sq}
        for m in errs:
            if m == "const-speed":
                continue
            lo, hi = TM.interval(bs[m] - bs[DEFAULT])
            d = point[m] - point[DEFAULT]
            verdict.setdefault(m, {})[bn] = (d, lo, hi)
            lines.append(f"| {m} | {bn} | {int(sel.sum())} | {point[m]:.3f} | "
                         f"{point[m] / point['const-speed']:.3f} | {d:+.3f} [{lo:+.3f}, {hi:+.3f}] |")
    return lines, verdict


def noisy_windows(w: dict) -> dict:
    """The windows with devsynth's measurement noise on follower and leader (module doc)."""
    from make_devsynth import NOISE_S, _ar1

    out = dict(w)
    dt = float(w["dt"])
    W, T = w["s"].shape
    rng = np.random.default_rng([0, 10])
    for ks, kv in (("s", "v"), ("ls", "lv")):
        s, v = w[ks].copy(), w[kv].copy()
        for i in range(W):
            es = _ar1(rng, T, NOISE_S[1], NOISE_S[2], dt)
            s[i] += es + NOISE_S[0] * rng.standard_normal(T)
            v[i] = np.maximum(0.0, v[i] + np.gradient(es, dt))
        out[ks], out[kv] = s, v
    out["lb"] = out["ls"] - out["ll"]
    return out


def scene_table(devsynth: Path, runs: Path, seeds, variants: dict[str, str], tag: str
                ) -> tuple[list[str], dict]:
    """devsynth (tools/tune_scene.py's runs and table) for ``variants`` (the default first)."""
    import tune_scene as TS

    folders = TS.run(devsynth, runs, seeds=seeds, models=[*variants.values(), TS.REFERENCE],
                     tag=tag)
    t = TS.load(folders)
    names = {v: k for k, v in variants.items()}
    tab = TS.table(t, default=VARIANTS[DEFAULT])
    tab["model"] = tab["model"].map(lambda m: names.get(m, m))
    verdict = {r["model"]: (r["diff"], r["diff_lo"], r["diff_hi"])
               for _, r in tab[tab["bin"] == "all"].iterrows()}
    n = (len(t["cluster"].unique()), t.drop_duplicates(["cluster", "vehicle_id"]).shape[0])
    return [f"{n[0]} scenarios, {n[1]} targets", "", TS.markdown(tab)], verdict


def choose(pairs: dict, scenes: dict) -> tuple[str, list[str]]:
    """The rule of the module doc -> (chosen variant, one line per candidate)."""
    ok, why = [], []
    for m in scenes:
        if m == DEFAULT or m not in pairs:
            continue
        a = pairs[m]["all"][2] < 0.0
        worse = [b for b in BINS[:-1] if b in pairs[m] and pairs[m][b][1] > 0.0]
        c = scenes[m][1] <= 0.0
        if a and not worse and c:
            ok.append(m)
        d, lo, hi = pairs[m]["all"]
        sd, slo, shi = scenes[m]
        why.append(f"{m}: pairs {d:+.3f} [{lo:+.3f}, {hi:+.3f}]{' (a)' if a else ' (not a)'}; "
                   f"bins worse beyond the interval: {', '.join(worse) or 'none'}; devsynth "
                   f"{sd:+.3f} [{slo:+.3f}, {shi:+.3f}]{' (c)' if c else ' (not c: worse)'}")
    if not ok:
        return DEFAULT, why
    return min(ok, key=lambda m: pairs[m]["all"][0]), why


def main() -> int:
    import tune_memory as TM
    from machine import describe
    from tune_config import checked_inputs

    from sumo_pf.models.controllers import ConstSpeed

    p = argparse.ArgumentParser(prog="tune_prediction.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--pairs", required=True)
    p.add_argument("--devsynth", type=Path, required=True, help="tools/make_devsynth.py's folder")
    p.add_argument("--runs", type=Path, required=True, help="bench runs (kept, re-used)")
    p.add_argument("--cache", type=Path, required=True, help="pair estimates (kept, re-used)")
    p.add_argument("--seeds", default=",".join(map(str, SEEDS)))
    p.add_argument("--out", default="tools/tune_prediction.txt")
    p.add_argument("--force", action="store_true")
    args = p.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    pairs, files = checked_inputs("tune_prediction", args)
    t_wall = time.perf_counter()
    w = TM.windows(pairs, STRIDE_S)
    errs = {"const-speed": [TM.closed_loop(ConstSpeed(), w)] * len(seeds)}
    for m, label in {**VARIANTS, **STAGE2}.items():
        errs[m] = [pair_errors(w, label, s, args.cache) for s in seeds]
        print(f"pairs: {m} done ({time.perf_counter() - t_wall:.0f} s)", file=sys.stderr, flush=True)
    ptab, pver = pair_table(w, errs, len(pairs))
    first = TM.first_command_lines(w)
    TM.FIRST.clear()
    wn = noisy_windows(w)
    nerrs = {"const-speed": [TM.closed_loop(ConstSpeed(), wn)]}
    noisy = {**VARIANTS, **STAGE2}
    for m in (DEFAULT, "ar1", "ar1, rho x0.5", *STAGE2):
        nerrs[m] = [pair_errors(wn, noisy[m], seeds[0], args.cache, tag="noisy-")]
    ntab, _ = pair_table(wn, nerrs, len(pairs))
    print(f"pairs with noise done ({time.perf_counter() - t_wall:.0f} s)", file=sys.stderr, flush=True)
    stab, sver = scene_table(args.devsynth, args.runs, seeds, VARIANTS, "-pred")
    stab2, sver2 = scene_table(args.devsynth, args.runs, seeds,
                               {DEFAULT: VARIANTS[DEFAULT], **STAGE2}, "-pred2")
    chosen, why = choose(pver, {**sver, **{m: v for m, v in sver2.items() if m in STAGE2}})
    text = [
        "# idm-pf's prediction settings on the development pairs and devsynth", "",
        "Generated by:",
        "  OMP_NUM_THREADS=1 python tools/tune_prediction.py --pairs ../shared/data/cf_pairs/i80_teryzh "
        f"--devsynth {args.devsynth} --runs {args.runs} --cache {args.cache} --seeds {args.seeds} "
        f"--out {args.out} --force",
        f"CPU: {describe()}; wall {time.perf_counter() - t_wall:.0f} s (a shared, loaded machine; "
        "cached estimates and bench runs are re-used)", "",
        "Variants (bench labels):", *[f"- {m}: `{lab}`" for m, lab in VARIANTS.items()],
        *[f"- stage 2: {m}: `{lab}`" for m, lab in STAGE2.items()], "",
        f"## 1. Development pairs: {w['s'].shape[0]} windows of {len(pairs)} pairs, filter seeds "
        f"{args.seeds}; 90 % bootstrap over pairs", "", *ptab, "",
        "First commanded acceleration against the driver's last second (correlation):", "", *first, "",
        "## 2. devsynth (bench seeds " + args.seeds + ", others replayed); 90 % bootstrap over scenarios",
        "", *stab, "",
        "Stage 2 (module doc: added after stage 1's pair table), its own bench runs:", "", *stab2, "",
        "## 3. Diagnosis: the pairs with devsynth's measurement noise (filter seed "
        f"{seeds[0]}; not part of the rule)", "", *ntab, "",
        "## Rule (module doc) and outcome", "", *[f"- {x}" for x in why], "",
        f"Chosen: {chosen}" + (" (the default stays)" if chosen == DEFAULT
                               else f" = `{({**VARIANTS, **STAGE2})[chosen]}`"),
        "", "Inputs (development pair files, tests/test_split.py checks them):",
        *[f"- {Path(f).name}" for f in files], "",
        "Scenes (development: devsynth, tools/make_devsynth.py, seeds 40-43):",
        *[f"- {f.name}" for f in sorted(args.devsynth.glob("devsynth-s*.txt"))]]
    write_text(args.out, "\n".join(text) + "\n")
    print("\n".join(text))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
