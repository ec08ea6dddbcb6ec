"""Choose how idm-pf draws its K posterior samples, and whether the mean of the K is the
headline point prediction, on DEVELOPMENT data only, re-runnably.

Protocol (tools/tune_memory.py's, with K samples): every development pair file the I-80
manifest lists (17:00-17:30, :mod:`sumo_pf.data.split`; no evaluation file is read) is
cut into windows with t0 every ``--stride`` s; the prediction model's filter (the
recommended configuration with driver memory, ``noise="ar1"``) estimates the follower on
the 3 s up to t0 (all windows in one call), and the follower is then driven for 5 s from
its recorded state at t0 behind the recorded leader by the closed-loop controller itself:
:class:`sumo_pf.evaluation.controllers.ParticleFilterIDM` with ``sample=True``, one
:meth:`redraw` per sample (stream ``default_rng([seed, 3, k])``, as the benchmark's
samples k >= 1), ballistic steps as in SUMO. The posterior-mean run (``sample=False``,
the single run the benchmark's idm-pf row reports) and constant speed start from the same
state.

Sampler variants (the options of ``ParticleFilterIDM``):

* ``sample_sigma``: the drawn particle's own noise std (``particle``) or the driver's
  posterior mean (``mean``, the sampler before this tool);
* ``noise_clip``: ``sumo`` = SUMO's clamps on the noisy acceleration (the filter's model:
  the noise is cut at a_max = 1 m/s^2 on one side only), ``physical`` = SUMO's clamps on
  the IDM, the noise added after them with the physical limits only;
* ``sample_start``: the deviation at t0 drawn from the particle's Kalman law (``draw``)
  or its mean (``mean``);
* ``parameters only`` (diagnostic, not an option): the drawn particle and its t0
  deviation decaying with its rho, no noise over the horizon.

Second part, synthetic drivers of the AR(1) law (:func:`sumo_pf.estimation.pf.model.
simulate_ar1`; generator seed ``--synthetic-seed``, a declared development seed) behind
the recorded development leaders of the same windows: observed with 0.05 m position noise
(speeds from the noisy positions), predicted from the TRUE state at t0 and scored against
the TRUE trajectory. Here the model is right, so a calibrated sampler covers ~90 % (up to
the generator's spread of parameters not being the filter's prior).

Scores per horizon 1..5 s: coverage of the recorded s by the K samples' rank interval
(exactly 90 % under exchangeability for K = 19) with its 90 % Wilson interval, the
samples' sd, the mean of K's RMSE; at 5 s the mean of K's and the single run's pooled
RMSE divided by constant speed's, with 90 % percentile bootstrap intervals over PAIRS
(2,000 resamples, seed 0; a pair's windows share their driver).

Rules (declared before the run):

1. Sampler: the variant (``parameters only`` excluded) with the smallest worst-horizon
   |coverage - 0.90| on the development pairs (mean over filter seeds); where two are
   within 0.01 of each other, the one with the lower mean-of-K 5 s RMSE.
2. Headline: the mean of K (with rule 1's sampler) becomes idm-pf's point prediction if
   its pooled 5 s RMSE minus the single run's has a 90 % bootstrap interval wholly below
   0 (mean over seeds); otherwise the single run stays the headline.

  OMP_NUM_THREADS=1 python tools/tune_samples.py --pairs ../shared/data/cf_pairs/i80_teryzh \\
      --seeds 0,1,2 --out tools/tune_samples.txt --force
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import describe  # noqa: E402
from tune_config import development_pairs  # noqa: E402
from tune_memory import windows  # noqa: E402

from sumo_pf.atomic import atomic_file  # noqa: E402
from sumo_pf.data import split  # noqa: E402
from sumo_pf.errors import InputError  # noqa: E402
from sumo_pf.evaluation import samples as S  # noqa: E402
from sumo_pf.models import idm  # noqa: E402

K = 19
SECONDS = (1, 2, 3, 4, 5)
#: variant label -> ParticleFilterIDM options (None: the diagnostic 'parameters only')
def _v(sigma: str, clip: str, start: str, scale: float = 1.0) -> dict[str, Any]:
    return {"sample_sigma": sigma, "noise_clip": clip, "sample_start": start, "noise_scale": scale}


VARIANTS: dict[str, dict[str, Any] | None] = {
    "mean sigma, sumo clip, drawn e0 (before)": _v("mean", "sumo", "draw"),
    "particle sigma, sumo clip, drawn e0": _v("particle", "sumo", "draw"),
    "particle sigma, sumo clip, mean e0": _v("particle", "sumo", "mean"),
    "particle sigma, physical clip, drawn e0": _v("particle", "physical", "draw"),
    "particle sigma, physical clip, mean e0": _v("particle", "physical", "mean"),
    "particle sigma x0.7, sumo clip, drawn e0": _v("particle", "sumo", "draw", 0.7),
    "particle sigma x0.7, physical clip, drawn e0": _v("particle", "physical", "draw", 0.7),
    "particle sigma x0.5, sumo clip, drawn e0": _v("particle", "sumo", "draw", 0.5),
    "particle sigma x0.5, physical clip, drawn e0": _v("particle", "physical", "draw", 0.5),
    "parameters only (diagnostic)": None,
}
TOL = 0.01  # rule 1's tie


def drive(ctrl: Any, w: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(W, F + 1) positions and (W,) smallest gap to the leader of the controller's
    follower from the recorded state
    at t0 behind the recorded leader (the closed loop's ControlInput, SUMO's ballistic step,
    the leader's frame k seen during step k -> k + 1)."""
    from sumo_pf.models.controllers import ControlInput

    h, f, dt = int(w["h"]), int(w["f"]), float(w["dt"])
    W = w["s"].shape[0]
    s, v = w["s"][:, h].copy(), w["v"][:, h].copy()
    xs, gmin = [s], np.full(W, np.inf)
    a_prev, zeros = np.zeros(W), np.zeros(W)
    for k in range(f):
        inp = ControlInput(ids=np.arange(W, dtype=np.int64), v=v, gap=w["lb"][:, h + k] - s,
                           v_lead=w["lv"][:, h + k], a=a_prev, s=s, d=zeros,
                           lane=zeros.astype(np.int64), length=zeros + 5.0, dt=dt, step=k)
        a = np.asarray(ctrl.accelerations(inp), dtype=float)
        s, v = idm.step(s, v, a, dt)
        a_prev = a
        xs.append(s)
        gmin = np.minimum(gmin, w["lb"][:, h + k + 1] - s)
    return np.stack(xs, axis=1), gmin


