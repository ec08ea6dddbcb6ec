"""Particle-updates per second of the filter on one core (one update = one particle
advanced and weighted for one step). Run as ``OMP_NUM_THREADS=1 python tools/perf_filter.py``.

First the goal table of issue 13.5, all rows measured side by side in this process on the
paper workload (20 real I-80 drivers of the bundled sample scene x 500 particles x 50
steps): the fused floor (``tools/fused_floor.py``: the whole paper algorithm in one call,
vehicle by vehicle in L1, nothing but the algorithm), paper mode, the shipped default and
the normal draws alone, in alternating rounds with medians (the machine may be shared),
with their ratios, then the shipped default's cost by stage.

Workloads: the paper's (20 vehicles x 500 particles x 50 steps) and a large one
(2,000 vehicles x 500 particles x 50 steps), on synthetic car-following data (a leader
with a speed wave, followers at a 1.5 s headway), in both modes; the default mode is
timed in its recommended configuration (``sumo_pf.estimation.config``: v_des, tau, d_min, sigma)
with Liu-West moves only, as shipped (Liu-West plus the final resample-move, whose window
re-runs are counted as work but not as updates), with all six parameters, and with the
optional MH move after every resampling. The same two workload sizes are then run on real
NGSIM drivers (the bundled I-80 sample scene, or ``--scenario``; the scene's best-covered
drivers over its first 5 s, repeated to fill 2,000), where slow and stopping cars make the
clamps of SUMO's IDM bind. Only valid steps (vehicle present at both frames) count as
updates. The CPU (and numba's target) is printed first: the figures depend on it. Each line
says which path ran: the numba kernels, or with ``--numpy`` the numpy oracle the tests
check the kernels against (``tests/reference/pf_numpy.py``; for comparison only).
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse
import contextlib
import sys
import time
from pathlib import Path

import llvmlite.binding as llvm
import numba
import numpy as np

from machine import describe, vector_width  # tools/machine.py (tools/ is on sys.path)
from sumo_pf.estimation.config import default_config
from sumo_pf.estimation.pf import filter as pf_filter
from sumo_pf.estimation.pf import model as pf_model
from sumo_pf.estimation.pf.paper_model import PaperModel
from sumo_pf.estimation.pf.observations import from_arrays, from_tracks
from sumo_pf.scenario.folder import Scenario

ROOT = Path(__file__).resolve().parents[1]
#: the path the rows ran on (``numba`` or ``numpy``), set by main()
PATH = "numba"
#: the clock of every row: the process's CPU time by default (on a shared machine, time
#: spent waiting for a core is not the filter's), wall time with --wall
CLOCK = time.process_time


def cpu() -> str:
    """The CPU model, numba's target CPU and the feature override, if any."""
    name = describe()
    feats = os.environ.get("NUMBA_CPU_FEATURES")
    return (f"CPU: {name}; {vector_width()}; numba {numba.__version__} target {llvm.get_host_cpu_name()}"
            + (f"; NUMBA_CPU_FEATURES={feats}" if feats else ""))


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


def real_workload(scenario: Path, V: int, T: int):
    """``V`` real drivers over the first ``T`` frames of ``scenario`` in which most drivers
    are present all along (the drivers with the most valid steps, repeated if the scene
    has fewer), or None without the scenario."""
    if not (scenario / "scenario.json").exists():
        return None
    tracks = Scenario.load(scenario).tracks
    f0, f1 = tracks.frames
    obs = from_tracks(tracks, f0, min(f1, f0 + T - 1))
    order = np.argsort(-obs.step_valid.sum(axis=1), kind="stable")
    keep = order[: min(V, order.size)]
    return obs.subset(np.resize(keep, V))


