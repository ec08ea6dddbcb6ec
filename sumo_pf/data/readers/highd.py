"""highD recordings (``NN_tracks.csv`` + ``NN_tracksMeta.csv`` + ``NN_recordingMeta.csv``)
-> Tracks of ONE driving direction.

highD gives the upper-left corner (x, y) of each bounding box in image-aligned metres with
y growing DOWNWARD; "width" is the length along x and "height" the vehicle's width.
Derivation of the Tracks frame (checked in tests/readers/test_highd.py):

* direction 2 drives toward +x (lower half): front bumper at ``x + width`` -> ``s = x + width``;
  facing +x with y down, LEFT is -y, so the leftmost lane border is the smallest lower
  marking ``m0`` and ``d = m0 - (y + height/2)``; ``v = xVelocity``.
* direction 1 drives toward -x (upper half): the front bumper is the box's LEFT edge ``x``,
  so ``s = -x`` (negative: s grows in the driving direction); facing -x, LEFT is +y, so the
  leftmost border is the largest upper marking ``m3`` and ``d = (y + height/2) - m3``;
  ``v = -xVelocity``, ``a = -xAcceleration``.

``lane`` comes from ``d`` against the markings (SUMO index, 0 = rightmost); ``source_lane``
keeps highD's laneId; leaders from precedingId (0 = none) via ``reconcile_leaders``.
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sumo_pf.data.readers.csvtable import read_numeric_csv, read_text_columns
from sumo_pf.data.tracks import (Tracks, TracksMeta, drop_short_vehicles, lane_road, normalise,
                                 reconcile_leaders, validate)
from sumo_pf.errors import InputError

TRACKS_COLUMNS = ("frame", "id", "x", "y", "width", "height", "xVelocity", "xAcceleration",
                  "precedingId", "laneId")
META_COLUMNS = ("id", "width", "height", "initialFrame", "finalFrame", "numFrames",
                "drivingDirection")
RECORDING_COLUMNS = ("id", "frameRate", "speedLimit")
_HEADS = {"tracks": "frame,id,x,y,width,height", "tracksMeta": "id,width,height,initialFrame",
          "recordingMeta": "id,frameRate,locationId"}
_NAME = re.compile(r"^(\d+)_(tracks|tracksMeta|recordingMeta)\.csv$")
VCLASS = {"car": "passenger", "truck": "truck", "bus": "bus", "motorcycle": "motorcycle"}


def sniff(path: Path, head: str, fmt: str) -> bool:
    """Any of the three highD files, recognised by the start of its header line."""
    first = head.lstrip().split("\n", 1)[0].replace(" ", "")
    return any(first.startswith(h) for h in _HEADS.values())


def recording_files(path: str | Path, recording: int | str | None = None) -> dict[str, Path]:
    """The three files of a recording from any one of them, or a folder + recording id."""
    path = Path(path)
    if path.is_dir():
        if recording is None:
            found = sorted(p.name for p in path.glob("*_tracks.csv"))
            if len(found) != 1:
                raise InputError(f"folder holds {len(found)} highD recordings; pass recording=", file=path)
            rec = _NAME.match(found[0]).group(1)  # type: ignore[union-attr]
        else:
            rec = f"{int(recording):02d}"
        folder = path
    else:
        m = _NAME.match(path.name)
        if not m:
            raise InputError("a highD file is named NN_tracks.csv, NN_tracksMeta.csv or "
                             "NN_recordingMeta.csv", file=path)
        rec, folder = m.group(1), path.parent
    files = {k: folder / f"{rec}_{k}.csv" for k in _HEADS}
    for kind, p in files.items():
        if not p.exists():
            raise InputError(f"missing the highD {kind} file beside it", file=p)
    return files


def _markings(raw: pd.DataFrame, key: str, file: Path) -> np.ndarray:
    text = str(raw[key].iloc[0]).strip()
    try:
        m = np.array([float(v) for v in text.split(";") if v.strip() != ""])
    except ValueError:
        raise InputError(f"{text!r} is not a ';'-separated list of numbers", file=file, row=2, column=key) from None
    if len(m) < 2 or np.any(np.diff(m) <= 0):
        raise InputError(f"{text!r}: need at least 2 increasing lane markings", file=file, row=2, column=key)
    return m


def _recording(files: dict[str, Path], direction: int) -> tuple[float, np.ndarray, float, int]:
    """(dt, the lane markings of ``direction``, speed limit, number of markings of both
    directions) from NN_recordingMeta.csv."""
    rec, _ = read_numeric_csv(files["recordingMeta"], RECORDING_COLUMNS)
    rec_raw = read_text_columns(files["recordingMeta"])
    for key in ("upperLaneMarkings", "lowerLaneMarkings"):
        if key not in rec_raw.columns:
            raise InputError(f"missing column {key}", file=files["recordingMeta"], row=1)
    if rec.empty:
        raise InputError("no data row", file=files["recordingMeta"], row=2)
    rate = float(rec["frameRate"].iloc[0])
    if not rate > 0:
        raise InputError(f"frameRate {rate} is not positive", file=files["recordingMeta"], row=2, column="frameRate")
    key = "lowerLaneMarkings" if direction == 2 else "upperLaneMarkings"
    marks = _markings(rec_raw, key, files["recordingMeta"])
    n_marks = sum(len(_markings(rec_raw, k, files["recordingMeta"]))
                  for k in ("upperLaneMarkings", "lowerLaneMarkings"))
    return 1.0 / rate, marks, float(rec["speedLimit"].iloc[0]), n_marks


def _vehicles(file: Path) -> tuple[pd.Series, pd.Series]:
    """Per vehicle id: its drivingDirection and its class, from NN_tracksMeta.csv."""
    meta_df, meta_lines = read_numeric_csv(file, META_COLUMNS, integers=("id",))
    meta_raw = read_text_columns(file)
    cls = meta_raw["class"].str.strip().str.lower() if "class" in meta_raw else pd.Series("car", index=meta_raw.index)
    if meta_df["id"].duplicated().any():
        i = int(np.flatnonzero(meta_df["id"].duplicated().to_numpy())[0])
        raise InputError("duplicated id", file=file, row=int(meta_lines[i]), column="id")
    bad_dir = ~meta_df["drivingDirection"].isin([1, 2])
    if bad_dir.any():
        i = int(np.flatnonzero(bad_dir.to_numpy())[0])
        raise InputError("drivingDirection is neither 1 nor 2", file=file,
                         row=int(meta_lines[i]), column="drivingDirection")
    dir_of = pd.Series(meta_df["drivingDirection"].to_numpy(), index=meta_df["id"].astype(np.int64))
    class_of = pd.Series(cls.to_numpy(), index=meta_df["id"].astype(np.int64))
    span_of = meta_df[["initialFrame", "finalFrame"]].set_axis(meta_df["id"].astype(np.int64))
    return dir_of, class_of, span_of


def _check_rows(files: dict[str, Path], tr: pd.DataFrame, lines: np.ndarray, ids: np.ndarray,
                span_of: pd.DataFrame, n_marks: int) -> None:
    """One row per vehicle and frame; each row's frame within its vehicle's initialFrame..finalFrame (NN_tracksMeta.csv),
    so one row's frame jumping back (or ahead) is refused; laneId one of the recording's
    lane numbers (highD counts the areas between the markings from the top: 1..markings+1)."""
    frame = tr["frame"].to_numpy()
    dup = pd.DataFrame({"id": ids, "frame": frame}).duplicated().to_numpy()
    if dup.any():
        i = int(np.flatnonzero(dup)[0])
        raise InputError(f"a second row of vehicle {ids[i]} at frame {int(frame[i])}",
                         file=files["tracks"], row=int(lines[i]), column="id")
    lo = span_of["initialFrame"].reindex(ids).to_numpy()
    hi = span_of["finalFrame"].reindex(ids).to_numpy()
    bad = (frame < lo) | (frame > hi)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"frame {int(frame[i])} lies outside vehicle {ids[i]}'s frames "
                         f"{int(lo[i])}..{int(hi[i])} in {files['tracksMeta'].name}",
                         file=files["tracks"], row=int(lines[i]), column="frame")
    lane = tr["laneId"].to_numpy()
    bad = (lane < 1) | (lane > n_marks + 1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"laneId {int(lane[i])} is not a lane of the recording (1..{n_marks + 1} "
                         f"for its {n_marks} lane markings)", file=files["tracks"],
                         row=int(lines[i]), column="laneId")


def _rows_of_direction(files: dict[str, Path], dir_of: pd.Series, direction: int,
                       span_of: pd.DataFrame, n_marks: int
                       ) -> tuple[pd.DataFrame, np.ndarray, np.ndarray]:
    """NN_tracks.csv rows of the vehicles driving in ``direction``: (rows, lines, ids)."""
    tr, lines = read_numeric_csv(files["tracks"], TRACKS_COLUMNS, integers=("id", "precedingId"))
    if tr.empty:
        raise InputError("no data rows", file=files["tracks"], row=2)
    for col in ("frame", "id", "precedingId", "laneId"):
        x = tr[col].to_numpy()
        if np.any(x != np.rint(x)):
            i = int(np.flatnonzero(x != np.rint(x))[0])
            raise InputError(f"{x[i]!r} is not an integer", file=files["tracks"], row=int(lines[i]), column=col)
    ids = tr["id"].to_numpy().astype(np.int64)
    d_of_row = dir_of.reindex(ids).to_numpy()
    unknown = np.isnan(d_of_row)
    if unknown.any():
        i = int(np.flatnonzero(unknown)[0])
        raise InputError(f"vehicle {ids[i]} is not in {files['tracksMeta'].name}", file=files["tracks"],
                         row=int(lines[i]), column="id")
    # every row, whichever direction is kept: a damaged file is refused, never half-read
    _check_rows(files, tr, lines, ids, span_of, n_marks)
    sel = d_of_row == direction
    if not sel.any():
        raise InputError(f"no vehicle drives in direction {direction}", file=files["tracks"])
    return tr[sel].reset_index(drop=True), lines[sel], ids[sel]


def _in_road_frame(tr: pd.DataFrame, marks: np.ndarray, direction: int
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(s, d, v, a, lane borders leftmost first) per the module doc's derivation."""
    x, y, w, h = (tr[c].to_numpy() for c in ("x", "y", "width", "height"))
    yc = y + h / 2
    if direction == 2:
        s, d, v, a = x + w, marks[0] - yc, tr["xVelocity"].to_numpy(), tr["xAcceleration"].to_numpy()
        borders = marks[0] - marks          # 0, -w1, -w1-w2, ... leftmost first
    else:
        s, d, v, a = -x, yc - marks[-1], -tr["xVelocity"].to_numpy(), -tr["xAcceleration"].to_numpy()
        borders = marks[::-1] - marks[-1]
    return s, d, v, a, borders