def estimate(w: dict[str, np.ndarray], seed: int, obs_key: str = "s") -> Any:
    """The prediction model's estimate of every window's follower on its history."""
    from sumo_pf.estimation.config import PREDICTION_NOISE, default_config
    from sumo_pf.estimation.pf.estimate import estimate_observations
    from sumo_pf.estimation.pf.observations import from_arrays

    h = int(w["h"])
    sl = slice(0, h + 1)
    s_obs = w.get(f"{obs_key}_obs", w["s"])
    v_obs = w.get("v_obs", w["v"])
    obs = from_arrays(s_obs[:, sl], v_obs[:, sl], float(w["dt"]), lead_s=w["ls"][:, sl],
                      lead_v=w["lv"][:, sl], lead_length=w["ll"][:, sl])
    est = estimate_observations(obs, config=default_config(noise=PREDICTION_NOISE), seed=seed)
    if not np.array_equal(est.vehicle_ids, np.arange(len(w["s"]))):
        raise RuntimeError("the estimate's vehicle ids are not the windows' order")
    return est


def predictions(w: dict[str, np.ndarray], est: Any, seed: int) -> dict[str, np.ndarray]:
    """Per variant: (K, W, F + 1) positions and under ``label + ' gap'`` (K, W) the
    smallest gaps; 'single' (1, W, F + 1): the posterior-mean run; 'const-speed'."""
    from sumo_pf.evaluation.controllers import ParticleFilterIDM, _fallback_params
    from sumo_pf.models.controllers import ConstSpeed

    ids = est.vehicle_ids
    fallback = _fallback_params()[0]
    out: dict[str, np.ndarray] = {}
    cs = ConstSpeed()
    cs.ids = ids
    out["const-speed"] = drive(cs, w)[0][None]
    single = ParticleFilterIDM(sample=False, lateral="none")
    single.ids = ids
    single._draw(est, fallback, np.random.default_rng([seed, 1]))
    out["single"] = drive(single, w)[0][None]
    for label, opts in VARIANTS.items():
        base = ParticleFilterIDM(sample=True, lateral="none", **(opts or {}))
        base.ids, base.estimates = ids, est
        runs, gaps = [], []
        for k in range(1, K + 1):
            c = base.redraw(S.sample_rng(seed, k))
            if opts is None:
                c.sigma = None  # the drawn particle and t0 deviation only
            x, g = drive(c, w)
            runs.append(x)
            gaps.append(g)
        out[label] = np.stack(runs)
        out[label + " gap"] = np.stack(gaps)
    return out


