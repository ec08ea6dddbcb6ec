"""CPU cost of the final resample-move variants on the paper workload.

The workload is tools/perf_filter.py's (``workload``: 20 vehicles x 500 particles x 50
steps, synthetic car following); each variant runs ``sumo_pf.estimation.pf.estimate.
estimate_observations`` with ``--params all`` (the calibration check's configuration) and
with the recommended configuration, in alternating rounds (every round runs every
variant once, in the order listed), and the median CPU time (time.process_time) over the
rounds is printed with its ratio to the shipped default's median of the same run. The
machine is shared: ratios within one run are what counts, not the seconds.

    OMP_NUM_THREADS=1 python tools/calibrate_cost.py > tools/calibrate_cost.txt
    OMP_NUM_THREADS=1 python tools/calibrate_cost.py --rounds 5 --only "rw x10;independent x4;\
final_moves auto;auto lik, rw x10;auto lik, rw x6;auto lik, independent x4" >> tools/calibrate_cost.txt
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from machine import describe  # noqa: E402
from perf_filter import workload  # noqa: E402
from sumo_pf.estimation.config import chosen_params_config, default_config  # noqa: E402
from sumo_pf.estimation.pf.estimate import estimate_observations  # noqa: E402

#: (label, changes to the configuration); the first is today's default
VARIANTS: tuple[tuple[str, dict], ...] = (
    ("rw x3 (shipped default)", {"final_move": "rw", "final_moves": 3}),
    ("rw x10", {"final_move": "rw", "final_moves": 10}),
    ("rw x30", {"final_move": "rw", "final_moves": 30}),
    ("independent x3", {"final_move": "independent", "final_moves": 3}),
    ("independent x4", {"final_move": "independent", "final_moves": 4}),
    ("mixed x4", {"final_move": "mixed", "final_moves": 4}),
    ("delayed x10", {"final_move": "delayed", "final_moves": 10}),
    ("250 particles, rw x10", {"final_move": "rw", "final_moves": 10, "n_particles": 250}),
    ("rw x0", {"final_move": "rw", "final_moves": 0}),
    # the latent clamp indicator (likelihood "auto") and the final_moves "auto" rule
    ("final_moves auto", {"final_move": "rw", "final_moves": "auto"}),
    ("auto lik, rw x10", {"final_move": "rw", "final_moves": 10, "likelihood": "auto"}),
    ("auto lik, rw x6", {"final_move": "rw", "final_moves": 6, "likelihood": "auto"}),
    ("auto lik, independent x4", {"final_move": "independent", "final_moves": 4,
                                  "likelihood": "auto"}),
)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--only", default=None,
                    help="semicolon-separated labels to run (the first listed stays the baseline)")
    args = ap.parse_args()
    obs = workload(20, 51)
    print(f"# CPU: {describe()}; machine shared by other jobs (loaded); "
          f"{args.rounds} alternating rounds, median CPU seconds per estimate")
    for cname, make in (("--params all", lambda **k: chosen_params_config(None, **k)),
                        ("recommended", lambda **k: default_config(**k))):
        keep = None if args.only is None else set(args.only.split(";"))
        cfgs = [(label, make(**ch)) for label, ch in VARIANTS
                if keep is None or label in keep or label == VARIANTS[0][0]]
        for _, cfg in cfgs:  # warm-up: compile / load numba's cache
            estimate_observations(obs, cfg, seed=0)
        times: dict[str, list[float]] = {label: [] for label, _ in cfgs}
        for r in range(args.rounds):
            for label, cfg in cfgs:
                t0 = time.process_time()
                estimate_observations(obs, cfg, seed=r)
                times[label].append(time.process_time() - t0)
        base = float(np.median(times[cfgs[0][0]]))
        for label, _ in cfgs:
            med = float(np.median(times[label]))
            print(f"{cname:13s} {label:26s} {med:7.3f} s  x{med / base:5.2f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
