"""A Tracks table -> a highD recording (``NN_tracks.csv``, ``NN_tracksMeta.csv``,
``NN_recordingMeta.csv``) in driving direction 2 (toward +x, the lower half).

The inverse of :mod:`sumo_pf.data.readers.highd` (see its derivation): the bounding box's
upper-left corner is ``x = s - length``, ``y = m0 - d - width / 2`` with ``m0`` the
uppermost lower lane marking; ``laneId`` counts highD's way (the areas between markings
from the top: the upper direction's lanes, the median, then ours). The upper direction
gets mirror-image markings and no vehicles. The columns the reader does not use are
written as highD defines them where that is cheap (dhw, thw, precedingXVelocity, the
tracksMeta statistics) and 0 for the neighbour ids (leftPrecedingId ... rightFollowingId).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from sumo_pf.data.tracks import NO_LEADER, Tracks
from sumo_pf.data.writers.common import nearest_followers

#: y (m, image-aligned, downward) of the uppermost lower-direction marking
LOWER_TOP = 20.0
#: width of the median between the directions (m)
MEDIAN = 3.0
CLASS = {"truck": "Truck", "bus": "Truck"}
TRACK_COLUMNS = ("frame", "id", "x", "y", "width", "height", "xVelocity", "yVelocity",
                 "xAcceleration", "yAcceleration", "frontSightDistance", "backSightDistance",
                 "dhw", "thw", "ttc", "precedingXVelocity", "precedingId", "followingId",
                 "leftPrecedingId", "leftAlongsideId", "leftFollowingId", "rightPrecedingId",
                 "rightAlongsideId", "rightFollowingId", "laneId")


def markings(tracks: Tracks) -> tuple[np.ndarray, np.ndarray]:
    """(upper, lower) lane markings (m, increasing y) for the table's road."""
    lanes = sorted(tracks.road.lanes, key=lambda l: -l.index)  # leftmost first
    borders = np.array([lanes[0].d_left] + [l.d_right for l in lanes])
    lower = LOWER_TOP - (borders - borders[0])
    upper = LOWER_TOP - MEDIAN - (lower[-1] - lower)
    return upper, lower