def scores(w: dict[str, np.ndarray], pred: dict[str, np.ndarray], n_pairs: int) -> dict[str, Any]:
    """Per variant and horizon: coverage (k, n), sample sd, mean-of-K RMSE; per pair at
    5 s: sums of squared errors of the mean of K, the single run and constant speed."""
    h = int(w["h"])
    truth = w["s"][:, h:]
    pair = w["pair"]
    out: dict[str, Any] = {}
    sse = {}
    for name in ("const-speed", "single"):
        e = pred[name][0, :, -1] - truth[:, -1]
        sse[name] = np.bincount(pair, e * e, minlength=n_pairs)
        out[name + " bias"] = float(e.mean())
        out[name + " err5"] = e
    for label in VARIANTS:
        xs = pred[label]
        r: dict[str, Any] = {}
        for sec in SECONDS:
            j = int(round(sec / float(w["dt"])))
            c = S.covered(xs[:, :, j], truth[:, j])
            mean = xs[:, :, j].mean(axis=0)
            r[sec] = {"k": float(np.nansum(c)), "n": int(np.isfinite(c).sum()),
                      "sd": float(np.sqrt(np.mean(xs[:, :, j].var(axis=0, ddof=1)))),
                      "rmse": float(np.sqrt(np.mean((mean - truth[:, j]) ** 2))),
                      "bias": float(np.mean(mean - truth[:, j])),
                      "nll": float(np.mean(S.nll(xs[:, :, j], truth[:, j], S.SD_FLOOR_S)))}
        e = xs[:, :, -1].mean(axis=0) - truth[:, -1]
        r["sse"] = np.bincount(pair, e * e, minlength=n_pairs)
        r["err5"] = e
        e = np.median(xs[:, :, -1], axis=0) - truth[:, -1]
        r["sse_median"] = np.bincount(pair, e * e, minlength=n_pairs)
        r["collide"] = float(np.mean(pred[label + " gap"] < 0.0))
        out[label] = r
    out["sse"] = sse
    out["count"] = np.bincount(pair, minlength=n_pairs).astype(float)
    return out


def bootstrap(num: np.ndarray, count: np.ndarray, n_boot: int = 2000, seed: int = 0) -> np.ndarray:
    """(n_boot, ...) pooled RMSE over pair resamples of per-pair sums ``num`` (..., n_pairs)."""
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, count.size, size=(n_boot, count.size))
    return np.sqrt(num[..., idx].sum(-1).T / count[idx].sum(-1)).T if num.ndim > 1 else \
        np.sqrt(num[idx].sum(-1) / count[idx].sum(-1))


def interval(x: np.ndarray) -> tuple[float, float]:
    return float(np.percentile(x, 5)), float(np.percentile(x, 95))


