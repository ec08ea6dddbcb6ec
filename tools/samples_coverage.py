"""Does the K-sample spread cover the truth? Measured on DEVELOPMENT data only.

The benchmark's K-sample section (``sumo-pf bench --samples K``) reports the coverage of
the predicted 90 % interval on evaluation data; whether it is calibrated, and why not, is
found here, on the development data of :mod:`sumo_pf.data.split`:

* **real**: the I-80 car-following pairs of 17:00-17:30 (the manifest's development
  files); windows of 3 s history + 5 s horizon, back to back, at most ``--windows`` per
  pair;
* **synthetic**: drivers of the ``realistic`` population simulated with the filter's own
  assumptions (``ballistic`` generator of :mod:`sumo_pf.evaluation.calibration_check`)
  behind recorded development leaders, observed with 0.3 m position noise (speeds from
  the noisy positions), generator seed 0 (a declared development seed). Here the model is
  right, so a correct sampler must cover 90 %.

In each window the filter (the recommended configuration) estimates the follower on the
history; K = 19 posterior samples then drive it over the horizon behind the recorded
leader from the recorded state at t0 (:func:`sumo_pf.models.follower.simulate_follower`,
SUMO's IDM, clamps and ballistic update: what the closed loop commands with the leader
replayed). The sampler variants, to find what the spread misses:

* ``shipped``: what ``ParticleFilterIDM(sample=True)`` / ``redraw`` did before
  ``tools/tune_samples.py`` (which now chooses the sampler, on the AR(1) prediction model):
  one particle per driver by weight and N(0, sigma^2) added every step, sigma = the
  driver's posterior mean;
* ``particle-sigma``: the particle's own sigma instead of the posterior mean;
* ``no-noise``: the particle only (the parameter uncertainty alone);
* ``noise x2``: the shipped sampler with twice the noise (is sigma too small?);
* ``v0 +- 0.25 m/s`` / ``0.5 m/s``: the shipped sampler started from the recorded speed
  plus N(0, 0.25^2) / N(0, 0.5^2) per sample (is the missing spread a speed offset that
  grows linearly, i.e. the start state's uncertainty?);
* ``offset +- 0.1`` / ``0.2 m/s2``: the shipped sampler plus one acceleration offset per
  sample, N(0, 0.1^2) / N(0, 0.2^2) m/s^2, held over the whole horizon (is it a persistent
  acceleration, the "driver memory" of issue 14.1, that the i.i.d. noise misses?).

Per horizon: the coverage of the rank interval of the K samples (exact 90 % if the truth
were exchangeable with them) of the position and the speed, with the 90 % Wilson interval
over windows, and the ratio of the mean prediction's RMSE to the samples' mean sd (1 for
a calibrated Gaussian spread).

  OMP_NUM_THREADS=1 python tools/samples_coverage.py --pairs ../shared/data/cf_pairs/i80_teryzh \\
      --out tools/samples_coverage.txt --force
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

from sumo_pf.atomic import atomic_file  # noqa: E402
from sumo_pf.data import split  # noqa: E402
from sumo_pf.data.pairs import load_pairs, pair_files  # noqa: E402
from sumo_pf.errors import InputError  # noqa: E402
from sumo_pf.evaluation import samples as S  # noqa: E402

HISTORY, HORIZON = 30, 50  # frames at dt 0.1: 3 s, 5 s
K = 19
VARIANTS = ("shipped", "particle-sigma", "no-noise", "noise x2", "v0 +- 0.25 m/s", "v0 +- 0.5 m/s",
            "offset +- 0.1 m/s2", "offset +- 0.2 m/s2")
#: the persistent-acceleration variants: sd (m/s^2) of one offset per sample held over the horizon
OFFSETS = {"offset +- 0.1 m/s2": 0.1, "offset +- 0.2 m/s2": 0.2}


def real_windows(pairs: list, per_pair: int) -> dict[str, np.ndarray]:
    """Back-to-back windows of HISTORY + HORIZON frames from the development pairs."""
    n = HISTORY + HORIZON + 1
    rows: dict[str, list] = {k: [] for k in ("s", "v", "ls", "lv", "ll")}
    names = []
    for p in pairs:
        if abs(p.dt - 0.1) > 1e-9:
            continue
        for w in range(min(per_pair, p.n // n)):
            sl = slice(w * n, (w + 1) * n)
            for k, a in (("s", p.s_f), ("v", p.v_f), ("ls", p.s_l), ("lv", p.v_l),
                         ("ll", p.leader_length)):
                rows[k].append(np.asarray(a[sl], dtype=float))
            names.append(f"{p.name}@{w * n}")
    out = {k: np.stack(v) for k, v in rows.items()}
    out["names"] = np.array(names)
    return out


def synthetic_windows(pairs: list, n_drivers: int, seed: int) -> dict[str, np.ndarray]:
    """Known drivers (realistic population) behind recorded leaders, simulated as
    calibration_check's ``ballistic`` generator does (SUMO's clamps of the noisy IDM,
    ballistic update; its loop here to keep the true speeds). The filter sees the history
    observed with 0.3 m position noise (speeds from the noisy positions); the prediction
    starts from the TRUE state at t0 and is scored against the TRUE trajectory: the oracle
    check of the sampler alone (parameters + noise), without the start state's error."""
    from sumo_pf.evaluation import calibration_check as C
    from sumo_pf.models import idm

    rng = np.random.default_rng(seed)
    leaders = C.leader_windows(pairs, HISTORY + HORIZON + 1, n_drivers, rng)
    truth = C.draw_drivers("realistic", leaders, rng)
    z = rng.standard_normal((n_drivers, HISTORY + HORIZON))
    ls, lv, ll = C._stack(leaders)
    p, sig = C._params(truth), np.asarray(truth["sigma"], dtype=float)
    x = np.empty(ls.shape)
    v = np.empty(ls.shape)
    x[:, 0], v[:, 0] = [l.s0 for l in leaders], [l.v0 for l in leaders]
    for t in range(x.shape[1] - 1):
        a = idm.idm_accel(v[:, t], ls[:, t] - ll - x[:, t], lv[:, t], p) + sig * z[:, t]
        a = idm.clamp_accel(a, v[:, t], 0.1, p)
        x[:, t + 1], v[:, t + 1] = idm.step(x[:, t], v[:, t], a, 0.1)
    s_obs = x + 0.3 * rng.standard_normal(x.shape)
    v_obs = np.empty_like(s_obs)
    v_obs[:, 1:] = np.diff(s_obs, axis=1) / 0.1
    v_obs[:, 0] = v_obs[:, 1]
    return {"s": x, "v": v, "s_obs": s_obs, "v_obs": np.maximum(v_obs, 0.0), "ls": ls,
            "lv": lv, "ll": np.broadcast_to(ll[:, None], x.shape).copy(),
            "names": np.array([l.name for l in leaders]), "sigma_true": sig}


