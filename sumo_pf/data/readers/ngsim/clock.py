"""The NGSIM clock: ``Frame_ID`` is not always a shared clock, and this repairs it.

Known problems in real files: ``Frame_ID`` renumbered per vehicle (use ``Global_Time``),
several recording periods in one file (the export's Peachtree rows: shift each period onto
one clock), and vehicles downsampled each with its own phase (interpolate onto one grid).
"""
from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np
import pandas as pd

from sumo_pf.data.readers.ngsim.common import NGSIM_DT_MS
from sumo_pf.errors import InputError


def clock_kind(vid: np.ndarray, frame: np.ndarray, gt: np.ndarray) -> str:
    """``frame``: Global_Time - 100 ms x Frame_ID is one constant, Frame_ID is the clock.
    ``periods``: a few constants, each shared by many vehicles: several recording periods
    in one file (the export's Peachtree rows), Frame_ID is the clock within each.
    ``global_time``: anything else (e.g. Frame_ID renumbered per vehicle)."""
    off = gt - NGSIM_DT_MS * frame
    vals, inverse, counts = np.unique(off, return_inverse=True, return_counts=True)
    if counts.max() >= 0.999 * len(off):
        return "frame"
    per_group = pd.Series(vid).groupby(inverse).nunique()
    if len(vals) <= 10 and per_group.min() >= 2:
        return "periods"
    return "global_time"


def clock_of(raw: pd.DataFrame) -> str:
    return clock_kind(raw["Vehicle_ID"].to_numpy(), raw["Frame_ID"].to_numpy(),
                      raw["Global_Time"].to_numpy())


class FrameFilter:
    """Chunk filter for ``time_range`` on Frame_ID, so a 150 MB file never sits in memory.

    Filtering on Frame_ID is sound only when Frame_ID is the clock. With ``clock="auto"``
    the first non-empty chunk decides (is Global_Time - 100 ms x Frame_ID one constant?);
    if not, nothing is filtered while reading and the range is cut once the clock is known.
    ``applied`` tells the caller whether rows were dropped on the Frame_ID assumption.
    """

    def __init__(self, time_range: tuple[float, float] | None, cols: tuple[Any, Any, Any],
                 clock: str) -> None:
        self.cols = cols  # (Vehicle_ID, Frame_ID, Global_Time) column keys; no Global_Time: None
        self.applied = time_range is not None and clock in ("auto", "frame")
        self.decided = clock == "frame" or cols[2] is None
        if time_range is not None:
            # clamped to +-1e12 s (beyond any recording) so an open or huge end stays an int
            lo, hi = (min(max(float(x), -1e12), 1e12) for x in time_range)
            self.f0 = math.floor(lo * 10 + 1e-9) - 1  # one frame of slack;
            self.f1 = math.ceil(hi * 10 - 1e-9) + 1   # the exact cut is later

    def __call__(self, c: pd.DataFrame) -> pd.DataFrame:
        if not self.applied or c.empty:
            return c
        vid, frame, gt = self.cols
        if not self.decided:
            self.decided = True
            if clock_kind(c[vid].to_numpy(), c[frame].to_numpy(), c[gt].to_numpy()) != "frame":
                self.applied = False
                return c
        f = c[frame].to_numpy()
        return c[(f >= self.f0) & (f <= self.f1)]


Loader = Callable[[str], tuple[pd.DataFrame, list[str], bool]]


def load_on_clock(load: Loader, forced: str) -> tuple[pd.DataFrame, list[str], str]:
    """Read with ``load(clock)`` -> (rows, notes, rows were cut on Frame_ID); the clock is
    ``forced`` or judged from the rows. Rows cut on Frame_ID when it turned out not to be
    the clock are read again, unfiltered while reading."""
    raw, notes, filtered = load(forced)
    clock = forced if forced != "auto" else (clock_of(raw) if not raw.empty else "frame")
    if filtered and clock != "frame":
        raw, notes, _ = load(clock)
    return raw, notes, clock


def period_frames(df: pd.DataFrame) -> tuple[np.ndarray, int, int]:
    """Frame_ID shifted by ``rank(period) * stride`` so periods follow one another on one
    clock (stride: a power of ten above every Frame_ID, so no two periods overlap)."""
    off = df["Global_Time"].to_numpy() - NGSIM_DT_MS * df["Frame_ID"].to_numpy()
    vals, rank = np.unique(off, return_inverse=True)
    f = df["Frame_ID"].to_numpy().astype(np.int64)
    stride = 10 ** len(str(int(f.max())))
    return f + rank.astype(np.int64) * stride, len(vals), stride


def global_time_frames(df: pd.DataFrame) -> tuple[np.ndarray, int]:
    """Frames on the Global_Time clock: (Global_Time - min) / step, with step the largest
    common divisor of the times (100 ms in NGSIM), so every row lands on an integer."""
    g = df["Global_Time"].to_numpy().astype(np.int64)
    rel = g - g.min()
    step = int(np.gcd.reduce(rel)) if len(rel) > 1 and rel.any() else NGSIM_DT_MS
    if step < 10:  # jittery times: snap to NGSIM's 10 Hz
        step = NGSIM_DT_MS
        rel = np.round(rel / step).astype(np.int64) * step
    return rel // step, step