def coverage_table(per_seed: list[dict[str, Any]], title: str) -> tuple[list[str], dict[str, dict]]:
    """Markdown rows per variant (coverage at 1..5 s pooled over seeds with Wilson, the
    worst |coverage - 0.9| of the seed-averaged coverages, sd and mean-of-K RMSE at 5 s)."""
    lines = [f"## {title}", "",
             "| sampler | " + " | ".join(f"coverage s {t} s [90 % Wilson]" for t in SECONDS)
             + " | worst abs(cov - 0.90) | sample sd 5 s (m) | NLL s 5 s | mean of K: RMSE 5 s (m) "
             "| mean of K: bias 5 s (m) | samples with a gap < 0 |",
             "|---|" + "---|" * (len(SECONDS) + 6)]
    summary: dict[str, dict] = {}
    for label in VARIANTS:
        cells, covs = [], []
        for t in SECONDS:
            k = sum(s[label][t]["k"] for s in per_seed)
            n = sum(s[label][t]["n"] for s in per_seed)
            lo, hi = S.wilson(k, n)
            cells.append(f"{k / n:.3f} [{lo:.3f}, {hi:.3f}]")
            covs.append(float(np.mean([s[label][t]["k"] / s[label][t]["n"] for s in per_seed])))
        worst = max(abs(c - 0.90) for c in covs)
        sd = float(np.mean([s[label][5]["sd"] for s in per_seed]))
        rmse = float(np.mean([s[label][5]["rmse"] for s in per_seed]))
        bias = float(np.mean([s[label][5]["bias"] for s in per_seed]))
        nll = float(np.mean([s[label][5]["nll"] for s in per_seed]))
        coll = float(np.mean([s[label]["collide"] for s in per_seed]))
        summary[label] = {"worst": worst, "rmse": rmse, "covs": covs}
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {worst:.3f} | {sd:.2f} | {nll:.2f} | "
                     f"{rmse:.3f} | {bias:+.3f} | {coll:.4f} |")
    bias = {n: float(np.mean([s[n + " bias"] for s in per_seed])) for n in ("single", "const-speed")}
    lines += ["", f"Bias at 5 s (predicted - recorded s, mean over windows): single run "
              f"{bias['single']:+.3f} m, constant speed {bias['const-speed']:+.3f} m."]
    return lines + [""], summary


#: speed at t0 (m/s): the bins of the bias table (I-80's development minutes are mostly
#: congested; a faster road has more windows in the upper bins)
SPEED_BINS: tuple[tuple[float, float], ...] = ((0.0, 5.0), (5.0, 10.0), (10.0, np.inf))