def predict(win: dict[str, np.ndarray], seed: int) -> tuple[dict[str, dict[str, np.ndarray]], np.ndarray]:
    """Per variant: the K samples' follower positions and speeds (V, K, HORIZON + 1); and
    each driver's posterior-mean sigma (the noise the shipped sampler adds)."""
    from sumo_pf.estimation.pf.estimate import estimate_observations
    from sumo_pf.estimation.pf.observations import from_arrays
    from sumo_pf.models.follower import simulate_follower

    h = slice(0, HISTORY + 1)
    s_obs, v_obs = win.get("s_obs", win["s"]), win.get("v_obs", win["v"])
    obs = from_arrays(s_obs[:, h], v_obs[:, h], 0.1, lead_s=win["ls"][:, h],
                      lead_v=win["lv"][:, h], lead_length=win["ll"][:, h])
    est = estimate_observations(obs, config=None, seed=seed)
    V = len(win["s"])
    k_sigma = est.param_names.index("sigma") if "sigma" in est.param_names else None
    out: dict[str, dict[str, np.ndarray]] = {}
    f = slice(HISTORY, HISTORY + HORIZON + 1)
    for variant in VARIANTS:
        xs = np.full((V, K, HORIZON + 1), np.nan)
        vs = np.full_like(xs, np.nan)
        for i in range(V):
            if not est.has_posterior[i]:
                continue
            rng = np.random.default_rng([seed, i])  # the same draws for every variant
            W = est.weights[i]
            idx = rng.choice(W.size, size=K, p=W)
            theta = est.theta[i, idx]  # (K, P)
            params = est._params({p: theta[:, j] for j, p in enumerate(est.param_names)})
            sig_mean = est.sigma_for(int(est.vehicle_ids[i]))
            sig = {"shipped": sig_mean, "particle-sigma": theta[:, k_sigma] if k_sigma is not None
                   else sig_mean, "no-noise": 0.0, "noise x2": 2 * sig_mean}.get(variant, sig_mean)
            jitter = {"v0 +- 0.25 m/s": 0.25, "v0 +- 0.5 m/s": 0.5}.get(variant, 0.0)
            v0 = np.maximum(win["v"][i, HISTORY] + jitter * np.random.default_rng(
                [seed, i, 2]).standard_normal(K), 0.0)
            if variant in OFFSETS:
                offset = OFFSETS[variant] * np.random.default_rng([seed, i, 3]).standard_normal(K)
                s, v = offset_follower(win["ls"][i, f], win["lv"][i, f], win["ll"][i, f],
                                       win["s"][i, HISTORY], v0, params, sig, offset,
                                       np.random.default_rng([seed, i, 1]))
            else:
                s, v, _ = simulate_follower(win["ls"][i, f], win["lv"][i, f], win["ll"][i, f],
                                            np.full(K, win["s"][i, HISTORY]), v0, params, 0.1,
                                            noise=np.broadcast_to(sig, (K,)).astype(float),
                                            rng=np.random.default_rng([seed, i, 1]))
            xs[i], vs[i] = s, v
        out[variant] = {"x": xs, "v": vs}
    sigmas = np.array([est.sigma_for(int(est.vehicle_ids[i])) for i in range(V) if est.has_posterior[i]])
    return out, sigmas


