"""The Tracks schema: columns, dtypes and the ONE table of plausible ranges.

Why one place: every table that enters the pipeline - from a reader (checked row by row
against the file, so an error names the file's line) or from a scenario folder (checked
whole) - is held to the same bounds, so a value that a reader refuses can never come back
through an edited ``tracks.parquet``. Two kinds of check:

* **hard** (never accepted): non-finite numbers, coordinates beyond :data:`MAX_COORD`, a
  time step outside :data:`DT_RANGE`, more than :data:`MAX_FRAME_SPAN` frames, two rows of
  one vehicle at one frame, ``time != frame * dt``, a lane that is not a lane of the road,
  a leader absent from the frame. These make later stages wrong or crash them (a
  ``Local_X`` of 1e9 ft segfaults SUMO; a frame span of 1e12 is a 7 TiB allocation);
* **implausible** (:data:`BOUNDS`, and positions off the road beyond the tolerances):
  physically absurd but harmless to the code; refused unless ``allow_implausible``, and
  then counted in the notes (the table itself is unchanged);
* **note**: a leader without a row at that frame (OpenACC's GNSS drops a leader's sample
  while it is still there): always accepted, counted in the notes.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pandas as pd

from sumo_pf.errors import InputError

NO_LEADER = -1

#: column -> dtype of the normalised table, in this order.
COLUMNS: dict[str, str] = {
    "vehicle_id": "int64", "frame": "int64", "time": "float64", "s": "float64",
    "d": "float64", "lane": "int64", "v": "float64", "a": "float64", "length": "float64",
    "width": "float64", "vclass": "object", "leader_id": "int64", "source_id": "int64",
    "source_lane": "int64",
}
FLOAT_COLUMNS = tuple(c for c, t in COLUMNS.items() if t == "float64")


@dataclass(frozen=True)
class Bound:
    """A plausible range ``lo <= x <= hi`` of one column, and why it is that."""

    lo: float
    hi: float
    unit: str
    what: str  # the quantity, for messages
    why: str


#: plausible per-row ranges; a value outside one is bad input, not an unusual vehicle.
BOUNDS: dict[str, Bound] = {
    "v": Bound(0.0, 90.0, "m/s", "speed", "324 km/h is above any road vehicle; trajectories never "
               "reverse (the real data's minimum is 0)"),
    "a": Bound(-15.24, 15.24, "m/s^2", "acceleration", "50 ft/s^2 = 1.55 g, beyond tyre grip; it is the value "
               "NGSIM's v_Acc saturates at (4 rows of the real McCarthy pairs hold it)"),
    "length": Bound(0.5, 30.0, "m", "vehicle length", "a small motorcycle to a long truck-trailer (real data: "
                    "2.3-22.6 m)"),
    "width": Bound(0.5, 4.0, "m", "vehicle width", "a motorcycle to an oversize load (real data: 1.2-2.6 m)"),
}
#: |s| and |d| beyond this are never a position on one straight SUMO edge (hard).
MAX_COORD = 1.0e6  # m
#: a front bumper may lie this far beyond either end of the road (a vehicle entering or
#: leaving the mapped section: one longest vehicle).
S_TOLERANCE = BOUNDS["length"].hi  # m
#: a vehicle centre may lie this far outside the outermost lane borders (a shoulder).
D_TOLERANCE = BOUNDS["width"].hi  # m
#: the time step: 1 ms (above any recording rate) to 10 s (below it, nothing is a trajectory).
DT_RANGE = (1e-3, 10.0)  # s
#: frames from the first to the last row; bounds what replay allocates per vehicle
#: (1e7 frames = 11.6 days at 0.1 s; the real data spans at most 18,254 frames).
MAX_FRAME_SPAN = 10_000_000
#: ids are int64 (SUMO ids and parquet columns); one beyond is refused, never wrapped.
MAX_ID = 2 ** 63 - 1


@dataclass(frozen=True)
class Violation:
    """Rows (``mask``) whose ``column`` breaks a rule. ``kind``: ``hard`` (never accepted),
    ``implausible`` (accepted only with allow_implausible) or ``note`` (a known gap in real
    data: always accepted, counted in the notes)."""

    column: str
    mask: np.ndarray
    why: str
    kind: str

    @property
    def hard(self) -> bool:
        return self.kind == "hard"


def _range(col: str, x: np.ndarray) -> list[Violation]:
    b = BOUNDS[col]
    low = "a negative" if b.lo == 0 else "an absurd" if b.lo < 0 else "an implausibly small"
    with np.errstate(invalid="ignore"):
        return [Violation(col, x < b.lo - 1e-9, f"is {low} {b.what} (plausible: {b.lo:g}.."
                          f"{b.hi:g} {b.unit})", "implausible"),
                Violation(col, x > b.hi + 1e-9, f"is an absurd {b.what} (plausible: {b.lo:g}.."
                          f"{b.hi:g} {b.unit})", "implausible")]


def row_violations(df: pd.DataFrame) -> list[Violation]:
    """The rules one row can be judged by alone (no road, no other rows but the frame span)."""
    out: list[Violation] = []
    for col in FLOAT_COLUMNS:
        if col in df:
            out.append(Violation(col, ~np.isfinite(df[col].to_numpy(dtype=float)),
                                 "is not a finite number", "hard"))
    for col in ("s", "d"):
        with np.errstate(invalid="ignore"):
            far = np.abs(df[col].to_numpy(dtype=float)) > MAX_COORD
        out.append(Violation(col, far, f"is beyond {MAX_COORD:g} m: not a position on a road", "hard"))
    if "frame" in df and len(df):
        f = df["frame"].to_numpy()
        out.append(Violation("frame", f - f.min() > MAX_FRAME_SPAN,
                             f"lies more than {MAX_FRAME_SPAN} frames after the first row's frame "
                             f"{int(f.min())} (the time step or the time column is wrong)", "hard"))
    out += [v for c in BOUNDS if c in df for v in _range(c, df[c].to_numpy(dtype=float))]
    return out


def _duplicates(df: pd.DataFrame) -> Violation:
    dup = df.duplicated(["vehicle_id", "frame"], keep="first").to_numpy()
    return Violation("frame", dup, "is a second row of this vehicle at this frame", "hard")


def table_violations(df: pd.DataFrame, road: Any, dt: float) -> list[Violation]:
    """Every rule for a whole table on ``road`` (a :class:`~sumo_pf.data.tracks.Road`)."""
    out = row_violations(df) + [_duplicates(df)]
    t, f = df["time"].to_numpy(dtype=float), df["frame"].to_numpy()
    with np.errstate(invalid="ignore"):
        off = ~np.isclose(t, f * dt, rtol=1e-9, atol=1e-6)
    out.append(Violation("time", off, f"is not frame x dt (dt = {dt:g} s)", "hard"))
    lane = df["lane"].to_numpy()
    out.append(Violation("lane", (lane < 0) | (lane >= road.n_lanes),
                         f"is not a lane of the road (0..{road.n_lanes - 1})", "hard"))
    known, present = _leaders(df)
    out.append(Violation("leader_id", ~known, "names no vehicle of the table (or itself)", "hard"))
    out.append(Violation("leader_id", known & ~present, "names a leader without a row at that "
                         "frame (a gap in its recording; no gap is defined there)", "note"))
    s, length = df["s"].to_numpy(dtype=float), df["length"].to_numpy(dtype=float)
    d = df["d"].to_numpy(dtype=float)
    d_lo = min(l.d_right for l in road.lanes) - D_TOLERANCE
    d_hi = max(l.d_left for l in road.lanes) + D_TOLERANCE
    with np.errstate(invalid="ignore"):
        off_s = (s > road.s_max + S_TOLERANCE) | (s - length < road.s_min - S_TOLERANCE)
        off_d = (d < d_lo) | (d > d_hi)
    out.append(Violation("s", off_s, f"lies off the road's extent {road.s_min:g}..{road.s_max:g} m "
                         f"(tolerance {S_TOLERANCE:g} m)", "implausible"))
    out.append(Violation("d", off_d, f"lies outside the road's width (d {d_lo:g}..{d_hi:g} m, "
                         f"with {D_TOLERANCE:g} m tolerance)", "implausible"))
    return out


def _leaders(df: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """Per row: the leader is none or another vehicle of the table; it has a row at that frame."""
    lead, vid = df["leader_id"].to_numpy(), df["vehicle_id"].to_numpy()
    named = lead != NO_LEADER
    known, present = np.ones(len(df), dtype=bool), np.ones(len(df), dtype=bool)
    if named.any():
        known[named] = np.isin(lead[named], vid) & (lead[named] != vid[named])
        have = pd.MultiIndex.from_arrays([vid, df["frame"].to_numpy()])
        probe = pd.MultiIndex.from_arrays([lead[named], df["frame"].to_numpy()[named]])
        present[named] = probe.isin(have)
    return known, present


def check_dt(dt: Any, file: str | Path | None, column: str = "dt") -> float:
    """The time step as a float in :data:`DT_RANGE`, else an InputError."""
    try:
        value = float(dt)
    except (TypeError, ValueError):
        raise InputError(f"time step {dt!r} is not a number", file=file, column=column) from None
    if not DT_RANGE[0] <= value <= DT_RANGE[1]:
        raise InputError(f"time step {value:g} s is outside {DT_RANGE[0]:g}..{DT_RANGE[1]:g} s",
                         file=file, column=column)
    return value


def check_road(road: Any, file: str | Path | None) -> None:
    """The road's extent and lanes: finite, ordered, within :data:`MAX_COORD`."""
    nums = [road.s_min, road.s_max] + [x for l in road.lanes for x in
                                       (l.width, l.d_right, l.d_left, l.s_start, l.s_end)]
    if not road.lanes or not all(isinstance(x, (int, float)) and np.isfinite(x) for x in nums):
        raise InputError("road has no lanes or a non-finite extent or border", file=file, column="road")
    if not -MAX_COORD <= road.s_min < road.s_max <= MAX_COORD:
        raise InputError(f"road extent {road.s_min:g}..{road.s_max:g} m is empty or beyond "
                         f"{MAX_COORD:g} m", file=file, column="road")
    if sorted(l.index for l in road.lanes) != list(range(len(road.lanes))) or any(
            not (l.d_right < l.d_left and 0 < l.width <= 2 * BOUNDS["width"].hi) for l in road.lanes):
        raise InputError("road lanes are not indexed 0..n-1 with positive, plausible widths",
                         file=file, column="road")


