"""The second half of every NGSIM reader: rows in file units -> :class:`Tracks`.

Normalisation (see :mod:`sumo_pf.data.tracks`): ``s = Local_Y * 0.3048``,
``d = -Local_X * 0.3048``; ``leader_id`` from ``Preceding`` (checked: present, ahead and in
the same lane at that frame, else the nearest vehicle ahead in the lane). Known problems
handled here and reported in ``meta.notes``: vehicle ids reused within a file (split at
frame gaps), ``Preceding`` ids absent from the frame, no lengths (Coifman-Li: imputed so a
replay never overlaps), noisy speeds (optional smoothing, :mod:`sumo_pf.data.smoothing`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sumo_pf.data.readers.ngsim.clock import (common_step, global_time_frames, period_frames,
                                              refuse_clock_outliers, refuse_isolated_jumps,
                                              resample_to_grid)
from sumo_pf.data.readers.ngsim.common import FT, LOCATIONS, NGSIM_DT_MS
from sumo_pf.data.readers.ngsim.road import build_road, lane_order, refuse_lane_labels
from sumo_pf.data.smoothing import smooth as smooth_tracks
from sumo_pf.data.tracks import (NO_LEADER, Tracks, TracksMeta, drop_short_vehicles,
                                 normalise, reconcile_leaders, validate)
from sumo_pf.errors import InputError

VCLASS = {1: "motorcycle", 2: "passenger", 3: "truck"}
IMPUTED_LENGTH = 4.6  # m, cap of the imputed Coifman-Li vehicle length
IMPUTED_WIDTH = 1.8  # m
#: stated leader that is named but cannot be used: forces the same-lane fallback
_ABSENT = -2
_ID_COLUMN = "Vehicle_ID"


@dataclass(frozen=True)
class Recording:
    """What a layout module knows about its rows that the normalisation needs."""

    path: Path
    fmt: str
    source_columns: dict[str, str]  # Tracks column -> the file's name, for error messages
    location: str
    how: str  # how the location was decided
    clock: str  # "frame", "periods" or "global_time" (see .clock)
    notes: list[str] = field(default_factory=list)
    direction: str = ""  # as the file states it; else the location's


def _in_metres(raw: pd.DataFrame, notes: list[str]) -> tuple[pd.DataFrame, bool]:
    """The columns the Tracks table needs, in SI units; whether ``s`` had to be flipped."""
    has_x = "Local_X" in raw
    df = pd.DataFrame({
        "_src": raw["Vehicle_ID"].to_numpy().astype(np.int64),
        "_row": raw["_row"].to_numpy().astype(np.int64),
        "s": raw["Local_Y"].to_numpy() * FT,
        "v": raw["v_Vel"].to_numpy() * FT,
        "a": raw["v_Acc"].to_numpy() * FT,
        "source_lane": raw["Lane_ID"].to_numpy().astype(np.int64),
        "_pre": raw["Preceding"].to_numpy().astype(np.int64),
    })
    df["_has_x"] = has_x
    reversed_axis = _runs_against_local_y(raw)
    if reversed_axis:  # e.g. southbound on Peachtree: s must grow in the driving direction
        df["s"] = -df["s"]
        notes.append("vehicles drive towards decreasing Local_Y: s = -Local_Y and d = Local_X "
                     "+ const (left of these drivers is +Local_X), the left edge put half a "
                     "lane left of the leftmost lane's median position")
    if has_x:
        x = raw["Local_X"].to_numpy() * FT
        df["d"] = x if reversed_axis else -x
        df["length"] = raw["v_Length"].to_numpy() * FT
        df["width"] = raw["v_Width"].to_numpy() * FT
        cls = raw["v_Class"].to_numpy().astype(np.int64)
        df["vclass"] = pd.Series(cls).map(VCLASS).fillna("passenger").to_numpy()
        odd = int((~np.isin(cls, list(VCLASS))).sum())
        if odd:
            notes.append(f"{odd} row(s) with an unknown v_Class were taken as cars")
    else:
        df["d"] = 0.0
        df["length"] = IMPUTED_LENGTH
        df["width"] = IMPUTED_WIDTH
        df["vclass"] = "passenger"
    return df, reversed_axis


def _runs_against_local_y(raw: pd.DataFrame) -> bool:
    """Most vehicles' Local_Y decreases with Frame_ID (judged on consecutive samples)."""
    vid = raw["Vehicle_ID"].to_numpy()
    order = np.lexsort((raw["Frame_ID"].to_numpy(), vid))  # stable; no sorted copy of raw
    same = np.diff(vid[order]) == 0
    dy = np.diff(raw["Local_Y"].to_numpy()[order])[same]
    dy = dy[dy != 0]
    return bool(len(dy)) and float(np.mean(dy < 0)) > 0.5


