"""Streaming vs batch: which settings give the batch drivers table bit for bit, and how far
apart the others are (the table of docs/online.md).

Data: the committed Coifman-Li cut (tests/fixtures/ngsim, I-80 16:00, frames 1000-1299,
88 drivers; evaluation data, reported, not tuned on). Every comparison is on the drivers
with a posterior in both tables: ``|d mean| / std`` per parameter is the difference of
the posterior means in units of the batch posterior std (median and 90th percentile over
drivers). The last rows put it in scale: the batch against itself with another seed.

Run: ``PYTHONPATH=. python tools/online_vs_batch.py [--particles 500] [--seeds 0,1,2]``;
output: tools/online_vs_batch.txt.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ("v_des", "tau", "d_min", "sigma")


def online(tracks, cfg, seed):
    from sumo_pf.estimation.online import OnlineEstimator, frames_of

    est = OnlineEstimator(cfg, dt=tracks.dt, seed=seed, view_end=tracks.road.s_max)
    for g in frames_of(tracks).values():
        est.update(g)
    est.finish()
    return est.drivers()


def compare(a: pd.DataFrame, b: pd.DataFrame) -> str:
    a, b = a.set_index("vehicle_id"), b.set_index("vehicle_id")
    same = a.equals(b)
    both = a.index[a["v_des_mean"].notna() & b["v_des_mean"].notna()]
    parts = []
    for p in PARAMS:
        d = (np.abs(a.loc[both, f"{p}_mean"] - b.loc[both, f"{p}_mean"]) / b.loc[both, f"{p}_std"]).to_numpy()
        parts.append(f"{np.median(d):.2f} / {np.quantile(d, 0.9):.2f}")
    agree = float((a.loc[both, "estimable"] == b.loc[both, "estimable"]).mean())
    return f"| {'yes' if same else 'no'} | " + " | ".join(parts) + f" | {agree:.2f} |"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=500)
    ap.add_argument("--seeds", default="0,1,2")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    import sumo_pf
    from sumo_pf.estimation.online import estimate_by_vehicle
    from sumo_pf.estimation.pf.estimate import estimate
    from sumo_pf.estimation.pf.observations import from_tracks

    tracks = sumo_pf.read(ROOT / "tests/fixtures/ngsim/i80_coifman-li_frames1000-1299.csv")
    obs = from_tracks(tracks, *tracks.frames)
    df = tracks.df.copy()
    df["s"] = df["s"] + np.random.default_rng(0).normal(0.0, 0.15, len(df))
    noisy = sumo_pf.Tracks(df=df, meta=tracks.meta, road=tracks.road)
    noisy_obs = from_tracks(noisy, *noisy.frames)
    n = args.particles
    base = sumo_pf.default_config(n_particles=n)
    rows = [
        ("final_moves=0, meas_std=0.3", "per-vehicle streams, same settings",
         base.with_(final_moves=0, meas_std=0.3), base.with_(final_moves=0, meas_std=0.3), "vehicle"),
        ("final_moves=0, meas_std=auto", "per-vehicle streams, same settings",
         base.with_(final_moves=0), base.with_(final_moves=0), "vehicle"),
        ("final_moves=0, meas_std=0.3", "per-vehicle streams, final_moves=3",
         base.with_(final_moves=0, meas_std=0.3), base.with_(meas_std=0.3), "vehicle"),
        ("the default", "per-vehicle streams, the default", base, base, "vehicle"),
        ("the default", "`sumo_pf.estimate` (block streams), the default", base, base, "window"),
    ]
    lines = [f"drivers: {obs.n_vehicles}, frames: {obs.n_frames}, particles: {n}, seeds: {args.seeds}",
             "", "| online | batch | bit-equal | " + " | ".join(f"{p} \\|d mean\\|/std med / p90" for p in PARAMS)
             + " | estimable agrees |", "| --- | --- | --- |" + " ---: |" * (len(PARAMS) + 1)]
    for seed in (int(s) for s in args.seeds.split(",")):
        for on_label, b_label, on_cfg, b_cfg, streams in rows:
            got = online(tracks, on_cfg, seed)
            ref = (estimate_by_vehicle(obs, b_cfg, seed=seed).drivers if streams == "vehicle"
                   else estimate(tracks, config=b_cfg, seed=seed).drivers)
            lines.append(f"| {on_label} (seed {seed}) | {b_label} " + compare(got, ref))
            print(lines[-1], flush=True)
        # meas_std=auto where it matters: positions with white noise (the cut is smoothed,
        # so every driver's noise is at the floor and the rows above cannot differ)
        got = online(noisy, base.with_(final_moves=0), seed)
        ref = estimate_by_vehicle(noisy_obs, base.with_(final_moves=0), seed=seed).drivers
        lines.append(f"| final_moves=0, meas_std=auto, positions + N(0, 0.15 m) (seed {seed}) | "
                     f"per-vehicle streams, same settings " + compare(got, ref))
        print(lines[-1], flush=True)
        a = estimate(tracks, config=base, seed=seed).drivers
        b = estimate(tracks, config=base, seed=seed + 100).drivers
        lines.append(f"| (batch, seed {seed + 100}) | `sumo_pf.estimate`, seed {seed} " + compare(b, a))
        print(lines[-1], flush=True)
    (ROOT / "tools" / "online_vs_batch.txt").write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
