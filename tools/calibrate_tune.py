"""Tuning runs for the filter's calibration, on DEVELOPMENT leaders and seeds only.

Each variant of the filter settings (``VARIANTS``) estimates the same drivers (prior
population, seeds 100-101, 80 drivers each, 20 s windows behind 17:00-17:30 I-80 leaders,
0.05 and 0.2 m noise) for each generator; the 90 % coverage of every parameter is printed
with its 95 % Wilson interval. Output: tools/calibrate_tune.txt (committed). Arguments, if
any, keep only the variants whose name contains one of them. The committed tables:

    python tools/calibrate_tune.py "rw x3 (" "independent x4" > tools/calibrate_tune.txt
    python tools/calibrate_tune.py "auto " >> tools/calibrate_tune.txt

(the other variants were run on the way, not recorded: docs/calibration.md says which)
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
from sumo_pf.estimation.pf.estimate import estimate_observations  # noqa: E402
from sumo_pf.evaluation import calibration_check as cc  # noqa: E402

SEEDS = (100, 101)
N, WINDOW, NOISES = 80, 20.0, (0.05, 0.2)
GENERATORS = ("euler", "ballistic")
VARIANTS: dict[str, dict] = {
    # the default until this run (random-walk final sweeps)
    "rw x3 (clamped, shrink 0.8, 3 final moves)": {"final_move": "rw", "final_moves": 3},
    # independence sweeps from a Gaussian mixture around a quadratic fit to the re-scored
    # log posterior (kernels/final.py); cost: tools/calibrate_cost.txt
    "independent x4 (clamped)": {"final_move": "independent", "final_moves": 4},
    "independent x4 + likelihood plain": {"final_move": "independent", "final_moves": 4,
                                          "likelihood": "plain"},
    "independent x3 (clamped)": {"final_move": "independent", "final_moves": 3},
    # more random-walk sweeps: the previous proposal (x10) and a long run (x30), the
    # reference for what the exact posterior of this likelihood covers
    "rw x10 (clamped)": {"final_move": "rw", "final_moves": 10},
    "rw x30 (clamped, reference)": {"final_move": "rw", "final_moves": 30},
    # the latent clamp indicator (likelihood "auto": each driver clamped or not, P(clamped)
    # estimated). Declared before the run, the rule that picks the --params all setting:
    # the cheapest of the "auto" variants (tools/calibrate_cost.txt) whose 90 % coverage
    # point estimate lies in [0.85, 0.95] for every parameter on both generators; if none
    # does, the one with the highest minimum coverage. Appended to the committed output:
    #     python tools/calibrate_tune.py "auto " >> tools/calibrate_tune.txt
    "auto rw x10": {"final_move": "rw", "final_moves": 10, "likelihood": "auto"},
    "auto rw x6": {"final_move": "rw", "final_moves": 6, "likelihood": "auto"},
    "auto independent x4": {"final_move": "independent", "final_moves": 4, "likelihood": "auto"},
    # earlier runs (shrink 0.9, 1,000 particles, plain + rw x10, ...): the previous
    # version of tools/calibrate_tune.txt in git history
}


def main() -> int:
    t0 = time.perf_counter()
    pairs = C.load_leader_pairs("dev")
    sims = []
    for seed in SEEDS:
        rng = np.random.default_rng([seed, int(WINDOW * 10)])
        L = cc.leader_windows(pairs, int(round(WINDOW / C.DT)) + 1, N, rng)
        truth = cc.draw_drivers("prior", L, rng)
        for gen in GENERATORS:
            x = cc.simulate(gen, L, truth, C.DT, np.random.default_rng([seed, 1]))
            for r in NOISES:
                sims.append((seed, gen, r, truth, cc.observe(L, x, r, C.DT, np.random.default_rng([seed, 2]))))
    only = sys.argv[1:]
    for name, over in VARIANTS.items():
        if only and not any(o in name for o in only):
            continue
        cfg = C.config_of("all", over.pop("n_particles", 500), over)
        for gen in GENERATORS:
            cov: dict[str, list] = {}
            raw: dict[str, list] = {}
            pcl: list = []
            for seed, g, r, truth, obs in sims:
                if g != gen:
                    continue
                fit = estimate_observations(obs, cfg, seed=seed)
                pc = cc.clamp_posterior(fit)
                if pc is not None:
                    pcl.append(pc)
                for p, d in cc.score(truth, fit, np.random.default_rng(seed)).items():
                    cov.setdefault(p, []).append(d["cover90"])
                    raw.setdefault(p, []).append(d["cover90_raw"])
            cells = []
            for p in cov:
                c = np.concatenate(cov[p])
                lo, hi = cc.wilson(int(c.sum()), c.size)
                cells.append(f"{p} {c.mean():.2f} [{lo:.2f},{hi:.2f}] (raw {np.concatenate(raw[p]).mean():.2f})")
            if pcl:  # the posterior P(clamped), mean over drivers (truth: ballistic 1, else 0)
                cells.append(f"P(clamped) {np.nanmean(np.concatenate(pcl)):.2f}")
            print(f"{name:48s} {gen:9s} " + "  ".join(cells), flush=True)
    print(f"# {time.perf_counter() - t0:.0f} s, variants matching {only or 'all'}, seeds {SEEDS}, {N} drivers, window {WINDOW} s, "
          f"noise {NOISES}, development leaders")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