def _on_clock(df: pd.DataFrame, raw: pd.DataFrame, clock: str, notes: list[str]) -> float:
    """Set ``frame`` on the shared clock; the time step (s)."""
    dt = NGSIM_DT_MS / 1000.0
    if clock == "frame":
        df["frame"] = raw["Frame_ID"].to_numpy().astype(np.int64)
    elif clock == "periods":
        df["frame"], n_periods, stride = period_frames(raw)
        notes.append(f"the file holds {n_periods} recording periods (Global_Time - 100 ms x "
                     f"Frame_ID takes {n_periods} values); Frame_ID is the clock within each, "
                     f"and period k (by Global_Time) starts at frame Frame_ID + k*{stride}")
    else:
        frames, step = global_time_frames(raw)
        df["frame"] = frames
        dt = step / 1000.0
        notes.append(f"Frame_ID is not a shared clock in this file (Global_Time - 100 ms x "
                     f"Frame_ID varies); Global_Time was used, dt = {dt:g} s")
    return dt


def _refuse_shared_ids(df: pd.DataFrame, k: int, path: Path) -> None:
    """Every vehicle is sampled every ``k`` frames; two samples of one id closer than that
    are two vehicles sharing the id at overlapping times. Interpolating them onto one grid
    would merge them into one zig-zag vehicle (the other silently gone): refuse instead."""
    r = df.sort_values(["_src", "frame"], kind="stable")
    src, f, rows = (r[c].to_numpy() for c in ("_src", "frame", "_row"))
    close = (src[1:] == src[:-1]) & (np.diff(f) < k)
    if close.any():
        i = int(np.flatnonzero(close)[0])
        raise InputError(f"vehicle id {src[i]} is used by two vehicles at overlapping times: "
                         f"its samples are {k} frames apart, but those on lines {rows[i]} and "
                         f"{rows[i + 1]} are {f[i + 1] - f[i]} frame(s) apart", file=path, row=int(rows[i + 1]),
                         column=_ID_COLUMN)


def _regrid(df: pd.DataFrame, dt: float, clock: str, options: dict[str, Any],
            notes: list[str], path: Path) -> tuple[pd.DataFrame, float]:
    """Vehicles sampled with their own phase put onto one grid (unless ``resample=False``)."""
    k = common_step(df) if clock != "frame" and options.get("resample", True) else None
    if k is None:
        return df, dt
    _refuse_shared_ids(df, k, path)
    df = resample_to_grid(df, k)
    dt *= k
    notes.append(f"each vehicle was sampled every {k} frames with its own phase; positions, "
                 f"speeds and accelerations were linearly interpolated onto one shared "
                 f"{dt:g} s grid (discrete columns from the nearer sample)")
    return df, dt


def _keep_requested(df: pd.DataFrame, path: Path, options: dict[str, Any],
                    notes: list[str]) -> pd.DataFrame:
    """The ``time_range`` cut on the final clock, then vehicles seen too briefly dropped."""
    tr = options.get("time_range")
    if tr is not None:
        t = df["time"].to_numpy()
        df = df[(t >= float(tr[0]) - 1e-9) & (t <= float(tr[1]) + 1e-9)].reset_index(drop=True)
        notes.append(f"kept time range {float(tr[0]):g}-{float(tr[1]):g} s")
        if df.empty:
            raise InputError(f"no rows in time_range {tuple(tr)} s", file=path)
    df, short = drop_short_vehicles(df, int(options.get("min_frames") or 2))
    notes += short
    if df.empty:
        raise InputError("no vehicle is left after dropping vehicles seen in fewer than 2 frames",
                         file=path)
    return df


