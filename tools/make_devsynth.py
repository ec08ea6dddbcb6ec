"""The whole-scene development set ``devsynth``: synthetic camera views with known drivers.

Why: the prediction defaults (driver memory, the lateral model, the out-of-view rule) act on
whole scenes - leaders entering and leaving a short view, lane changes, video-like position
errors - and the only development data of real drivers are car-following pairs (no lateral
positions, no missing leaders). So this script makes scenes that have all of it, from
declared seeds (``sumo_pf.data.split.DEVSYNTH_SEEDS``, within the development generator
seeds), and ``tools/tune_scene.py`` chooses on them.

The settings below were fixed BEFORE any result on these scenes was looked at:

- ``sumo-pf synth``'s generator (:mod:`sumo_pf.sumo.synth`): 5 lanes of 12 ft, a recorded
  view of 200 m (US-101's CommonRoad scenes are ~200 m long; I-80's camera 84 m) with 300 m
  of road and traffic beyond it that is NOT in the file (``lead_out``: leaders leave the view
  and vehicles arrive from outside it, as behind a camera), 2,000 veh/h/lane offered (near
  the IDM drivers' capacity: waves, braking and accelerating drivers, not only free flow),
  150 s recorded per seed, dt 0.1 s (NGSIM's 10 Hz); per-vehicle IDM parameters from the
  synth population, LC2013 lane changes, and driver memory: AR(1) acceleration noise with
  rho ~ U(0, 0.95) per vehicle (the development pairs prefer memory, tools/tune_memory.txt;
  rho near 0 keeps nearly memoryless drivers in the mix).
- Lane changes: SUMO's are instantaneous; here each one is a lateral manoeuvre of
  U(3, 5) s (a raised-cosine profile centred on SUMO's switch, shortened where two changes
  are closer), as NGSIM's take 3-5 s.
- Measurement noise like video tracking (NGSIM's position errors are correlated in time, not
  white): on s, white N(0, 0.10 m) plus an AR(1) error of std 0.40 m and time constant 2 s;
  on d, white N(0, 0.05 m) plus AR(1) std 0.15 m, 2 s; the speed column carries the
  correlated error's central-difference derivative (speeds derived from video positions),
  the acceleration column stays as simulated.

The second set, ``devsynth-lc`` (``--set devsynth-lc``, seeds
:data:`sumo_pf.data.split.DEVSYNTH_LC_SEEDS`), is a development set WITH lane changes, for
the lateral model (``tools/tune_lateral_scene.py``): on ``devsynth`` none of the 144 tuning
targets changed lanes, so no lateral model could differ there. Its settings were fixed
before any model was run on it, from the lane-change COUNT only (checked on 60-120 s trial
runs of seed 44-45, no prediction made), aiming at NGSIM's rate: US-101's benchmark targets
change lanes in 11 of 159 five-second horizons (0.07), I-80's in 2 of 55 (0.04):

- everything as ``devsynth`` above (road, view, lead-out, dt, memory, the U(3, 5) s
  manoeuvres, the measurement noise), except
- 1,600 veh/h/lane offered instead of 2,000 (below capacity, so lanes differ in speed and
  overtaking pays; the trial runs gave ~0.04 changes per vehicle and 5 s at 1,800 and
  ~0.06 at 1,600),
- a recorded view of 400 m instead of 200 m: below capacity vehicles drive ~23 m/s, and
  a target must stay in the view over 3 s of history + 5 s of horizon; a one-scenario
  timing run on the 200 m view found 2 eligible targets per scenario (the view length was
  changed for that count, before the full run; the timing run's 2 targets decided nothing),
- LC2013 parameters drawn per driver (:attr:`sumo_pf.sumo.synth.SynthSpec.lc_params`):
  lcSpeedGain ~ U(1, 20) (SUMO's default 1; devsynth's fixed 5), lcAssertive ~ U(1, 5)
  (accepts shorter gaps), lcKeepRight ~ U(0, 1) (devsynth's 0.5): drivers differ in how
  eagerly they overtake and return, as real ones do.

Usage (writes ``devsynth-sNN.txt`` (``devsynth-lc-sNN.txt``) NGSIM files and
``truth/<same stem>.csv`` into OUT; ``sumo-pf bench --dataset devsynth=OUT`` converts them):

    python tools/make_devsynth.py --out /tmp/devsynth
    python tools/make_devsynth.py --set devsynth-lc --out /tmp/devsynth-lc
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np

from sumo_pf.atomic import Outputs
from sumo_pf.data.split import DEVSYNTH_LC_SEEDS, DEVSYNTH_SEEDS
from sumo_pf.data.writers.ngsim import write_ngsim
from sumo_pf.sumo.synth import SynthSpec, simulate

#: the generator's settings (declared before any result; see the module docstring)
SPEC = dict(lanes=5, length=200.0, duration=150.0, flow=2000.0, dt=0.1, meas_std=0.0,
            meas_std_d=0.0, lead_out=300.0, rho=(0.0, 0.95))
#: devsynth-lc: as SPEC, below capacity and with LC2013 parameters per driver (docstring)
SPEC_LC = dict(SPEC, flow=1600.0, length=400.0, lc_params=(("lcSpeedGain", 1.0, 20.0),
                                             ("lcAssertive", 1.0, 5.0),
                                             ("lcKeepRight", 0.0, 1.0)))
#: the sets: name -> (seeds, generator settings)
SETS = {"devsynth": (DEVSYNTH_SEEDS, SPEC), "devsynth-lc": (DEVSYNTH_LC_SEEDS, SPEC_LC)}
LC_DURATION = (3.0, 5.0)  # s, uniform per lane change
NOISE_S = (0.10, 0.40, 2.0)  # white std, AR(1) std (m), AR(1) time constant (s)
NOISE_D = (0.05, 0.15, 2.0)


def _ar1(rng: np.random.Generator, n: int, std: float, tc: float, dt: float) -> np.ndarray:
    """A stationary AR(1) sequence of ``n`` steps with marginal ``std`` and time constant ``tc``."""
    r = np.exp(-dt / tc)
    z = rng.standard_normal(n)
    out = np.empty(n)
    out[0] = std * z[0]
    q = std * np.sqrt(1.0 - r * r)
    for k in range(1, n):
        out[k] = r * out[k - 1] + q * z[k]
    return out


def smooth_lane_changes(d: np.ndarray, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Each jump of one vehicle's lateral position becomes a raised-cosine manoeuvre of
    U(LC_DURATION) s centred on the jump (at most the time to the neighbouring jumps)."""
    d = d.copy()
    jumps = np.flatnonzero(np.abs(np.diff(d)) > 1.0) + 1  # first frame in the new lane
    if not len(jumps):
        return d
    base = d.copy()
    tj = t[jumps] - 0.5 * (t[1] - t[0])  # the switch, between the two frames
    for i, j in enumerate(jumps):
        half = 0.5 * rng.uniform(*LC_DURATION)
        if i > 0:
            half = min(half, 0.5 * (tj[i] - tj[i - 1]))
        if i + 1 < len(jumps):
            half = min(half, 0.5 * (tj[i + 1] - tj[i]))
        before, after = base[j - 1], base[j]
        m = (t >= tj[i] - half) & (t <= tj[i] + half)
        u = (t[m] - (tj[i] - half)) / (2 * half)
        d[m] = before + (after - before) * 0.5 * (1 - np.cos(np.pi * u))
    return d


