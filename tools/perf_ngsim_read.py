"""Reader performance: read a ~150 MB raw NGSIM-layout file (synthetic, whitespace
separated, like the real US-101 trajectories-*.txt: ~1.2 M rows) in full and with a
time_range. Prints the CPU first: the timings mean nothing without it.

The file is generated in a temporary directory and deleted afterwards (never committed).
Usage: python tools/perf_ngsim_read.py [--rows 1200000] [--keep PATH]
"""
from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from machine import describe  # tools/machine.py (tools/ is on sys.path)
from sumo_pf.data.readers import read


def synthetic_raw(path: Path, rows: int, seed: int = 0) -> None:
    """Vehicles of 200 frames each in lanes 1-5, entering staggered, 10 Hz shared clock."""
    rng = np.random.default_rng(seed)
    per = 200
    n_veh = rows // per
    vid = np.repeat(np.arange(1, n_veh + 1), per)
    k = np.tile(np.arange(per), n_veh)
    start = np.repeat(np.arange(n_veh) * 2, per)  # one entry every 0.2 s
    frame = start + k
    lane = np.repeat(rng.integers(1, 6, n_veh), per)
    speed = np.repeat(rng.uniform(20.0, 60.0, n_veh), per)  # ft/s
    y = k * speed * 0.1
    df = pd.DataFrame({
        "id": vid, "frame": frame, "total": per, "gt": 1118846980200 + 100 * frame,
        "x": (lane - 0.5) * 12.0 + rng.normal(0, 0.3, len(vid)), "y": y,
        "gx": 6451000.0 + y, "gy": 1873000.0 + y, "len": 15.0, "wid": 6.0, "cls": 2,
        "vel": speed, "acc": 0.0, "lane": lane, "pre": 0, "fol": 0, "sh": 0.0, "th": 0.0})
    df.to_csv(path, sep=" ", header=False, index=False, float_format="%.3f")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=1_200_000)
    ap.add_argument("--keep", type=Path, help="write the synthetic file here and keep it")
    args = ap.parse_args()
    print(f"CPU: {describe()}")
    with tempfile.TemporaryDirectory() as tmp:
        path = args.keep or Path(tmp) / "trajectories-synthetic.txt"
        t0 = time.perf_counter()
        synthetic_raw(path, args.rows)
        size = path.stat().st_size / 1e6
        print(f"wrote {path.name}: {size:.0f} MB, {args.rows} rows in {time.perf_counter() - t0:.1f} s")
        for opts in ({"time_range": (300.0, 330.0)}, {}):
            t0 = time.perf_counter()
            tracks = read(path, format="ngsim", **opts)
            dt = time.perf_counter() - t0
            rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            print(f"read {opts or 'all'}: {dt:.1f} s, {len(tracks.df)} rows, "
                  f"{tracks.n_vehicles} vehicles, peak RSS so far {rss:.0f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