def offset_follower(ls: np.ndarray, lv: np.ndarray, ll: np.ndarray, s0: float, v0: np.ndarray,
                    params: Any, sig: float, offset: np.ndarray,
                    rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """K followers as simulate_follower (SUMO's IDM, clamps, ballistic update, the leader
    at frame k during step k -> k+1), with a constant ``offset`` (K,) added to every
    step's acceleration before the clamps; (K, T) positions and speeds."""
    from sumo_pf.models import idm

    T = ls.shape[0]
    x = np.empty((len(offset), T))
    v = np.empty_like(x)
    x[:, 0], v[:, 0] = s0, v0
    z = rng.standard_normal((T - 1, len(offset)))
    for t in range(T - 1):
        a = idm.idm_accel(v[:, t], ls[t] - ll[t] - x[:, t], lv[t], params) + sig * z[t] + offset
        a = idm.clamp_accel(a, v[:, t], 0.1, params)
        x[:, t + 1], v[:, t + 1] = idm.step(x[:, t], v[:, t], a, 0.1)
    return x, v


def score(win: dict[str, np.ndarray], pred: dict[str, dict[str, np.ndarray]]) -> list[dict[str, Any]]:
    """Per variant and horizon (1..5 s): coverage of s and v with Wilson, RMSE / sd."""
    rows = []
    ts = win["s"][:, HISTORY:]
    tv = win["v"][:, HISTORY:]
    for variant, p in pred.items():
        ok = np.isfinite(p["x"]).all(axis=(1, 2))
        for sec in (1, 2, 3, 4, 5):
            j = sec * 10
            xs, vs = p["x"][ok, :, j].T, p["v"][ok, :, j].T  # (K, V)
            cs = S.covered(xs, ts[ok, j])
            cv = S.covered(vs, tv[ok, j])
            mean = xs.mean(axis=0)
            rmse = float(np.sqrt(np.mean((mean - ts[ok, j]) ** 2)))
            sd = float(np.sqrt(np.mean(xs.var(axis=0, ddof=1))))
            rows.append({"variant": variant, "t": sec, "n": int(ok.sum()),
                         "cover_s": float(cs.mean()), "cover_s_ci": S.wilson(cs.sum(), cs.size),
                         "cover_v": float(cv.mean()), "cover_v_ci": S.wilson(cv.sum(), cv.size),
                         "rmse": rmse, "sd": sd,
                         "nll_s": float(np.mean(S.nll(xs, ts[ok, j], S.SD_FLOOR_S)))})
    return rows


def table(title: str, rows: list[dict[str, Any]]) -> list[str]:
    lines = [f"## {title}", "",
             "| sampler | t (s) | windows | coverage s [90 % Wilson] | coverage v [90 % Wilson] "
             "| RMSE of mean s (m) | sample sd s (m) | RMSE / sd | NLL s |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['variant']} | {r['t']} | {r['n']} | {r['cover_s']:.3f} "
                     f"[{r['cover_s_ci'][0]:.3f}, {r['cover_s_ci'][1]:.3f}] | {r['cover_v']:.3f} "
                     f"[{r['cover_v_ci'][0]:.3f}, {r['cover_v_ci'][1]:.3f}] | {r['rmse']:.3f} | "
                     f"{r['sd']:.3f} | {r['rmse'] / r['sd']:.2f} | {r['nll_s']:.2f} |")
    return lines + [""]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pairs", required=True, help="the I-80 pair folder (its manifest)")
    ap.add_argument("--windows", type=int, default=4, help="windows per pair (default 4)")
    ap.add_argument("--synthetic", type=int, default=200, help="synthetic drivers (default 200)")
    ap.add_argument("--seed", type=int, default=0, help="filter / sampler / generator seed")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--force", action="store_true")
    a = ap.parse_args(argv)
    if a.out.exists() and not a.force:
        raise SystemExit(f"{a.out} exists (use --force)")
    t = time.perf_counter()
    files = split.development_pair_files(pair_files(a.pairs))
    if not files:
        raise InputError(f"no development pair files in {a.pairs}")
    pairs = load_pairs(files)
    real = real_windows(pairs, a.windows)
    synth = synthetic_windows(pairs, a.synthetic, a.seed)
    parts = ["# K-sample coverage on development data (tools/samples_coverage.py)", "",
             "Generated by:", "  OMP_NUM_THREADS=1 python tools/samples_coverage.py "
             + " ".join(argv if argv is not None else sys.argv[1:]),
             f"CPU: {describe()}", ""]
    for title, win in ((f"Real: {len(real['s'])} windows of {len(files)} development pairs "
                        "(I-80 17:00-17:30)", real),
                       (f"Synthetic: {len(synth['s'])} realistic drivers, ballistic generator "
                        f"(the filter's model), seed {a.seed}", synth)):
        pred, sigmas = predict(win, a.seed)
        parts += table(title, score(win, pred))
        q = np.quantile(sigmas, [0.25, 0.5, 0.75])
        parts += [f"Posterior-mean sigma (the shipped sampler's noise, m/s^2): quartiles "
                  f"{q[0]:.2f} / {q[1]:.2f} / {q[2]:.2f}" + (
                      "; the drivers' true sigma: " + " / ".join(
                          f"{x:.2f}" for x in np.quantile(win["sigma_true"], [0.25, 0.5, 0.75]))
                      if "sigma_true" in win else ""), ""]
    parts += ["Inputs (development pair files):", ""] + [f"  {f.name}" for f in files] + [""]
    parts.insert(5, f"Wall time: {time.perf_counter() - t:.0f} s (a shared, loaded machine)")
    with atomic_file(a.out, force=a.force) as tmp:
        Path(tmp).write_text("\n".join(parts), encoding="utf-8")
    print("\n".join(parts[:60]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