def bench(name: str, mdl, V: int, N: int, T: int, repeat: int, reruns: int = 0, obs=None,
          **kw) -> float:
    """Time one configuration; ``reruns``: whole-window re-runs per particle on top of the
    filter pass (the final resample-move's rescore and sweeps), printed as extra work."""
    obs = workload(V, T) if obs is None else obs
    t0 = CLOCK()  # warm-up: numba compiles (or loads its cache) on first use;
    # resample every step so the move kernels are compiled too
    pf_filter.run(mdl, workload(2, 3), N, np.random.default_rng(0), **{**kw, "resample_every_step": True})
    warm = CLOCK() - t0
    best = np.inf
    for r in range(repeat):
        t0 = CLOCK()
        pf_filter.run(mdl, obs, N, np.random.default_rng(r), **kw)
        best = min(best, CLOCK() - t0)
    ups = int(obs.step_valid.sum()) * N / best  # only valid steps update particles
    extra = (f"; {ups * (1 + reruns) / 1e6:.1f} M particle-steps/s counting the {reruns} window re-runs"
             if reruns else "")
    print(f"[{PATH}] {name:40s} V={V:5d} N={N} steps={T - 1}: {best:7.3f} s  {ups / 1e6:6.1f} M particle-updates/s"
          f"  (warm-up {warm:.1f} s{extra})")
    return best


def side_by_side(obs, label: str, N: int, rounds: int) -> None:
    """The goal table of issue 13.5, measured in this process on one workload: the fused
    floor (tools/fused_floor.py), paper mode, the shipped default and the normal draws
    alone, in ``rounds`` rounds that alternate their order (the machine is shared: a
    burst of load then hits every row alike), medians reported; then the shipped
    default by stage (its filter pass, the final resample-move's rescore, each MH sweep:
    from runs with 0..final_moves final moves, since filter.run has no stage timers)."""
    from numba import njit

    from fused_floor import check, run_floor

    cfg = default_config()
    fm_n = cfg.n_final_moves
    shipped = {"params": cfg.params, "v_des_prior": cfg.v_des_prior, "fixed_values": dict(cfg.fixed_values)}
    updates = int(obs.step_valid.sum()) * N
    buf = np.empty(updates)

    @njit(cache=True)
    def normals(rng: np.random.Generator, out: np.ndarray) -> None:
        for i in range(out.size):
            out[i] = rng.standard_normal()

    def default(fm: int):  # type: ignore[no-untyped-def]
        return lambda seed: pf_filter.run(pf_model.KalmanIDMModel(**shipped), obs, N, np.random.default_rng(seed),
                                          final_moves=fm)

    rows = {
        "fused floor (tools/fused_floor.py)": lambda seed: run_floor(obs, N, np.random.default_rng(seed)),
        "paper mode (PaperModel.run_window)": lambda seed: pf_filter.run(
            PaperModel(), obs, N, np.random.default_rng(seed), scheme="multinomial", resample_every_step=True),
        f"default as shipped (+{fm_n} final MH)": default(fm_n),
        "normal draws alone": lambda seed: normals(np.random.default_rng(seed), buf),
    }
    stages = {f"default, {m} final moves": default(m) for m in range(fm_n)}
    everything = {**rows, **stages}
    for fn in everything.values():
        fn(0)  # compile / load the cache
    times: dict[str, list[float]] = {k: [] for k in everything}
    names = list(everything)
    for r in range(rounds):
        for name in (names if r % 2 == 0 else names[::-1]):
            times[name].append(_timed(everything[name], r))
    med = {k: float(np.median(v)) for k, v in times.items()}
    fl = med["fused floor (tools/fused_floor.py)"]
    pm = med["paper mode (PaperModel.run_window)"]
    print(f"side by side on {label}: V={obs.n_vehicles} N={N} steps={obs.n_frames - 1}, {updates:,} particle-updates; "
          f"median of {rounds} alternating rounds, one core")
    print(f"  {'row':42s} {'median s':>9s} {'M updates/s':>12s} {'/ floor':>8s} {'/ paper':>8s}  (q25-q75 M/s)")
    for name in rows:
        q25, q75 = np.quantile(times[name], [0.25, 0.75])
        print(f"  {name:42s} {med[name]:9.4f} {updates / med[name] / 1e6:12.1f} {fl / med[name]:8.2f} "
              f"{pm / med[name]:8.2f}  ({updates / q75 / 1e6:.1f}-{updates / q25 / 1e6:.1f})")
    print(f"  goal: paper mode >= 0.8x the floor: {fl / pm:.2f}x; "
          f"shipped default >= 0.6x paper mode: {pm / med[names[2]]:.2f}x")
    print(check(obs, N, 8))
    t = [med[f"default, {m} final moves"] for m in range(fm_n)] + [med[names[2]]]
    if len(t) >= 3:
        sweep = (t[-1] - t[1]) / (len(t) - 2)
        parts = [("filter pass (EKF, Liu-West)", t[0]), ("final resample + rescore", t[1] - t[0] - sweep),
                 (f"{fm_n} MH sweeps over the window", fm_n * sweep)]
        print("  the shipped default by stage (differences of the medians above):")
        for nm, x in parts:
            print(f"    {nm:40s} {x:8.4f} s  {100 * x / t[-1]:5.1f} %")