def make(seed: int, settings: dict | None = None):
    """(tracks with the manoeuvres and the measurement noise, truth table) of one seed
    (``settings``: :data:`SPEC` unless given, e.g. :data:`SPEC_LC`)."""
    spec = SynthSpec(seed=seed, **(SPEC if settings is None else settings))
    tracks, truth = simulate(spec)
    df = tracks.df.sort_values(["vehicle_id", "frame"], kind="stable").reset_index(drop=True)
    rng = np.random.default_rng([seed, 10])
    s, d, v = (df[c].to_numpy(dtype=float).copy() for c in ("s", "d", "v"))
    t = df["time"].to_numpy(dtype=float)
    dt = spec.dt
    for _, idx in df.groupby("vehicle_id", sort=True).indices.items():
        idx = np.sort(idx)
        n = len(idx)
        d[idx] = smooth_lane_changes(d[idx], t[idx], rng)
        es = _ar1(rng, n, NOISE_S[1], NOISE_S[2], dt)
        ed = _ar1(rng, n, NOISE_D[1], NOISE_D[2], dt)
        s[idx] += es + NOISE_S[0] * rng.standard_normal(n)
        d[idx] += ed + NOISE_D[0] * rng.standard_normal(n)
        if n >= 3:
            v[idx] = np.maximum(0.0, v[idx] + np.gradient(es, dt))
    df["s"], df["d"], df["v"] = s, d, v
    meta = tracks.meta
    meta = type(meta)(**{**asdict(meta), "notes": meta.notes + (
        f"devsynth: lane changes U{LC_DURATION} s, noise s {NOISE_S}, d {NOISE_D}",)})
    return type(tracks)(df=df, meta=meta, road=tracks.road), truth, spec


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--set", choices=sorted(SETS), default="devsynth", dest="which",
                    help="which development set (default devsynth)")
    ap.add_argument("--force", action="store_true")
    args = ap.parse_args(argv)
    seeds, settings = SETS[args.which]
    (args.out / "truth").mkdir(parents=True, exist_ok=True)
    for seed in seeds:
        tracks, truth, spec = make(seed, settings)
        stem = f"{args.which}-s{seed:02d}"
        with Outputs(args.force) as out:
            ids = write_ngsim(tracks, out.file(args.out / f"{stem}.txt"), seed=seed)
            truth = truth.merge(ids, on="vehicle_id", how="left")
            truth.to_csv(out.file(args.out / "truth" / f"{stem}.csv"), index=False,
                         float_format="%.6f", lineterminator="\n")
        lc = int(truth["lane_changes"].sum())
        print(f"seed {seed}: {len(truth)} vehicles, {len(tracks.df)} rows, {lc} lane changes; "
              f"spec {asdict(spec)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
