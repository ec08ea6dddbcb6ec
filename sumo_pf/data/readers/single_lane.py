"""Single-lane Tracks pieces shared by the car-following pair and platoon readers.

None of those formats has a lateral position, lane or width: every vehicle is put at the
centre of one 12 ft lane, and a length the data does not state is :data:`IMPUTED_LENGTH`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from sumo_pf.data.schema import MAX_FRAME_SPAN, check_dt
from sumo_pf.data.tracks import Road, lane_road
from sumo_pf.errors import InputError

#: length (m) given to a vehicle whose length the data does not state.
IMPUTED_LENGTH = 4.5
#: width (m) given to every vehicle here (none of these formats has widths).
IMPUTED_WIDTH = 1.8
#: lane width (m) of the single-lane Road: 12 ft, the NGSIM/US standard.
LANE_WIDTH = 3.66


def frames_from_time(t: np.ndarray, path: Path, lines: np.ndarray,
                     column: str) -> tuple[np.ndarray, float]:
    """Shared integer clock from a time column sampled at a constant step. The times must
    strictly increase row by row (a jump back is two recordings pasted together, not one
    trajectory) and there must be at least two rows (one row has no time step)."""
    if len(t) < 2:
        raise InputError(f"{len(t)} data row(s): a trajectory needs at least 2 (one row has "
                         "no time step)", file=path, row=int(lines[0]) if len(lines) else None,
                         column=column)
    steps = np.diff(t)
    back = ~(steps > 0)
    if back.any():
        i = int(np.flatnonzero(back)[0]) + 1
        raise InputError(f"time {t[i]:g} does not increase on the previous row's {t[i - 1]:g}",
                         file=path, row=int(lines[i]), column=column)
    dt = float(np.median(steps))
    check_dt(round(dt, 6), path, column)
    if (t[-1] - t[0]) / dt > MAX_FRAME_SPAN or abs(t[0] / dt) > 2.0 ** 62:
        raise InputError(f"times {t[0]:g}..{t[-1]:g} span more than {MAX_FRAME_SPAN} steps of "
                         f"{dt:g} s (or lie beyond 2^62 steps)", file=path, row=int(lines[-1]),
                         column=column)
    frame = np.rint(t / dt).astype(np.int64)
    off = np.abs(t / dt - frame) > 0.01
    if off.any():
        i = int(np.flatnonzero(off)[0])
        raise InputError(f"time {t[i]} is not on the {dt:g} s grid", file=path,
                         row=int(lines[i]), column=column)
    return frame, round(dt, 6)


def one_lane_road(s: np.ndarray, name: str) -> Road:
    """The lane the vehicles drive in, over the whole range of their positions."""
    return lane_road([(0, -LANE_WIDTH, 0.0)], float(np.floor(s.min())), float(np.ceil(s.max())),
                     name=name)


def vehicle_rows(vid: int, src: int, frame: np.ndarray, dt: float, s: np.ndarray,
                 v: np.ndarray, a: np.ndarray, length: np.ndarray | float, leader: int,
                 vclass: str = "passenger", source_lane: int = 0) -> pd.DataFrame:
    """One vehicle's Tracks rows at the lane centre, with one leader throughout."""
    n = len(frame)
    return pd.DataFrame({
        "vehicle_id": vid, "frame": frame, "time": frame * dt, "s": s, "d": -LANE_WIDTH / 2,
        "lane": 0, "v": v, "a": a, "length": np.broadcast_to(length, (n,)), "width": IMPUTED_WIDTH,
        "vclass": vclass, "leader_id": leader, "source_id": src, "source_lane": source_lane})