def _timed(fn, seed: int) -> float:  # type: ignore[no-untyped-def]
    t0 = CLOCK()
    fn(seed)
    return CLOCK() - t0


def main() -> None:
    global PATH
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="best of this many runs (the large workload: one fewer)")
    ap.add_argument("--large", type=int, default=2000, help="vehicles of the large workload")
    ap.add_argument("--numpy", action="store_true", help="run the numpy oracle of tests/reference instead")
    ap.add_argument("--no-mh", action="store_true", help="skip the slow MH-move rows")
    ap.add_argument("--wall", action="store_true", help="time wall clock instead of the process's CPU time")
    ap.add_argument("--rounds", type=int, default=21, help="alternating rounds of the side-by-side table")
    ap.add_argument("--side-by-side-only", action="store_true", help="print the side-by-side table only")
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "i80-sample",
                    help="a converted scenario for the real-data rows (default: the bundled I-80 sample)")
    a = ap.parse_args()
    global CLOCK
    CLOCK = time.perf_counter if a.wall else time.process_time
    print(cpu())
    print(f"clock: {'wall' if a.wall else 'process CPU time'}; the side-by-side table: medians of "
          f"--rounds {a.rounds} alternating rounds; the [numba]/[numpy] lines after it: best of "
          f"--repeat {a.repeat} runs ({max(1, a.repeat - 1)} for the large workload)")
    path = contextlib.nullcontext()
    if a.numpy:
        sys.path.insert(0, str(ROOT))  # tests/ is not installed
        from tests.reference.pf_numpy import numpy_path

        PATH, path = "numpy", numpy_path()
    with path:
        run_all(a)


def run_all(a: argparse.Namespace) -> None:
    """Every row of the benchmark (see the module doc)."""
    cfg = default_config()
    fm_n = cfg.n_final_moves
    shipped = {"params": cfg.params, "v_des_prior": cfg.v_des_prior, "fixed_values": dict(cfg.fixed_values)}
    if PATH == "numba":
        real = real_workload(a.scenario, 20, 51)
        if real is None:
            print(f"(no scenario at {a.scenario}: the side-by-side table runs on the synthetic workload)")
        side_by_side(workload(20, 51) if real is None else real,
                     "synthetic drivers" if real is None else f"real drivers of {a.scenario.name}", 500, a.rounds)
    if a.side_by_side_only:
        return
    for V in (20, a.large):
        rep = a.repeat if V <= 100 else max(1, a.repeat - 1)
        bench("paper (multinomial every step)", PaperModel(), V, 500, 51, rep,
              scheme="multinomial", resample_every_step=True)
        bench("default, Liu-West only", pf_model.KalmanIDMModel(**shipped), V, 500, 51, rep)
        bench(f"default as shipped (+{fm_n} final MH)", pf_model.KalmanIDMModel(**shipped),
              V, 500, 51, rep, reruns=1 + fm_n, final_moves=fm_n)
        bench("default, all 6 parameters, LW only", pf_model.KalmanIDMModel(), V, 500, 51, rep)
        real = real_workload(a.scenario, V, 51)
        if real is not None:
            bench(f"paper, real {a.scenario.name}", PaperModel(), V, 500, 51, rep, obs=real,
                  scheme="multinomial", resample_every_step=True)
            bench(f"default, Liu-West only, real {a.scenario.name}", pf_model.KalmanIDMModel(**shipped), V,
                  500, 51, rep, obs=real)
            bench(f"default as shipped, real {a.scenario.name}", pf_model.KalmanIDMModel(**shipped), V, 500,
                  51, rep, obs=real, reruns=1 + fm_n, final_moves=fm_n)
        if a.no_mh:
            continue
        bench("default, MH move x3 every resampling", pf_model.KalmanIDMModel(**shipped), V, 500, 51, rep,
              move="mh", n_moves=3)


if __name__ == "__main__":
    main()
