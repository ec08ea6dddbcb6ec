"""Cost per step of the closed loop (``sumo_pf.evaluation.prediction.predict``) beside the
bare libsumo floor.

The floor is what any controller of N vehicles must pay per step in libsumo:
simulationStep + per vehicle getPosition, getSpeed, getAcceleration, getLaneIndex,
getLeader, getSpeed(leader) and setAcceleration. Both are measured as the MARGINAL cost
of a step (difference of two horizons / difference of steps), so start-up, target choice
and output writing do not count. Goal: run <= 1.5 x floor.

    python tools/perf_cosim.py [--vehicles 20 500] [--repeat 3]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from machine import describe  # tools/machine.py (tools/ is on sys.path)
from sumo_pf.data.tracks import COLUMNS, Tracks, TracksMeta, infer_leaders, lane_road, normalise
from sumo_pf.evaluation.prediction import predict
from sumo_pf.scenario.folder import Scenario
from sumo_pf.sumo.network import write_network
from sumo_pf.sumo.session import SumoSession
from sumo_pf.sumo.state import LEADER_DIST

DT = 0.1
LANES = 5
SPACING = 30.0
SPEED = 20.0


def scene(n: int, seconds: float, folder: Path) -> Scenario:
    """n vehicles in LANES lanes, SPACING m apart, cruising at SPEED for ``seconds``."""
    per_lane = -(-n // LANES)
    s_max = per_lane * SPACING + SPEED * seconds + 200.0
    road = lane_road([(i, -3.5 * (LANES - i), -3.5 * (LANES - 1 - i)) for i in range(LANES)], 0.0, s_max)
    frames = np.arange(int(round(seconds / DT)) + 1)
    rows = []
    for k in range(n):
        lane, slot = k % LANES, k // LANES
        ln = road.lane(lane)
        rows.append(pd.DataFrame({
            "vehicle_id": k + 1, "frame": frames, "time": frames * DT,
            "s": 50.0 + slot * SPACING + SPEED * frames * DT, "d": 0.5 * (ln.d_left + ln.d_right),
            "lane": lane, "v": SPEED, "a": 0.0, "length": 4.5, "width": 1.8, "vclass": "car",
            "leader_id": -1, "source_id": k + 1, "source_lane": lane}))
    df = pd.concat(rows, ignore_index=True)[list(COLUMNS)]
    df["leader_id"] = infer_leaders(df)
    tracks = Tracks(df=normalise(df), meta=TracksMeta(dt=DT, dataset="bench"), road=road)
    info = write_network(road, folder / "bench.net.xml")
    return Scenario(dir=folder, manifest={"name": f"bench{n}", "dt": DT, "network": info.to_dict(),
                                          "files": {"net": "bench.net.xml"}}, tracks=tracks)


def run_cost(sc: Scenario, n: int, horizon: float, model: str) -> float:
    t = time.perf_counter()
    predict(sc, model, targets=n, history=0.1, horizon=horizon, t0=0.1, seed=0, progress=False)
    return time.perf_counter() - t


def floor_cost(sc: Scenario, n: int, steps: int) -> float:
    """Insert the same vehicles, then only the unavoidable calls per step."""
    tr = sc.tracks
    first = tr.df[tr.df["frame"] == 1]
    x0 = sc.network.x_start
    t = time.perf_counter()
    with SumoSession() as s:
        s.start(sc.net_file, DT)
        s.ensure_type("car", 4.5, 1.8)
        ids = [str(v) for v in first["vehicle_id"]]
        for vid, lane, pos, d in zip(ids, first["lane"], first["s"], first["d"]):
            s.add_vehicle(vid, "car", int(lane), float(pos) - x0, SPEED, x=float(pos), y=float(d))
        s.step()
        ls = s.libsumo
        v = ls.vehicle
        gp, gs, ga, gl, gld, sa = (v.getPosition, v.getSpeed, v.getAcceleration, v.getLaneIndex,
                                   v.getLeader, v.setAcceleration)
        for _ in range(steps):
            for vid in ids:
                gp(vid); gs(vid); ga(vid); gl(vid)
                res = gld(vid, LEADER_DIST)
                if res:
                    gs(res[0])
                sa(vid, 0.0, DT)
            ls.simulationStep()
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, nargs="+", default=[20, 500])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    h1, h2 = 2.0, 12.0
    steps = int(round((h2 - h1) / DT))
    # const-speed commands a = 0 like the floor (same physical scene, same SUMO work);
    # idm-default adds the model's own numpy cost and a different traffic state
    models = ("const-speed", "idm-default")
    print(f"CPU: {describe()}")
    print(f"{'vehicles':>8} {'floor ms/step':>14} " + " ".join(f"{m + ' ms/step':>22} {'ratio':>6}" for m in models))
    for n in args.vehicles:
        with tempfile.TemporaryDirectory() as tmp:
            sc = scene(n, h2 + 0.2, Path(tmp))
            fl = min(floor_cost(sc, n, int(h2 / DT)) - floor_cost(sc, n, int(h1 / DT))
                     for _ in range(args.repeat)) / steps
            cols = []
            for m in models:
                rn = min(run_cost(sc, n, h2, m) - run_cost(sc, n, h1, m)
                         for _ in range(args.repeat)) / steps
                cols.append(f"{1e3 * rn:22.3f} {rn / fl:6.2f}")
        print(f"{n:8d} {1e3 * fl:14.3f} " + " ".join(cols))


if __name__ == "__main__":
    main()