def _value(x: Any) -> str:
    return repr(x.item() if hasattr(x, "item") else x)


def enforce(violations: Iterable[Violation], df: pd.DataFrame, file: str | Path | None,
            allow_implausible: bool, rows: np.ndarray | None = None,
            source_columns: dict[str, str] | None = None) -> list[str]:
    """Raise for the first hard violation (and the first implausible one unless allowed);
    otherwise return notes counting the implausible rows kept. ``rows``: the file's 1-based
    line of each row; without it the error names the vehicle and frame."""
    names = source_columns or {}
    kept: list[tuple[Violation, int]] = []
    for v in violations:
        if not v.mask.any():
            continue
        i = int(np.flatnonzero(v.mask)[0])
        if v.kind == "hard" or (v.kind == "implausible" and not allow_implausible):
            where = "" if rows is not None else (
                f"vehicle {df['source_id'].iloc[i] if 'source_id' in df else df['vehicle_id'].iloc[i]}"
                f" at frame {df['frame'].iloc[i]}: ")
            hint = "" if v.hard else " (allow_implausible keeps such rows, counted in the notes)"
            raise InputError(f"{where}value {_value(df[v.column].iloc[i])} {v.why}{hint}", file=file,
                             row=None if rows is None else int(rows[i]),
                             column=names.get(v.column, v.column))
        kept.append((v, i))
    def part(v: Violation, i: int) -> str:
        return (f"{names.get(v.column, v.column)} {v.why} in {int(v.mask.sum())} row(s) (first: "
                f"vehicle {df['vehicle_id'].iloc[i]}, frame {df['frame'].iloc[i]})")

    notes = [part(v, i) for v, i in kept if v.kind == "note"]
    odd = [(v, i) for v, i in kept if v.kind == "implausible"]
    if odd:
        total = int(np.logical_or.reduce([v.mask for v, _ in odd]).sum())
        notes.append(f"allow_implausible: {total} implausible row(s) kept: "
                     + "; ".join(part(v, i) for v, i in odd))
    return notes
