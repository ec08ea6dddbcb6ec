"""Where the 0.5 m under-coverage of sigma and a_max comes from, on DEVELOPMENT data only.

The drivers of ``tools/calibrate_tune.py``'s n05 grid (seeds 100-101 x 150, 15 s windows,
development leaders, 0.5 m noise, euler and ballistic) estimated with the default
``--params all --likelihood auto``; the 90 % coverage of sigma, a_max and tau split by
covariates of each driver: whether the true follower comes near a standstill (min true
speed < 2 m/s), the per-driver position-noise estimate (``model.measurement_std``) over
the truth 0.5 m, and the true sigma. Chooses nothing (a diagnostic). With the argument
``v0`` the filter is given the TRUE initial speed in the first frame's observed speed (the
latent speed starts there; otherwise it starts from the backward difference of two noisy
positions, ~7 m/s off at 0.5 m): whether the start of the window is where sigma's
over-estimate comes from. Output: tools/calibrate_diag.txt
(``python tools/calibrate_diag.py > tools/calibrate_diag.txt``,
``python tools/calibrate_diag.py v0 >> tools/calibrate_diag.txt``).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

import calibrate as C  # noqa: E402
import calibrate_tune as T  # noqa: E402
from sumo_pf.estimation.pf.estimate import estimate_observations  # noqa: E402
from sumo_pf.estimation.pf.model import measurement_std  # noqa: E402
from sumo_pf.estimation.pf.observations import from_arrays  # noqa: E402
from sumo_pf.evaluation import calibration_check as cc  # noqa: E402


def line(name: str, mask: np.ndarray, cov: dict[str, np.ndarray], ranks: dict[str, np.ndarray]) -> str:
    cells = [f"{name:34s} n {int(mask.sum()):4d}"]
    for p in ("sigma", "a_max", "tau"):
        c = cov[p][mask]
        r = ranks[p][mask]
        if c.size:
            cells.append(f"{p} {c.mean():.2f} (<q05 {(r < 5).mean():.2f} >q95 {(r > 94).mean():.2f})")
    return "  ".join(cells)


def main() -> int:
    t0 = time.perf_counter()
    true_v0 = sys.argv[1:] == ["v0"]
    g = T.N05_GRID
    pairs = C.load_leader_pairs("dev")
    cfg = C.config_of("all", 500, {"likelihood": "auto"})
    for gen in T.GENERATORS:
        cov: dict[str, list] = {}
        ranks: dict[str, list] = {}
        stop, ratio, sig = [], [], []
        for seed in g["seeds"]:
            rng = np.random.default_rng([seed, int(g["window"] * 10)])
            L = cc.leader_windows(pairs, int(round(g["window"] / C.DT)) + 1, g["n"], rng)
            truth = cc.draw_drivers("prior", L, rng)
            x = cc.simulate(gen, L, truth, C.DT, np.random.default_rng([seed, 1]))
            obs = cc.observe(L, x, 0.5, C.DT, np.random.default_rng([seed, 2]))
            if true_v0:  # the same noisy positions; the first observed speed the truth
                v = obs.v.copy()
                v[:, 0] = [l.v0 for l in L]
                ls = np.stack([l.s for l in L])
                lv = np.stack([l.v for l in L])
                ll = np.array([l.length for l in L])
                obs = from_arrays(obs.s, v, C.DT, lead_s=ls, lead_v=lv, lead_length=ll[:, None])
            fit = estimate_observations(obs, cfg, seed=seed)
            for p, d in cc.score(truth, fit, np.random.default_rng(seed)).items():
                cov.setdefault(p, []).append(d["cover90"])
                ranks.setdefault(p, []).append(d["rank"])
            stop.append(np.diff(x, axis=1).min(axis=1) / C.DT < 2.0)
            ratio.append(measurement_std(obs.s, obs.present) / 0.5)
            sig.append(truth["sigma"])
        cv = {p: np.concatenate(v) for p, v in cov.items()}
        rk = {p: np.concatenate(v) for p, v in ranks.items()}
        stop_a, ratio_a, sig_a = np.concatenate(stop), np.concatenate(ratio), np.concatenate(sig)
        print(f"## {gen}{' (true initial speed given)' if true_v0 else ''}: measurement_std / truth: median {np.median(ratio_a):.3f}, "
              f"5-95 % {np.quantile(ratio_a, 0.05):.3f}-{np.quantile(ratio_a, 0.95):.3f}")
        print(line("all", np.ones_like(stop_a), cv, rk))
        print(line("near standstill (min v < 2 m/s)", stop_a, cv, rk))
        print(line("moving (min v >= 2 m/s)", ~stop_a, cv, rk))
        print(line("noise estimate < truth", ratio_a < 1.0, cv, rk))
        print(line("noise estimate >= truth", ratio_a >= 1.0, cv, rk))
        for lo, hi in ((0.05, 0.5), (0.5, 1.5), (1.5, 3.0)):
            print(line(f"true sigma {lo}-{hi}", (sig_a >= lo) & (sig_a < hi), cv, rk))
    print(f"# {time.perf_counter() - t0:.0f} s, seeds {g['seeds']}, {g['n']} drivers, window "
          f"{g['window']} s, noise 0.5 m, development leaders, --params all --likelihood auto")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
