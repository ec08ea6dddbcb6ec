"""Tuning runs for the filter's calibration, on DEVELOPMENT leaders and seeds only.

Each variant of the filter settings (``VARIANTS``) estimates the same drivers (prior
population, seeds 100-101, 80 drivers each, 20 s windows behind 17:00-17:30 I-80 leaders,
0.05 and 0.2 m noise) for each generator; the 90 % coverage of every parameter is printed
with its 95 % Wilson interval. Output: tools/calibrate_tune.txt (committed). Arguments, if
any, keep only the variants whose name contains one of them. The committed tables:

    python tools/calibrate_tune.py "rw x3 (" "independent x4" > tools/calibrate_tune.txt
    python tools/calibrate_tune.py "auto " >> tools/calibrate_tune.txt
    python tools/calibrate_tune.py "n05 " >> tools/calibrate_tune.txt
    python tools/calibrate_tune.py "w60 " >> tools/calibrate_tune.txt

(the "n05" and "w60" variants have their own grids, N05_GRID: 15 s windows, 0.5 m noise,
W60_GRID: 60 s windows, 0.05 m; the other
variants were run on the way, not recorded: docs/calibration.md says which)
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
#: the high-noise grid (``"n05 "`` variants, all with likelihood "auto"): why a_max and
#: sigma under-cover at 0.5 m position noise in 15 s windows (held out: 0.81-0.84 with
#: "auto rw x10"). Seeds 100-101 (development), 150 drivers each, development leaders,
#: 0.5 m only: n = 300 per cell.
#: Each cell also prints the share of truths below the 5 % quantile and above the 95 %
#: (from the ranks: rank < 5 / rank > 94 of 99 draws): one side = a bias, both = too narrow.
N05_GRID = {"seeds": (100, 101), "n": 150, "window": 15.0, "noises": (0.5,)}
#: Declared before the run: the diagnostics (marked "diagnostic") are not eligible. Among
#: the others, the one chosen for ``--params all`` / ``likelihood auto`` is the cheapest
#: (CPU seconds of this run) whose 90 % coverage lies in [0.85, 0.95] for every parameter
#: on both generators; if none does, the one with the highest minimum coverage over
#: parameters and generators, but only if that minimum is at least 0.03 above the
#: baseline's ("n05 rw x10 (the default)"); otherwise the default stays.
#:     python tools/calibrate_tune.py "n05 " >> tools/calibrate_tune.txt
N05_VARIANTS: dict[str, dict] = {
    "n05 rw x10 (the default)": {"final_moves": 10, "likelihood": "auto"},
    "n05 rw x20": {"final_moves": 20, "likelihood": "auto"},
    "n05 rw x30": {"final_moves": 30, "likelihood": "auto"},
    "n05 rw x10 shrink 0.7": {"final_moves": 10, "likelihood": "auto", "shrink": 0.7},
    "n05 rw x10 1000 particles": {"final_moves": 10, "likelihood": "auto",
                                  "n_particles": 1000},
    # diagnostic: the position noise known (not the per-driver estimate from the data)
    "n05 rw x10 meas_std 0.5 (diagnostic)": {"final_moves": 10, "likelihood": "auto",
                                             "meas_std": 0.5},
}

#: the long-window grid (``"w60 "`` variants, likelihood "auto"): do more final sweeps
#: close the held-out 30-60 s under-coverage (docs/calibration/eval-all-prior-auto-long.md)?
#: Development leaders, seeds 100-101 x 60 drivers, 60 s windows, 0.05 m: n = 120 per cell.
#: A diagnostic: it chooses nothing (declared before the run).
#:     python tools/calibrate_tune.py "w60 " >> tools/calibrate_tune.txt
W60_GRID = {"seeds": (100, 101), "n": 60, "window": 60.0, "noises": (0.05,)}
W60_VARIANTS: dict[str, dict] = {
    "w60 rw x10 (the default)": {"final_moves": 10, "likelihood": "auto"},
    "w60 rw x30": {"final_moves": 30, "likelihood": "auto"},
}


def simulations(pairs, seeds, n, window, noises) -> list:
    """(seed, generator, noise, truth, observations) for the grid."""
    sims = []
    for seed in seeds:
        rng = np.random.default_rng([seed, int(window * 10)])
        L = cc.leader_windows(pairs, int(round(window / C.DT)) + 1, n, rng)
        truth = cc.draw_drivers("prior", L, rng)
        for gen in GENERATORS:
            x = cc.simulate(gen, L, truth, C.DT, np.random.default_rng([seed, 1]))
            for r in noises:
                sims.append((seed, gen, r, truth, cc.observe(L, x, r, C.DT, np.random.default_rng([seed, 2]))))
    return sims


def main() -> int:
    t0 = time.perf_counter()
    pairs = C.load_leader_pairs("dev")
    only = sys.argv[1:]
    wanted = [(name, over) for name, over in {**VARIANTS, **N05_VARIANTS, **W60_VARIANTS}.items()
              if not only or any(o in name for o in only)]
    grids = [(N05_VARIANTS, N05_GRID), (W60_VARIANTS, W60_GRID),
             (VARIANTS, {"seeds": SEEDS, "n": N, "window": WINDOW, "noises": NOISES})]
    used = [(v, g) for v, g in grids if any(name in v for name, _ in wanted)]
    if len(used) != 1:
        raise SystemExit("run the variants of one grid at a time (n05, w60 or the others)")
    grid = used[0][1]
    n05 = used[0][0] is not VARIANTS  # the extra columns: miss sides, CPU
    sims = simulations(pairs, grid["seeds"], grid["n"], grid["window"], grid["noises"])
    for name, over in wanted:
        over = dict(over)
        cfg = C.config_of("all", over.pop("n_particles", 500), over)
        c0 = time.process_time()
        for gen in GENERATORS:
            cov: dict[str, list] = {}
            raw: dict[str, list] = {}
            ranks: dict[str, list] = {}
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
                    ranks.setdefault(p, []).append(d["rank"])
            cells = []
            for p in cov:
                c = np.concatenate(cov[p])
                lo, hi = cc.wilson(int(c.sum()), c.size)
                cell = f"{p} {c.mean():.2f} [{lo:.2f},{hi:.2f}] (raw {np.concatenate(raw[p]).mean():.2f}"
                if n05:
                    rk = np.concatenate(ranks[p])
                    cell += f"; <q05 {(rk < 5).mean():.2f} >q95 {(rk > 94).mean():.2f}"
                cells.append(cell + ")")
            if pcl:  # the posterior P(clamped), mean over drivers (truth: ballistic 1, else 0)
                cells.append(f"P(clamped) {np.nanmean(np.concatenate(pcl)):.2f}")
            print(f"{name:48s} {gen:9s} " + "  ".join(cells), flush=True)
        if n05:
            print(f"{name:48s} cpu {time.process_time() - c0:.0f} s", flush=True)
    print(f"# {time.perf_counter() - t0:.0f} s, variants matching {only or 'all'}, seeds {grid['seeds']}, "
          f"{grid['n']} drivers, window {grid['window']} s, noise {grid['noises']}, development leaders")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