def _smoothed(df: pd.DataFrame, dt: float, options: dict[str, Any],
              notes: list[str]) -> pd.DataFrame:
    method = options.get("smooth")
    if not method:
        notes.append("speeds and accelerations are the data's own (noisy; smooth= not applied)")
        return df
    df = smooth_tracks(df, method, dt, options.get("smooth_window_s"))
    win = options.get("smooth_window_s")
    notes.append(f"positions smoothed ({method}{'' if win is None else f', window {win} s'}); "
                 "v and a re-derived from them by central differences")
    return df


def to_tracks(raw: pd.DataFrame, rec: Recording, options: dict[str, Any]) -> Tracks:
    """Rows as read (file units, ``_row`` = physical line) -> a validated Tracks.

    ``raw`` is consumed: emptied once its values are converted, because the caller's
    reference would otherwise hold the file's rows through the rest of the conversion
    (a third of a whole recording's peak memory)."""
    header = rec.fmt != "ngsim"
    refuse_clock_outliers(raw, rec.path, "Global_Time" if header else "4 (Global_Time)")
    refuse_lane_labels(raw, rec.path, rec.location, "Lane_ID" if header else "14 (Lane_ID)")
    if "Global_Time" in raw:  # ms
        refuse_isolated_jumps(raw, rec.path, "Global_Time",
                              "Global_Time" if header else "4 (Global_Time)", 1000.0)
    else:  # Coifman-Li: Frame_ID (0.1 s) is the time column
        refuse_isolated_jumps(raw, rec.path, "Frame_ID", "Frame_ID", 10.0)
    notes = rec.notes
    has_x = "Local_X" in raw
    df, reversed_axis = _in_metres(raw, notes)
    dt = _on_clock(df, raw, rec.clock, notes)
    for col in list(raw.columns):  # see the docstring
        del raw[col]
    # validation of the values as read, before anything is derived from them
    validate(df.assign(vehicle_id=df["_src"], source_id=df["_src"], time=df["frame"] * dt),
             rec.path, rows=df["_row"].to_numpy(), source_columns=rec.source_columns,
             allow_implausible=bool(options.get("allow_implausible")))
    df, dt = _regrid(df, dt, rec.clock, options, notes, rec.path)
    max_gap = max(1, int(round(float(options.get("max_gap_s") or 1.0) / dt)))
    df, split_notes = _split_reused_ids(df, max_gap, rec.path)
    notes += split_notes
    df["time"] = df["frame"] * dt
    df["source_id"] = df["_src"]
    df["leader_id"] = NO_LEADER
    df = _keep_requested(df, rec.path, options, notes)
    # lanes and the road
    order, kinds, lane_notes = lane_order(df, rec.location)
    notes += lane_notes
    road, index, shift, road_notes = build_road(df, order, kinds, has_x, not reversed_axis,
                                                rec.location)
    notes += road_notes
    df["d"] = df["d"] - shift
    df["lane"] = df["source_lane"].map(index).to_numpy().astype(np.int64)
    if not has_x:
        centre = {l.index: 0.5 * (l.d_left + l.d_right) for l in road.lanes}
        df["d"] = df["lane"].map(centre).to_numpy()
    # smoothing (optional), then leaders on the final positions
    df = _smoothed(df, dt, options, notes)
    stated, lead_notes = _stated_leaders(df)
    leaders, rec_notes = reconcile_leaders(df, stated)
    df["leader_id"] = leaders
    notes += rec_notes + lead_notes
    if not has_x:
        df["length"] = _impute_lengths(df)
        notes.append(f"no vehicle lengths in the data: each imputed as min({IMPUTED_LENGTH} m, "
                     "0.9 x its smallest front-to-front spacing to a follower) so the replay "
                     f"never overlaps vehicles that did not collide; width {IMPUTED_WIDTH} m")
        road = build_road(df, order, kinds, has_x, not reversed_axis, rec.location)[0]
    info = LOCATIONS.get(rec.location, {})
    notes.insert(0, f"location {rec.location or 'unknown'} decided from {rec.how}")
    meta = TracksMeta(dt=dt, dataset="ngsim", location=rec.location,
                      direction=str(rec.direction or info.get("direction", "")),
                      source_files=(str(rec.path),), notes=tuple(notes))
    return Tracks(df=normalise(df), meta=meta, road=road, extra={"format": rec.fmt})


