"""Generate a small SYNTHETIC recording in the highD file layout (never real highD data:
its licence forbids redistribution). Written into a tmp folder at test time.

Kinematics: per lane a platoon follows Newell's rule (each follower repeats its leader's
path ``TAU`` s later and ``DELTA`` m behind), so there is car following but never an
overlap; the leader's speed oscillates gently. One car in direction 2 changes from the
middle lane to the left lane. Both directions, 3 lanes each, cars and trucks.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

RATE = 25
ROAD_LENGTH = 400.0
UPPER = (8.5, 12.2, 15.9, 19.6)     # direction 1 (toward -x); leftmost lane at y 15.9..19.6
LOWER = (22.0, 25.7, 29.4, 33.1)    # direction 2 (toward +x); leftmost lane at y 22.0..25.7
UPPER_LANE_IDS = (2, 3, 4)          # highD numbers lanes from the top of the image
LOWER_LANE_IDS = (6, 7, 8)
TAU, DELTA = 1.2, 8.0
DURATION = 24.0
LC_START, LC_DURATION = 8.0, 4.0    # the lane change (direction 2, vehicle LC_VEHICLE)

TRACK_COLUMNS = ["frame", "id", "x", "y", "width", "height", "xVelocity", "yVelocity",
                 "xAcceleration", "yAcceleration", "frontSightDistance", "backSightDistance",
                 "dhw", "thw", "ttc", "precedingXVelocity", "precedingId", "followingId",
                 "leftPrecedingId", "leftAlongsideId", "leftFollowingId", "rightPrecedingId",
                 "rightAlongsideId", "rightFollowingId", "laneId"]


def _vehicles(n_vehicles: int, rng: np.random.Generator) -> list[dict]:
    """Vehicle plan: direction, lane (0 = top of that half), position in platoon, size."""
    plan = []
    for i in range(n_vehicles):
        direction = 1 + (i % 2)
        lane = (i // 2) % 3
        rank = i // 6
        truck = lane == (2 if direction == 2 else 0) and rank % 2 == 1  # trucks keep right
        plan.append(dict(direction=direction, lane=lane, rank=rank, truck=truck,
                         length=float(rng.uniform(14, 17) if truck else rng.uniform(4.2, 5.0)),
                         width=float(2.5 if truck else rng.uniform(1.7, 2.0))))
    return plan


def write_highd_recording(folder: str | Path, recording_id: int = 1, n_vehicles: int = 18,
                          seed: int = 0) -> Path:
    """Write ``NN_tracks.csv``, ``NN_tracksMeta.csv``, ``NN_recordingMeta.csv`` into
    ``folder``; return the tracks file. Vehicle ``LC_VEHICLE`` (if generated) changes lane."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    t = np.arange(int(DURATION * RATE)) / RATE
    plan = _vehicles(n_vehicles, rng)
    # lane leaders' driving-direction position u(t) (u = 0 at the entry of the image)
    base = {}
    for direction in (1, 2):
        for lane in range(3):
            v0 = (28.0 - 3.0 * lane if direction == 2 else 22.0 + 3.0 * lane) + rng.uniform(-1, 1)
            amp, om = rng.uniform(0.5, 1.5), rng.uniform(0.3, 0.6)
            v = v0 + amp * np.sin(om * t)
            a = amp * om * np.cos(om * t)
            u = 60.0 + v0 * t - amp / om * (np.cos(om * t) - 1)
            base[direction, lane] = (u, v, a)
    rows = []
    meta = []
    for vid, p in enumerate(plan, start=1):
        u0, v0, a0 = base[p["direction"], p["lane"]]
        lag = int(round(p["rank"] * TAU * RATE))
        changer = p["direction"] == 2 and p["lane"] == 1 and p["rank"] == 0
        if changer:  # drives like the left lane, half-way between its first two vehicles
            u0, v0, a0 = base[2, 0]
            lag = int(round(TAU / 2 * RATE))
        # follower repeats the leader's trajectory lag frames later, DELTA m (+ lengths) behind
        k = np.arange(len(t)) - lag
        idx = np.clip(k, 0, None)
        before = k < 0  # before the leader's first sample: constant speed backwards
        u = u0[idx] + np.where(before, v0[0] * k / RATE, 0.0) - (p["rank"] + 0.5 * changer) * (DELTA + 16.0)
        v, a = v0[idx], np.where(before, 0.0, a0[idx])
        marks = LOWER if p["direction"] == 2 else UPPER
        centre = (marks[p["lane"]] + marks[p["lane"] + 1]) / 2
        yc = np.full(len(t), centre)
        if changer:
            # lane change from the middle lane to the left lane (smaller y) with a cosine blend
            target = (marks[0] + marks[1]) / 2
            f = np.clip((t - LC_START) / LC_DURATION, 0, 1)
            yc = centre + (target - centre) * (1 - np.cos(np.pi * f)) / 2
        L, W = p["length"], p["width"]
        if p["direction"] == 2:
            x = u - L            # upper-left corner = rear edge
            xv, xa = v, a
        else:
            x = ROAD_LENGTH - u  # front edge is the left edge
            xv, xa = -v, -a
        y = yc - W / 2
        yv = np.gradient(yc, 1 / RATE)
        inside = (x >= 0) & (x + L <= ROAD_LENGTH)
        frames = np.flatnonzero(inside) + 1
        if len(frames) < 2:
            continue
        sel = inside
        lanes_ids = LOWER_LANE_IDS if p["direction"] == 2 else UPPER_LANE_IDS
        # laneId from the values as written (2 decimals), like highD's own labels
        yc_written = np.round(y[sel], 2) + round(W, 2) / 2
        # a centre exactly on a marking belongs to the lane on its right (as the reader does)
        lane_now = np.searchsorted(np.asarray(marks), yc_written,
                                   side="right" if p["direction"] == 2 else "left") - 1
        rows.append(pd.DataFrame({"frame": frames, "id": vid, "x": x[sel], "y": y[sel], "width": L,
                                  "height": W, "xVelocity": xv[sel], "yVelocity": yv[sel],
                                  "xAcceleration": xa[sel], "yAcceleration": 0.0,
                                  "laneId": np.asarray(lanes_ids)[np.clip(lane_now, 0, 2)],
                                  "direction": p["direction"], "u": u[sel]}))
        meta.append(dict(id=vid, width=L, height=W, initialFrame=frames[0], finalFrame=frames[-1],
                         numFrames=len(frames), **{"class": "Truck" if p["truck"] else "Car"},
                         drivingDirection=p["direction"],
                         traveledDistance=float(u[sel][-1] - u[sel][0]),
                         minXVelocity=float(np.abs(xv[sel]).min()), maxXVelocity=float(np.abs(xv[sel]).max()),
                         meanXVelocity=float(np.abs(xv[sel]).mean()), minDHW=-1, minTHW=-1, minTTC=-1,
                         numLaneChanges=int(len(np.unique(lane_now)) - 1)))
    tr = pd.concat(rows, ignore_index=True).sort_values(["frame", "id"], kind="stable")
    # precedingId: nearest vehicle ahead (larger u) in the same direction and laneId
    tr = tr.sort_values(["frame", "direction", "laneId", "u"], kind="stable").reset_index(drop=True)
    same = ((tr["frame"].shift(-1) == tr["frame"]) & (tr["laneId"].shift(-1) == tr["laneId"])).to_numpy()
    tr["precedingId"] = np.where(same, tr["id"].shift(-1).fillna(0), 0).astype(int)
    tr["followingId"] = np.where(np.roll(same, 1) & (np.arange(len(tr)) > 0), tr["id"].shift(1).fillna(0), 0).astype(int)
    tr["dhw"] = np.where(same, (tr["u"].shift(-1) - tr["u"]), 0.0)
    tr["thw"] = np.where(same, tr["dhw"] / np.abs(tr["xVelocity"]), 0.0)
    tr["ttc"] = -1.0
    tr["precedingXVelocity"] = np.where(same, tr["xVelocity"].shift(-1), 0.0)
    tr["frontSightDistance"] = np.where(tr["direction"] == 2, ROAD_LENGTH - tr["x"], tr["x"])
    tr["backSightDistance"] = ROAD_LENGTH - tr["frontSightDistance"] - tr["width"]
    for c in ("leftPrecedingId", "leftAlongsideId", "leftFollowingId", "rightPrecedingId",
              "rightAlongsideId", "rightFollowingId"):
        tr[c] = 0
    tr = tr.sort_values(["id", "frame"], kind="stable")
    nn = f"{recording_id:02d}"
    tracks_path = folder / f"{nn}_tracks.csv"
    tr[TRACK_COLUMNS].to_csv(tracks_path, index=False, float_format="%.2f")
    pd.DataFrame(meta).to_csv(folder / f"{nn}_tracksMeta.csv", index=False, float_format="%.2f")
    m = pd.DataFrame(meta)
    pd.DataFrame([dict(id=recording_id, frameRate=RATE, locationId=1, speedLimit=-1.0, month="09.2017",
                       weekDay="Tue", startTime="08:38", duration=DURATION,
                       totalDrivenDistance=float(m["traveledDistance"].sum()),
                       totalDrivenTime=float(m["numFrames"].sum() / RATE), numVehicles=len(m),
                       numCars=int((m["class"] == "Car").sum()), numTrucks=int((m["class"] == "Truck").sum()),
                       upperLaneMarkings=";".join(f"{v:.2f}" for v in UPPER),
                       lowerLaneMarkings=";".join(f"{v:.2f}" for v in LOWER))]).to_csv(
        folder / f"{nn}_recordingMeta.csv", index=False)
    return tracks_path


#: the vehicle id that changes lane (direction 2, middle lane, first of its platoon).
LC_VEHICLE = 4