def write_highd(tracks: Tracks, folder: str | Path, recording: int = 1) -> dict[str, Path]:
    """Write the three files of recording ``recording`` into ``folder`` (the caller makes
    the folder atomic); vehicle ids and frames must be positive (highD counts from 1)."""
    folder = Path(folder)
    df = tracks.df.sort_values(["frame", "vehicle_id"], kind="stable").reset_index(drop=True)
    if (df["vehicle_id"] <= 0).any() or (df["frame"] < 0).any():
        raise ValueError("highD ids are positive and frames non-negative")  # a caller bug
    upper, lower = markings(tracks)
    n = tracks.road.n_lanes
    s, d, v, a = (df[c].to_numpy() for c in ("s", "d", "v", "a"))
    length, width = df["length"].to_numpy(), df["width"].to_numpy()
    vid, frame, lead = (df[c].to_numpy().astype(np.int64) for c in ("vehicle_id", "frame", "leader_id"))
    key = pd.MultiIndex.from_arrays([vid, frame])
    s_of = pd.Series(s - length, index=key)  # the leader's back bumper
    v_of = pd.Series(v, index=key)
    has = lead != NO_LEADER
    idx = pd.MultiIndex.from_arrays([np.where(has, lead, -1), frame])
    back = s_of.reindex(idx).to_numpy()
    v_lead = v_of.reindex(idx).to_numpy()
    has &= np.isfinite(back)
    dhw = np.where(has, back - s, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        thw = np.where(has & (v > 0), dhw / np.where(v > 0, v, 1.0), 0.0)
        closing = v - np.where(has, v_lead, 0.0)
        ttc = np.where(has & (closing > 0), dhw / np.where(closing > 0, closing, 1.0), 0.0)
    fol = nearest_followers(lead, frame, vid, dhw, has, key)
    zero = np.zeros(len(df), dtype=np.int64)
    tr = pd.DataFrame({
        "frame": frame, "id": vid, "x": np.round(s - length, 2), "y": np.round(lower[0] - d - width / 2, 2),
        "width": np.round(length, 2), "height": np.round(width, 2), "xVelocity": np.round(v, 2),
        "yVelocity": 0.0, "xAcceleration": np.round(a, 4), "yAcceleration": 0.0,
        "frontSightDistance": np.round(tracks.road.s_max - s, 2), "backSightDistance": np.round(s - tracks.road.s_min, 2),
        "dhw": np.round(dhw, 2), "thw": np.round(thw, 2), "ttc": np.round(ttc, 2),
        "precedingXVelocity": np.round(np.where(has, v_lead, 0.0), 2),
        "precedingId": np.where(has, lead, 0), "followingId": fol,
        "leftPrecedingId": zero, "leftAlongsideId": zero, "leftFollowingId": zero,
        "rightPrecedingId": zero, "rightAlongsideId": zero, "rightFollowingId": zero,
        "laneId": len(upper) + 2 + (n - 1 - df["lane"].to_numpy().astype(np.int64))})
    tr = tr.sort_values(["id", "frame"], kind="stable")[list(TRACK_COLUMNS)]
    g = df.assign(dhw=np.where(has, dhw, np.nan), thw=np.where(has & (v > 0), thw, np.nan),
                  ttc=np.where(ttc > 0, ttc, np.nan)).groupby("vehicle_id")
    lane_changes = g["lane"].agg(lambda x: int((np.diff(x.to_numpy()) != 0).sum()))
    meta = pd.DataFrame({
        "id": g.size().index, "width": np.round(g["length"].median().to_numpy(), 2),
        "height": np.round(g["width"].median().to_numpy(), 2),
        "initialFrame": g["frame"].min().to_numpy(), "finalFrame": g["frame"].max().to_numpy(),
        "numFrames": g.size().to_numpy(),
        "class": g["vclass"].first().map(lambda c: CLASS.get(c, "Car")).to_numpy(),
        "drivingDirection": 2,
        "traveledDistance": np.round((g["s"].max() - g["s"].min()).to_numpy(), 2),
        "minXVelocity": np.round(g["v"].min().to_numpy(), 2), "maxXVelocity": np.round(g["v"].max().to_numpy(), 2),
        "meanXVelocity": np.round(g["v"].mean().to_numpy(), 2),
        "minDHW": np.round(g["dhw"].min().fillna(-1).to_numpy(), 2),
        "minTHW": np.round(g["thw"].min().fillna(-1).to_numpy(), 2),
        "minTTC": np.round(g["ttc"].min().fillna(-1).to_numpy(), 2),
        "numLaneChanges": lane_changes.to_numpy()})
    n_frames = int(df["frame"].max() - df["frame"].min() + 1)
    trucks = int((meta["class"] == "Truck").sum())
    rec = pd.DataFrame({
        "id": [recording], "frameRate": [int(round(1.0 / tracks.dt))], "locationId": [0],
        "speedLimit": [float(tracks.road.speed_limit or -1.0)], "month": ["01.2026"],
        "weekDay": ["Thursday"], "startTime": ["12:00"], "duration": [round(n_frames * tracks.dt, 2)],
        "totalDrivenDistance": [round(float(meta["traveledDistance"].sum()), 2)],
        "totalDrivenTime": [round(float(meta["numFrames"].sum() * tracks.dt), 2)],
        "numVehicles": [len(meta)], "numCars": [len(meta) - trucks], "numTrucks": [trucks],
        "upperLaneMarkings": [";".join(f"{m:.2f}" for m in upper)],
        "lowerLaneMarkings": [";".join(f"{m:.2f}" for m in lower)]})
    files = {k: folder / f"{recording:02d}_{k}.csv" for k in ("tracks", "tracksMeta", "recordingMeta")}
    for k, table in (("tracks", tr), ("tracksMeta", meta), ("recordingMeta", rec)):
        table.to_csv(files[k], index=False, lineterminator="\n")
    return files
