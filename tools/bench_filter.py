"""Particle-updates per second of the filter on one core (one update = one particle
advanced and weighted for one step). Run as ``OMP_NUM_THREADS=1 python tools/bench_filter.py``.

Workloads: the paper's (20 vehicles x 500 particles x 50 steps) and a large one
(2,000 vehicles x 500 particles x 50 steps), on synthetic car-following data (a leader
with a speed wave, followers at a 1.5 s headway), in both modes; the default mode is
timed with its Liu-West move (the default) and with the optional MH resample-move (whose
re-runs are counted as work but not as updates). Each line says which path ran (numba
kernels, or numpy with ``--numpy`` / without numba).
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse
import time

import numpy as np

from sumo_pf.pf import estimate as est
from sumo_pf.pf import filter as pf_filter
from sumo_pf.pf import kernels
from sumo_pf.pf import model as pf_model
from sumo_pf.pf.observations import from_arrays


def workload(V: int, T: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    dt = 0.1
    t = np.arange(T) * dt
    phase = rng.uniform(0, 2 * np.pi, (V, 1))
    lv = 15.0 + 3.0 * np.sin(0.3 * t + phase)
    ls = 40.0 + np.cumsum(lv, axis=1) * dt
    v = np.roll(lv, 15, axis=1)
    s = ls - 5.0 - 2.0 - 1.5 * v + 0.2 * rng.standard_normal((V, T))
    return from_arrays(s, v, dt, lead_s=ls, lead_v=lv, lead_length=5.0)


def bench(name: str, mdl, V: int, N: int, T: int, repeat: int, **kw) -> None:
    obs = workload(V, T)
    t0 = time.perf_counter()  # warm-up: numba compiles (or loads its cache) on first use;
    # resample every step so the move kernels are compiled too
    pf_filter.run(mdl, workload(2, 3), N, np.random.default_rng(0), **{**kw, "resample_every_step": True})
    warm = time.perf_counter() - t0
    best = np.inf
    for r in range(repeat):
        t0 = time.perf_counter()
        pf_filter.run(mdl, obs, N, np.random.default_rng(r), **kw)
        best = min(best, time.perf_counter() - t0)
    ups = V * N * (T - 1) / best
    print(f"[{kernels.path()}] {name:34s} V={V:5d} N={N} steps={T - 1}: {best:7.3f} s  {ups / 1e6:6.1f} M particle-updates/s"
          f"  (warm-up {warm:.1f} s)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--large", type=int, default=2000, help="vehicles of the large workload")
    ap.add_argument("--numpy", action="store_true", help="force the numpy path")
    ap.add_argument("--no-mh", action="store_true", help="skip the slow MH-move rows")
    a = ap.parse_args()
    if a.numpy:
        kernels.ENABLED = False
    for V in (20, a.large):
        rep = a.repeat if V <= 100 else 1
        bench("paper (multinomial every step)", pf_model.PaperModel(), V, 500, 51, rep,
              scheme="multinomial", resample_every_step=True)
        bench("default, Liu-West only", pf_model.KalmanIDMModel(), V, 500, 51, rep)
        bench(f"default (LW + {est.DEFAULT_FINAL_MOVES} final MH)", pf_model.KalmanIDMModel(), V, 500, 51,
              rep, final_moves=est.DEFAULT_FINAL_MOVES)
        if a.no_mh:
            continue
        bench("default, MH move x3", pf_model.KalmanIDMModel(), V, 500, 51, rep,
              move="mh", n_moves=3)


if __name__ == "__main__":
    main()
