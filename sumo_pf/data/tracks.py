"""The one normalised trajectory table that every stage after the readers consumes.

Readers are adapters: each turns one file format into a :class:`Tracks` and nothing
downstream knows a file format. Conventions (SI units throughout):

* one row per (vehicle, frame); ``frame`` is a shared integer clock, ``time = frame * dt``;
* ``s`` is the longitudinal position of the FRONT bumper along the road, in the driving
  direction (m); ``d`` is the lateral position of the vehicle's centre, positive to the
  left of the driving direction, with ``d = 0`` at the left border of the leftmost lane
  (so lanes lie at ``d < 0``). These are exactly the x / y coordinates of the SUMO network
  that :mod:`sumo_pf.sumo.network` builds (one straight edge along +x whose line is ``y = 0``);
* ``lane`` is SUMO's lane index: 0 is the RIGHTMOST lane. ``source_lane`` keeps the data's
  own label (NGSIM lane 1 is the leftmost);
* ``leader_id`` is the vehicle ahead in the same lane at that frame, ``-1`` for none;
* ``vclass`` is SUMO's vClass name (``passenger``, ``truck``, ``bus``, ``motorcycle``).

The columns, dtypes and plausible ranges live in :mod:`sumo_pf.data.schema` (one table of
bounds); :func:`validate` holds a reader's rows to it, :func:`check_tracks` a whole table.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pandas as pd

from sumo_pf.data.schema import (COLUMNS, NO_LEADER, check_dt, check_road, enforce,
                                 row_violations, table_violations)
from sumo_pf.errors import InputError

#: SUMO's lane speed in the networks sumo.network builds (kept at 70 m/s so networks stay
#: byte-identical); NOT the plausibility bound, which is ``schema.BOUNDS["v"]``.
MAX_SPEED = 70.0  # m/s


@dataclass(frozen=True)
class Lane:
    """One lane of the road in the Tracks frame. ``index`` is SUMO's (0 = rightmost).

    ``s_start``/``s_end`` bound where the lane exists (an auxiliary lane or a ramp exists
    only over part of the road); ``kind`` is ``main``, ``aux`` or ``ramp``.
    """

    index: int
    width: float
    d_right: float
    d_left: float
    s_start: float
    s_end: float
    kind: str = "main"
    source_lane: int | None = None


@dataclass(frozen=True)
class Road:
    """A straight multi-lane road section in the Tracks frame (see the module doc)."""

    lanes: tuple[Lane, ...]
    s_min: float
    s_max: float
    speed_limit: float | None = None
    name: str = "road"

    @property
    def n_lanes(self) -> int:
        return len(self.lanes)

    def lane(self, index: int) -> Lane:
        return self.lanes[index]

    @property
    def d_right_edge(self) -> float:
        return min(l.d_right for l in self.lanes)

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "lanes": [asdict(l) for l in self.lanes]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Road":
        lanes = tuple(Lane(**l) for l in data["lanes"])
        return cls(**{**data, "lanes": lanes})


@dataclass(frozen=True)
class TracksMeta:
    """What a Tracks table came from. ``dataset`` is e.g. ``ngsim``, ``highd``,
    ``commonroad``, ``cf-pairs``, ``openacc``; ``location`` e.g. ``us-101``, ``i-80``."""

    dt: float
    dataset: str
    location: str = ""
    direction: str = ""
    source_files: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()  # what the reader did: dropped vehicles, fixes, smoothing

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "TracksMeta":
        return cls(**{**data, "source_files": tuple(data.get("source_files", ())),
                      "notes": tuple(data.get("notes", ()))})


@dataclass
class Tracks:
    """The normalised table plus what it needs to be interpreted: metadata and road."""

    df: pd.DataFrame
    meta: TracksMeta
    road: Road
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def dt(self) -> float:
        return self.meta.dt

    @property
    def vehicle_ids(self) -> np.ndarray:
        return np.unique(self.df["vehicle_id"].to_numpy())

    @property
    def n_vehicles(self) -> int:
        return int(self.df["vehicle_id"].nunique())

    @property
    def frames(self) -> tuple[int, int]:
        f = self.df["frame"].to_numpy()
        return int(f.min()), int(f.max())

    def window(self, frame_start: int, frame_end: int) -> "Tracks":
        """Rows with ``frame_start <= frame <= frame_end`` (leaders kept as they are)."""
        f = self.df["frame"]
        sub = self.df[(f >= frame_start) & (f <= frame_end)].reset_index(drop=True)
        return replace(self, df=sub)

    def vehicle(self, vehicle_id: int) -> pd.DataFrame:
        return self.df[self.df["vehicle_id"] == vehicle_id]


def empty_frame() -> pd.DataFrame:
    return pd.DataFrame({c: pd.Series(dtype=t) for c, t in COLUMNS.items()})


def normalise(df: pd.DataFrame) -> pd.DataFrame:
    """Columns in the canonical order and dtypes, sorted by (vehicle_id, frame)."""
    missing = [c for c in COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(f"Tracks table lacks columns {missing}")  # a reader bug
    out = df[list(COLUMNS)].astype(COLUMNS)
    return out.sort_values(["vehicle_id", "frame"], kind="stable").reset_index(drop=True)


def validate(df: pd.DataFrame, file: str | Path, rows: pd.Series | np.ndarray | None = None,
             source_columns: dict[str, str] | None = None, allow_implausible: bool = False) -> None:
    """Raise :class:`InputError` naming file/row/column for the first value that breaks a
    rule of :mod:`sumo_pf.data.schema` that one row can be judged by, before anything is
    derived from it. ``rows`` gives, for each row of ``df``, its 1-based line in ``file``;
    ``source_columns`` maps a Tracks column to the file's column name. With
    ``allow_implausible`` only the hard rules apply here; :func:`check_tracks` then counts
    the implausible rows in the notes.
    """
    found = row_violations(df)
    if {"vehicle_id", "frame"} <= set(df.columns):
        dup = df.duplicated(["vehicle_id", "frame"], keep="first").to_numpy()
        if dup.any():
            i = int(np.flatnonzero(dup)[0])
            sid = df["source_id"].iloc[i] if "source_id" in df else df["vehicle_id"].iloc[i]
            raise InputError(f"duplicated row for vehicle {sid} at frame {df['frame'].iloc[i]}",
                             file=file, row=None if rows is None else int(np.asarray(rows)[i]))
    if allow_implausible:
        found = [v for v in found if v.kind == "hard"]
    enforce(found, df, file, False, rows=None if rows is None else np.asarray(rows),
            source_columns=source_columns)


def check_tracks(tracks: "Tracks", file: str | Path | None,
                 allow_implausible: bool = False) -> "Tracks":
    """The whole table against every rule of :mod:`sumo_pf.data.schema` (dt, road, rows,
    leaders); errors name ``file``, the column and the vehicle/frame. Returns ``tracks``
    itself, or with ``allow_implausible`` a copy whose notes count the implausible rows."""
    check_dt(tracks.meta.dt, file)
    check_road(tracks.road, file)
    missing = [c for c in COLUMNS if c not in tracks.df.columns]
    if missing:
        raise InputError(f"tracks table lacks columns {missing}", file=file)
    notes = enforce(table_violations(tracks.df, tracks.road, float(tracks.meta.dt)), tracks.df,
                    file, allow_implausible)
    if not notes:
        return tracks
    return replace(tracks, meta=replace(tracks.meta, notes=tracks.meta.notes + tuple(notes)))


def drop_short_vehicles(df: pd.DataFrame, min_frames: int = 2) -> tuple[pd.DataFrame, list[str]]:
    """Remove vehicles seen in fewer than ``min_frames`` frames; return notes saying so.

    Such vehicles cannot be estimated or replayed; they are reported, never kept silently.
    """
    counts = df.groupby("vehicle_id")["frame"].transform("size")
    short = counts < min_frames
    notes: list[str] = []
    if short.any():
        ids = df.loc[short, "source_id"].unique()
        notes.append(f"dropped {len(ids)} vehicle(s) seen in fewer than {min_frames} frames")
    return df[~short].reset_index(drop=True), notes


def infer_leaders(df: pd.DataFrame) -> np.ndarray:
    """Leader of each row: the nearest vehicle ahead (larger ``s``) in the same lane and
    frame, or ``NO_LEADER``. Vectorised: sort by (frame, lane, s) and look one row on."""
    order = np.lexsort((df["s"].to_numpy(), df["lane"].to_numpy(), df["frame"].to_numpy()))
    f = df["frame"].to_numpy()[order]
    ln = df["lane"].to_numpy()[order]
    vid = df["vehicle_id"].to_numpy()[order]
    same = np.zeros(len(order), dtype=bool)
    same[:-1] = (f[1:] == f[:-1]) & (ln[1:] == ln[:-1])
    lead_sorted = np.full(len(order), NO_LEADER, dtype=np.int64)
    lead_sorted[:-1][same[:-1]] = vid[1:][same[:-1]]
    out = np.empty(len(order), dtype=np.int64)
    out[order] = lead_sorted
    return out


def reconcile_leaders(df: pd.DataFrame, stated: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Use the data's own leader column where it names a vehicle that is present at that
    frame, ahead of the follower; elsewhere fall back to the inferred same-lane leader.

    ``stated`` holds Tracks ``vehicle_id`` values (already mapped from source ids) or
    ``NO_LEADER``. Returns the leader per row and a note counting the fallbacks.
    """
    inferred = infer_leaders(df)
    key = pd.MultiIndex.from_arrays([df["vehicle_id"].to_numpy(), df["frame"].to_numpy()])
    s_of = pd.Series(df["s"].to_numpy(), index=key)
    probe = pd.MultiIndex.from_arrays([stated, df["frame"].to_numpy()])
    s_lead = s_of.reindex(probe).to_numpy()
    ok = (stated != NO_LEADER) & np.isfinite(s_lead) & (s_lead > df["s"].to_numpy())
    named = stated != NO_LEADER
    bad = int((named & ~ok).sum())
    notes = []
    if bad:
        notes.append(f"{bad} row(s) name a leader that is absent from that frame or not ahead; "
                     "the nearest vehicle ahead in the lane was used instead")
    return np.where(ok, stated, np.where(named, inferred, NO_LEADER)), notes