def bias_table(w: dict[str, np.ndarray], per_seed: list[dict[str, Any]], labels: list[str]) -> list[str]:
    """Mean error at 5 s (predicted - recorded s) and RMSE by the speed at t0: where the
    one-sided clip's bias grows."""
    v0 = w["v"][:, int(w["h"])]
    head = " | ".join(f"{lo:g}-{hi:g} m/s: bias / RMSE (m)" if np.isfinite(hi) else f">= {lo:g} m/s: bias / RMSE (m)"
                      for lo, hi in SPEED_BINS)
    lines = [f"| prediction at 5 s | {head} |", "|---|" + "---|" * len(SPEED_BINS)]
    counts = [int(((v0 >= lo) & (v0 < hi)).sum()) for lo, hi in SPEED_BINS]
    for label in labels:
        cells = []
        for lo, hi in SPEED_BINS:
            sel = (v0 >= lo) & (v0 < hi)
            errs = [(s[label]["err5"] if label in s else s[label + " err5"])[sel] for s in per_seed]
            cells.append(f"{np.mean([e.mean() for e in errs]):+.2f} / "
                         f"{np.mean([np.sqrt(np.mean(e * e)) for e in errs]):.2f}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines + ["", "Windows per bin: " + ", ".join(str(c) for c in counts), ""]


def choose_sampler(summary: dict[str, dict]) -> str:
    """Rule 1 (module doc)."""
    cands = {k: v for k, v in summary.items() if VARIANTS[k] is not None}
    best = min(v["worst"] for v in cands.values())
    near = [k for k, v in cands.items() if v["worst"] <= best + TOL]
    return min(near, key=lambda k: cands[k]["rmse"])


def headline_table(per_seed: list[dict[str, Any]], chosen: str) -> tuple[list[str], str, str]:
    """The 5 s pooled RMSE of constant speed, the single run and the mean of K (each
    variant), x constant speed, and rule 2's difference, with bootstrap intervals."""
    count = per_seed[0]["count"]

    def boot(get: Any) -> np.ndarray:
        return np.mean([bootstrap(get(s), count) for s in per_seed], axis=0)

    def point(get: Any) -> float:
        return float(np.mean([np.sqrt(get(s).sum() / count.sum()) for s in per_seed]))

    cs_b = boot(lambda s: s["sse"]["const-speed"])
    rows = [("const-speed", lambda s: s["sse"]["const-speed"]),
            ("single run (posterior mean, the idm-pf row)", lambda s: s["sse"]["single"])]
    rows += [(f"mean of K: {label}", (lambda lab: lambda s: s[lab]["sse"])(label)) for label in VARIANTS]
    rows.append((f"median of K: {chosen}", lambda s: s[chosen]["sse_median"]))
    lines = ["| prediction | pooled RMSE 5 s (m) | per seed | x const speed [90 %] |", "|---|---|---|---|"]
    for name, get in rows:
        b = boot(get)
        lo, hi = interval(b / cs_b)
        per = ", ".join(f"{np.sqrt(get(s).sum() / count.sum()):.3f}" for s in per_seed)
        lines.append(f"| {name} | {point(get):.3f} | {per} | {point(get) / point(rows[0][1]):.3f} "
                     f"[{lo:.3f}, {hi:.3f}] |")
    d = boot(lambda s: s[chosen]["sse"]) - boot(lambda s: s["sse"]["single"])
    dp = point(lambda s: s[chosen]["sse"]) - point(lambda s: s["sse"]["single"])
    dlo, dhi = interval(d)
    lines += ["", f"Mean of K ({chosen}) - single run, pooled RMSE 5 s: {dp:+.3f} m "
              f"[{dlo:+.3f}, {dhi:+.3f}] (90 % bootstrap over pairs)", ""]
    if dhi < 0:
        return lines, "mean of K", "its difference to the single run has a 90 % interval wholly below 0"
    return lines, "single run", "the mean of K is not better than the single run beyond the 90 % interval"


def synthetic_windows(w: dict[str, np.ndarray], n: int, seed: int) -> dict[str, np.ndarray]:
    """AR(1) drivers of known parameters behind ``n`` of the windows' recorded leaders
    (module doc); generator seed ``seed``."""
    from sumo_pf.estimation.config import default_config
    from sumo_pf.estimation.pf.model import simulate_ar1

    rng = np.random.default_rng(seed)
    pick = np.sort(rng.choice(len(w["s"]), size=min(n, len(w["s"])), replace=False))
    fixed = default_config().fixed_values
    v0 = w["v"][pick, 0]
    params = idm.IDMParams(v_des=v0 + rng.uniform(2.0, 8.0, pick.size), tau=rng.uniform(0.8, 2.0, pick.size),
                           d_min=rng.uniform(1.0, 4.0, pick.size), a_max=fixed["a_max"],
                           b_pref=fixed["b_pref"])
    sigma, rho = rng.uniform(0.2, 0.8, pick.size), rng.uniform(0.0, 0.99, pick.size)
    dt = float(w["dt"])
    s, v, _ = simulate_ar1(w["lb"][pick], w["lv"][pick], w["s"][pick, 0], v0, params, sigma, rho, dt, rng)
    s_obs = s + 0.05 * rng.standard_normal(s.shape)
    out = {k: w[k][pick] for k in ("lb", "lv", "ls", "ll", "pair")}
    out.update(s=s, v=v, s_obs=s_obs, v_obs=np.maximum(np.gradient(s_obs, dt, axis=1), 0.0),
               h=w["h"], f=w["f"], dt=w["dt"], sigma_true=sigma, rho_true=rho)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(prog="tune_samples.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", required=True, help="the I-80 pair folder (its manifest.csv)")
    ap.add_argument("--seeds", default="0,1,2", help="filter / sampler seeds, comma separated")
    ap.add_argument("--stride", type=float, default=4.0, help="seconds between t0 of one pair")
    ap.add_argument("--synthetic", type=int, default=300, help="synthetic AR(1) drivers")
    ap.add_argument("--synthetic-seed", type=int, default=0, help="generator seed (development)")
    ap.add_argument("--out", default="tools/tune_samples.txt")
    ap.add_argument("--force", action="store_true")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    if args.synthetic_seed not in split.DEVELOPMENT_SYNTHETIC_SEEDS:
        print(f"tune_samples: error: --synthetic-seed {args.synthetic_seed} is not a declared "
              "development seed", file=sys.stderr)
        return 2
    if Path(args.out).exists() and not args.force:
        print(f"tune_samples: error: {args.out} exists (use --force)", file=sys.stderr)
        return 2
    try:
        pairs, files = development_pairs(args.pairs)
    except InputError as exc:
        print(f"tune_samples: error: {exc.one_line()}", file=sys.stderr)
        return 2
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    w = windows(pairs, args.stride)
    real, syn = [], []
    sw = synthetic_windows(w, args.synthetic, args.synthetic_seed)
    for seed in seeds:
        real.append(scores(w, predictions(w, estimate(w, seed), seed), len(pairs)))
        syn.append(scores(sw, predictions(sw, estimate(sw, seed), seed), len(pairs)))
        print(f"seed {seed}: {time.process_time() - t_cpu:.0f} s CPU", file=sys.stderr)
    rl, rsum = coverage_table(real, f"Development I-80 pairs 17:00-17:30: {len(w['s'])} windows of "
                                    f"{len(pairs)} pairs, K = {K}, filter seeds {args.seeds}")
    chosen = choose_sampler(rsum)
    hl, headline, why = headline_table(real, chosen)
    bl = bias_table(w, real, ["single", "const-speed", *VARIANTS])
    sl, _ = coverage_table(syn, f"Synthetic AR(1) drivers (the model is right): {len(sw['s'])} drivers, "
                                f"generator seed {args.synthetic_seed}, filter seeds {args.seeds}")
    command = ("OMP_NUM_THREADS=1 python tools/tune_samples.py --pairs ../shared/data/cf_pairs/i80_teryzh "
               f"--seeds {args.seeds} --stride {args.stride:g} --synthetic {args.synthetic} "
               f"--synthetic-seed {args.synthetic_seed} --out {args.out} --force")
    text = "\n".join([
        "# How idm-pf draws its K samples, chosen on development data (tools/tune_samples.py)", "",
        f"Command: `{command}`", "",
        f"Machine: {describe()}; {time.perf_counter() - t_wall:.0f} s wall, "
        f"{time.process_time() - t_cpu:.0f} s CPU (a loaded shared machine).", "",
        *rl,
        f"Rule 1 (smallest worst-horizon abs(coverage - 0.90), ties within {TOL} by the mean of K's "
        f"RMSE): **{chosen}**", "",
        "## Point prediction at 5 s: single run against the mean of K (development pairs)", "",
        *hl,
        f"Rule 2 (the mean of K is the headline if better beyond the interval): **{headline}** ({why})", "",
        "## Bias by the speed at t0 (development pairs; mean over seeds)", "",
        *bl,
        *sl,
        "Synthetic drivers' true sigma: quartiles " + " / ".join(
            f"{q:.2f}" for q in np.percentile(sw["sigma_true"], [25, 50, 75]))
        + "; rho ~ U(0, 0.99).", "",
        "Inputs (development pair files):", "",
        *[f"  {Path(f).name}" for f in files], ""])
    with atomic_file(args.out, force=args.force) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