def common_step(df: pd.DataFrame) -> int | None:
    """The frame step every vehicle is sampled at, if >90% of consecutive samples share a
    step > 1 (downsampled files), else None."""
    src_sorted = df.sort_values(["_src", "frame"], kind="stable")
    steps = np.diff(src_sorted["frame"].to_numpy())[
        (np.diff(src_sorted["_src"].to_numpy()) == 0)]
    steps = steps[steps > 0]
    if len(steps) and np.median(steps) > 1 and np.mean(steps == np.median(steps)) > 0.9:
        return int(np.median(steps))
    return None


def resample_to_grid(df: pd.DataFrame, step_frames: int) -> pd.DataFrame:
    """Linear interpolation of each vehicle onto frames that are multiples of
    ``step_frames`` (vectorised: each grid point lies between two consecutive samples).

    For files where every vehicle was downsampled with its own phase: afterwards all
    vehicles share the grid, so a leader is observed at the same instant as its follower.
    Discrete columns (lane, leader, class, row) come from the nearer sample.
    """
    df = df.sort_values(["_src", "frame"], kind="stable").reset_index(drop=True)
    f = df["frame"].to_numpy()
    src = df["_src"].to_numpy()
    g = -(-f // step_frames) * step_frames  # first grid frame at or after each sample
    nxt = np.empty(len(f), dtype=np.int64)
    nxt[:-1] = f[1:]
    same = np.zeros(len(f), dtype=bool)
    same[:-1] = src[1:] == src[:-1]
    take = np.where(same, g < np.where(same, nxt, 0), g == f) | (g == f)
    k = np.flatnonzero(take)
    k1 = np.where(same[k] & (g[k] != f[k]), k + 1, k)
    span = (f[k1] - f[k]).astype(float)
    w = np.divide(g[k] - f[k], span, out=np.zeros(len(k)), where=span > 0)
    out = df.iloc[np.where(w < 0.5, k, k1)].reset_index(drop=True)
    for col in ("s", "d", "v", "a"):
        x = df[col].to_numpy()
        out[col] = x[k] + w * (x[k1] - x[k])
    out["frame"] = g[k] // step_frames
    return out


def refuse_clock_outliers(raw: pd.DataFrame, path: Any, column: str) -> None:
    """A row whose ``Global_Time`` disagrees with its ``Frame_ID`` unlike the rest of its
    vehicle (e.g. one row 290 s back) is damage: refused naming its line and column.

    Row ORDER is not required: the export's random-row samples are unordered by design and
    the reader sorts by vehicle and frame. But ``Global_Time - 100 ms x Frame_ID`` is one
    constant per vehicle (per recording period); an offset seen on no other vehicle, on a
    minority of the rows of a vehicle that has another offset, cannot be a clock.
    """
    if "Global_Time" not in raw or raw.empty:
        return
    off = raw["Global_Time"].to_numpy() - NGSIM_DT_MS * raw["Frame_ID"].to_numpy()
    t = pd.DataFrame({"v": raw["Vehicle_ID"].to_numpy(), "o": off})
    n_veh = t.groupby("o")["v"].transform("nunique").to_numpy()
    n_off = t.groupby("v")["o"].transform("nunique").to_numpy()
    if not ((n_veh == 1) & (n_off > 1)).any():
        return
    rows_with = t.groupby(["v", "o"])["o"].transform("size").to_numpy()
    most = t.assign(n=rows_with).groupby("v")["n"].transform("max").to_numpy()
    bad = (n_veh == 1) & (n_off > 1) & (rows_with < most)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        usual = off[(t["v"].to_numpy() == t["v"].iloc[i]) & ~bad][0]
        raise InputError(f"Global_Time is {(off[i] - usual) / 1000:+g} s off this vehicle's other "
                         f"rows at their Frame_ID (time jumps; Frame_ID {int(raw['Frame_ID'].iloc[i])})",
                         file=path, row=int(raw["_row"].iloc[i]), column=column)


def refuse_isolated_jumps(raw: pd.DataFrame, path: Any, time_col: str, column: str,
                          min_jump: float) -> None:
    """One row of a vehicle whose time jumps back (by more than ``min_jump``, in file
    units) while the rows before and after it continue in order: damage, refused naming its
    line and column. Files whose vehicles are in time order (NGSIM's trajectories, the
    Coifman-Li files) show it as one isolated descent; a file in random row order (the
    export's samples) has many and is not judged (the reader sorts its rows)."""
    if raw.empty or time_col not in raw:
        return
    t = pd.DataFrame({"v": raw["Vehicle_ID"].to_numpy(), "t": raw[time_col].to_numpy(dtype=float),
                      "r": raw["_row"].to_numpy()}).sort_values("r", kind="stable")
    same = t["v"].to_numpy()[1:] == t["v"].to_numpy()[:-1]
    dt = np.diff(t["t"].to_numpy())
    if not same.any() or (dt[same] < 0).mean() > 0.01:  # not a file in time order
        return
    prev = t.groupby("v")["t"].shift(1).to_numpy()
    nxt = t.groupby("v")["t"].shift(-1).to_numpy()
    now = t["t"].to_numpy()
    with np.errstate(invalid="ignore"):
        bad = (now < prev - min_jump) & ((nxt > prev) | np.isnan(nxt))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"time goes back {prev[i] - now[i]:g} (file units) for one row of vehicle "
                         f"{t['v'].iloc[i]}, whose rows before and after continue in order",
                         file=path, row=int(t["r"].iloc[i]), column=column)