def gaps(df: pd.DataFrame) -> np.ndarray:
    """Bumper-to-bumper gap to ``leader_id`` per row (NaN where there is no leader):
    leader's front ``s`` minus leader length minus own front ``s``."""
    key = pd.MultiIndex.from_arrays([df["vehicle_id"].to_numpy(), df["frame"].to_numpy()])
    back = pd.Series((df["s"] - df["length"]).to_numpy(), index=key)
    probe = pd.MultiIndex.from_arrays([df["leader_id"].to_numpy(), df["frame"].to_numpy()])
    return back.reindex(probe).to_numpy() - df["s"].to_numpy()


def lane_road(lane_d: Iterable[tuple[int, float, float]], s_min: float, s_max: float,
              speed_limit: float | None = None, name: str = "road",
              kinds: dict[int, str] | None = None, source_lanes: dict[int, int] | None = None) -> Road:
    """Build a :class:`Road` from (index, d_right, d_left) triples spanning the section."""
    kinds = kinds or {}
    source_lanes = source_lanes or {}
    lanes = tuple(sorted(
        (Lane(index=i, width=dl - dr, d_right=dr, d_left=dl, s_start=s_min, s_end=s_max,
              kind=kinds.get(i, "main"), source_lane=source_lanes.get(i))
         for i, dr, dl in lane_d), key=lambda l: l.index))
    return Road(lanes=lanes, s_min=s_min, s_max=s_max, speed_limit=speed_limit, name=name)