def _split_reused_ids(df: pd.DataFrame, max_gap_frames: int, path: Path
                      ) -> tuple[pd.DataFrame, list[str]]:
    """One Tracks vehicle per run of a source id without a gap > ``max_gap_frames``: NGSIM
    reuses ids within a file. The first run keeps the source id; later runs get
    ``source_id + k * stride`` (stride a power of ten above every id)."""
    df = df.sort_values(["_src", "frame"], kind="stable").reset_index(drop=True)
    src = df["_src"].to_numpy()
    f = df["frame"].to_numpy()
    new = np.ones(len(df), dtype=bool)
    new[1:] = (src[1:] != src[:-1]) | (f[1:] - f[:-1] > max_gap_frames)
    first_of_src = np.ones(len(df), dtype=bool)
    first_of_src[1:] = src[1:] != src[:-1]
    run = np.cumsum(new)
    run_of_src_start = np.maximum.accumulate(np.where(first_of_src, run, 0))
    k = run - run_of_src_start  # 0 for the first run of each source id
    stride = 10 ** max(6, len(str(int(src.max()))) + 1)
    if int(k.max()) and int(src.max()) + int(k.max()) * stride > 2 ** 63 - 1:
        i = int(np.argmax(k))
        raise InputError(f"vehicle id {src[i]} is reused within the file, and the split ids "
                         f"(id + k*{stride}) would not fit in 64 bits", file=path,
                         row=int(df["_row"].iloc[i]), column=_ID_COLUMN)
    df["vehicle_id"] = src + k * stride
    notes = []
    n_split = int(np.unique(src[k > 0]).size)
    if n_split:
        notes.append(f"{n_split} vehicle id(s) reused within the file (frame gap > "
                     f"{max_gap_frames} frames) were split into separate vehicles; "
                     f"later ones got id + k*{stride}; source_id keeps the original")
    return df, notes


def _stated_leaders(df: pd.DataFrame) -> tuple[np.ndarray, list[str]]:
    """Preceding (a source id) -> Tracks vehicle id at that frame; named but absent, or in
    another lane, becomes a marker that :func:`reconcile_leaders` replaces."""
    key = pd.MultiIndex.from_arrays([df["_src"].to_numpy(), df["frame"].to_numpy()])
    first = ~key.duplicated()
    # positions, not a reindex: a reindex with misses turns the ids into float64
    pre = df["_pre"].to_numpy()
    pos = key[first].get_indexer(pd.MultiIndex.from_arrays([pre, df["frame"].to_numpy()]))
    hit = np.maximum(pos, 0)
    vid = df["vehicle_id"].to_numpy()[first][hit]
    lane = df["lane"].to_numpy()[first][hit]
    named = pre > 0
    found = named & (pos >= 0)
    same_lane = found & (lane == df["lane"].to_numpy())
    out = np.full(len(df), NO_LEADER, dtype=np.int64)
    out[named] = _ABSENT
    out[same_lane] = vid[same_lane]
    notes = []
    other = int((found & ~same_lane).sum())
    if other:
        notes.append(f"(of those, {other} row(s) name a Preceding vehicle that is in another "
                     "lane at that frame)")
    return out, notes


def _impute_lengths(df: pd.DataFrame) -> np.ndarray:
    """Per vehicle: min(4.6 m, 0.9 x the smallest front-to-front spacing to any follower
    that has it as leader), so a replay never overlaps two vehicles that did not collide."""
    lead = df["leader_id"].to_numpy()
    has = lead != NO_LEADER
    key = pd.MultiIndex.from_arrays([df["vehicle_id"].to_numpy(), df["frame"].to_numpy()])
    s_of = pd.Series(df["s"].to_numpy(), index=key)
    s_lead = s_of.reindex(pd.MultiIndex.from_arrays([lead[has], df["frame"].to_numpy()[has]]))
    spacing = pd.Series(s_lead.to_numpy() - df["s"].to_numpy()[has], index=lead[has])
    min_sp = spacing.groupby(level=0).min()
    cap = np.minimum(IMPUTED_LENGTH, 0.9 * min_sp)
    return pd.Series(df["vehicle_id"].to_numpy()).map(cap).fillna(IMPUTED_LENGTH).to_numpy()