def read(path: Path, fmt: str = "highd", direction: int = 2, recording: int | str | None = None,
         time_range: tuple[float, float] | None = None, allow_implausible: bool = False,
         **_: Any) -> Tracks:
    """Read one driving direction (1 = toward -x, 2 = toward +x; default 2) of a recording."""
    if isinstance(direction, str) and direction.strip() in ("1", "2"):
        direction = int(direction.strip())
    if direction not in (1, 2):
        raise InputError(f"--direction must be 1 or 2, not {direction!r}")
    files = recording_files(path, recording)
    dt, marks, limit, n_marks = _recording(files, direction)
    dir_of, class_of, span_of = _vehicles(files["tracksMeta"])
    tr, lines, ids = _rows_of_direction(files, dir_of, direction, span_of, n_marks)
    s, d, v, a, borders = _in_road_frame(tr, marks, direction)
    n = len(borders) - 1
    # interval k (0 = leftmost) holds borders[k] >= d > borders[k+1]; SUMO index n-1-k
    k = np.clip(np.searchsorted(-borders, -d, side="right") - 1, 0, n - 1)
    outside = (d > borders[0]) | (d < borders[-1])
    lane = n - 1 - k
    frame = tr["frame"].to_numpy().astype(np.int64)
    df = pd.DataFrame({
        "vehicle_id": ids, "frame": frame, "time": frame * dt, "s": s, "d": d, "lane": lane,
        "v": v, "a": a, "length": tr["width"].to_numpy(), "width": tr["height"].to_numpy(),
        "vclass": class_of.reindex(ids).map(lambda c: VCLASS.get(c, "passenger")).to_numpy(),
        "leader_id": -1, "source_id": ids, "source_lane": tr["laneId"].to_numpy().astype(np.int64)})
    validate(df, files["tracks"], rows=lines, source_columns={
        "s": "x", "d": "y", "v": "xVelocity", "a": "xAcceleration", "length": "width",
        "width": "height", "time": "frame"}, allow_implausible=allow_implausible)
    notes = [f"direction {direction} ({'toward +x, lower half' if direction == 2 else 'toward -x, upper half; s = -x'}) "
             "of the recording; option --direction 1|2 (default 2)"]
    if outside.any():
        notes.append(f"{int(outside.sum())} row(s) lie outside the lane markings; put in the nearest lane")
    stated = tr["precedingId"].to_numpy().astype(np.int64)
    stated = np.where(stated == 0, -1, stated)
    if time_range is not None:
        keep = ((df["time"] >= time_range[0]) & (df["time"] <= time_range[1])).to_numpy()
        df, stated = df[keep].reset_index(drop=True), stated[keep]
    df["_stated"] = stated
    df, short = drop_short_vehicles(df)
    leader, lnotes = reconcile_leaders(df, df.pop("_stated").to_numpy())
    df["leader_id"] = leader
    notes += short + lnotes
    triples = [(n - 1 - i, float(borders[i + 1]), float(borders[i])) for i in range(n)]
    road = lane_road(triples, float(np.floor(df["s"].min() - df["length"].max())), float(np.ceil(df["s"].max())),
                     speed_limit=limit if limit > 0 else None, name=f"highD {files['tracks'].name[:2]} dir {direction}")
    meta = TracksMeta(dt=dt, dataset="highd", location=f"highd-recording-{files['tracks'].name[:2]}",
                      direction=str(direction), source_files=tuple(str(p) for p in files.values()),
                      notes=tuple(notes))
    return Tracks(df=normalise(df), meta=meta, road=road)
