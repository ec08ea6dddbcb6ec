"""A Tracks table -> a raw NGSIM ``trajectories-*.txt`` (18 columns, feet, no header).

The inverse of :mod:`sumo_pf.data.readers.ngsim.raw` + ``normalise``: ``Local_Y = s / ft``
(front bumper), ``Local_X = -d / ft`` (lateral centre, from the left edge), ``Lane_ID`` 1 =
leftmost (= the highest SUMO index), ``Global_Time`` in ms since 1970 at 10 Hz. ``Global_X``
/ ``Global_Y`` are ``Local_*`` shifted to a made-up origin (1e6 ft, 1e6 ft) that is no real
study area, so the reader orders the lanes from the data. ``Preceding`` / ``Following``
are the stated leader / follower (0 = none), ``Space_Headway`` front to front in ft,
``Time_Headway`` in s (9999.99 when stopped, as in the real files).

``quirks=True`` adds three problems of the real files, each one the readers repair:
vehicle ids reused (an id is handed out again once its holder has been gone
:data:`REUSE_GAP_FRAMES` frames), ``Frame_ID`` not a clock (counted per vehicle id from
its first row) and ``Preceding`` ids absent from their frame (a fraction
:data:`ABSENT_SHARE` of the rows that name a leader name a vehicle that does not exist).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from sumo_pf.data.readers.ngsim.common import FT, NGSIM_DT_MS
from sumo_pf.data.tracks import NO_LEADER, Tracks
from sumo_pf.data.writers.common import nearest_followers
from sumo_pf.errors import InputError

#: ms since 1970 of frame 0 (a weekday afternoon in 2005, like the real files)
T0_MS = 1_113_433_135_300
#: the made-up State-Plane origin (ft): outside every study area the reader knows
ORIGIN_FT = 1.0e6
#: an id is handed out again only after its holder has been gone this long (10 s): far
#: more than the reader's 1 s gap that splits a reused id
REUSE_GAP_FRAMES = 100
#: share of the leader-naming rows whose Preceding names an absent vehicle (quirks)
ABSENT_SHARE = 0.02
VCLASS_CODE = {"motorcycle": 1, "passenger": 2, "truck": 3}
#: decimals per column, as in the real files
_DECIMALS = {"Local_X": 3, "Local_Y": 3, "Global_X": 3, "Global_Y": 3, "v_Length": 1,
             "v_Width": 1, "v_Vel": 2, "v_Acc": 2, "Space_Headway": 2, "Time_Headway": 2}


def file_ids(df: pd.DataFrame, reuse: bool) -> pd.DataFrame:
    """Per Tracks vehicle: its ``file_id`` in the written file and ``read_id``, the id the
    NGSIM reader gives it back (the first holder of a file id keeps it; the k-th later one
    gets ``file_id + k * stride``, see ``normalise._split_reused_ids``)."""
    span = df.groupby("vehicle_id")["frame"].agg(["min", "max"]).sort_values(["min"], kind="stable")
    vids = span.index.to_numpy()
    if not reuse:
        ids = pd.DataFrame({"vehicle_id": vids, "file_id": vids, "read_id": vids})
        return ids.sort_values("vehicle_id").reset_index(drop=True)
    free_at: list[int] = []  # per file id (index + 1): first frame it may be used again
    fid = np.empty(len(vids), dtype=np.int64)
    for k, (f0, f1) in enumerate(zip(span["min"].to_numpy(), span["max"].to_numpy())):
        for j, t in enumerate(free_at):
            if t <= f0:
                break
        else:
            j = len(free_at)
            free_at.append(0)
        free_at[j] = int(f1) + REUSE_GAP_FRAMES
        fid[k] = j + 1
    occurrence = pd.Series(fid).groupby(fid).cumcount().to_numpy()
    stride = 10 ** max(6, len(str(int(fid.max()))) + 1)
    ids = pd.DataFrame({"vehicle_id": vids, "file_id": fid, "read_id": fid + occurrence * stride})
    return ids.sort_values("vehicle_id").reset_index(drop=True)


def ngsim_rows(tracks: Tracks, quirks: bool = False, seed: int = 0) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(the 18 columns in file units, in file order; the id table of :func:`file_ids`)."""
    if abs(tracks.dt * 1000 - NGSIM_DT_MS) > 1e-9:
        raise InputError(f"an NGSIM file is sampled at 10 Hz; this table has dt = {tracks.dt:g} s")
    df = tracks.df
    ids = file_ids(df, reuse=quirks)
    fid_of = pd.Series(ids["file_id"].to_numpy(), index=ids["vehicle_id"].to_numpy())
    fid = fid_of.reindex(df["vehicle_id"].to_numpy()).to_numpy()
    order = np.lexsort((df["frame"].to_numpy(), fid))
    df = df.iloc[order].reset_index(drop=True)
    fid = fid[order]
    frame = df["frame"].to_numpy().astype(np.int64)
    n_lanes = tracks.road.n_lanes
    # stated leader -> its file id; follower = the nearest vehicle that names me as leader
    lead = df["leader_id"].to_numpy()
    key = pd.MultiIndex.from_arrays([df["vehicle_id"].to_numpy(), frame])
    s_of = pd.Series(df["s"].to_numpy(), index=key)
    has = lead != NO_LEADER
    s_lead = np.full(len(df), np.nan)
    s_lead[has] = s_of.reindex(pd.MultiIndex.from_arrays([lead[has], frame[has]])).to_numpy()
    has &= np.isfinite(s_lead)
    pre = np.zeros(len(df), dtype=np.int64)
    pre[has] = fid_of.reindex(lead[has]).to_numpy()
    spacing = np.where(has, s_lead - df["s"].to_numpy(), 0.0)
    fol = nearest_followers(lead, frame, fid, spacing, has, key)
    if quirks:
        rng = np.random.default_rng(seed)
        absent = has & (rng.random(len(df)) < ABSENT_SHARE)
        pre[absent] = int(fid.max()) + 1  # no vehicle has this id
    v = df["v"].to_numpy()
    if quirks:  # Frame_ID counted per file id from its first row: not a shared clock
        first = pd.Series(frame).groupby(fid).transform("min").to_numpy()
        frame_id = frame - first + 1
    else:
        frame_id = frame
    total = pd.Series(fid).groupby(fid).transform("size").to_numpy()
    local_x = -df["d"].to_numpy() / FT
    local_y = df["s"].to_numpy() / FT
    with np.errstate(divide="ignore", invalid="ignore"):
        headway = np.where(has & (v > 0), spacing / np.where(v > 0, v, 1.0), np.where(has, 9999.99, 0.0))
    out = pd.DataFrame({
        "Vehicle_ID": fid, "Frame_ID": frame_id, "Total_Frames": total,
        "Global_Time": T0_MS + NGSIM_DT_MS * frame, "Local_X": local_x, "Local_Y": local_y,
        "Global_X": ORIGIN_FT + local_x, "Global_Y": ORIGIN_FT + local_y,
        "v_Length": df["length"].to_numpy() / FT, "v_Width": df["width"].to_numpy() / FT,
        "v_Class": df["vclass"].map(VCLASS_CODE).fillna(2).to_numpy().astype(np.int64),
        "v_Vel": v / FT, "v_Acc": df["a"].to_numpy() / FT,
        "Lane_ID": n_lanes - df["lane"].to_numpy().astype(np.int64),
        "Preceding": pre, "Following": fol, "Space_Headway": spacing / FT,
        "Time_Headway": headway})
    for c, n in _DECIMALS.items():
        out[c] = np.round(out[c].to_numpy(), n) + 0.0  # + 0.0: no "-0.0"
    return out, ids


def write_ngsim(tracks: Tracks, path: str | Path, quirks: bool = False, seed: int = 0) -> pd.DataFrame:
    """Write ``tracks`` as a raw NGSIM file at ``path`` (the caller makes it atomic);
    returns the id table (vehicle_id, file_id, read_id)."""
    out, ids = ngsim_rows(tracks, quirks, seed)
    out.to_csv(path, header=False, index=False, sep=",", lineterminator="\n")
    return ids
