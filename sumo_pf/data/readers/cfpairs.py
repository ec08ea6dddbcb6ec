"""Car-following pair files -> Tracks: I-80 reconstructed pairs and metric pair files.

What the files hold (checked on the real data in ../shared/data/cf_pairs):

* ``cf-pairs`` (I-80 reconstructed, feet): ``x_*`` are FRONT bumpers and ``spacing`` is
  ALREADY the bumper-to-bumper gap: ``spacing == x_leader - x_follower - leader_length`` to
  1e-9 on all 297 files. The follower's length is not given: :data:`IMPUTED_LENGTH`.
* ``cf-pairs-metric`` (metres, ``trajectory_number``): relative front-to-front positions
  and no lengths; both lengths are imputed (:data:`IMPUTED_LENGTH`), so gaps are
  front-to-front minus 4.5 m. One Tracks holds all pairs, each shifted in ``s`` by
  :data:`PAIR_SPACING` beyond the previous one so that pairs never interact.

:func:`read_pairs` returns one Tracks per (follower, leader) pair, for the offline fits; it
also splits an OpenACC platoon (:mod:`sumo_pf.data.readers.openacc`) into its pairs.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pandas as pd

from sumo_pf.data.readers import detect
from sumo_pf.data.readers.csvtable import read_numeric_csv
from sumo_pf.data.readers.ngsim.common import FT
from sumo_pf.data.readers.openacc import read_platoon, split_platoon
from sumo_pf.data.readers.single_lane import (IMPUTED_LENGTH, frames_from_time, one_lane_road,
                                              vehicle_rows)
from sumo_pf.data.tracks import Tracks, TracksMeta, check_tracks, normalise, validate
from sumo_pf.errors import InputError

#: s offset (m) between successive pairs of a metric pair file read as one Tracks.
PAIR_SPACING = 1000.0

I80_COLUMNS = ("t", "x_follower", "v_follower", "a_follower", "x_leader", "v_leader",
               "a_leader", "leader_length", "spacing", "dv")
METRIC_COLUMNS = ("Time", "leader_position(m)", "follower_position(m)", "leader_speed(m/s)",
                  "follower_speed(m/s)", "leader_acc(m/s^2)", "follower_acc(m/s^2)",
                  "trajectory_number")
_PAIR_NAME = re.compile(r"_f(\d+)_l(\d+)(?:_\d+)?$")


# ------------------------------------------------------------------------------ sniffing

def _header(head: str) -> list[str]:
    lines = head.splitlines()
    return [c.strip() for c in lines[0].split(",")] if lines else []


def sniff(path: Path, head: str, fmt: str) -> bool:
    """Decide by header: the exact column sets of each format."""
    if fmt == "cf-pairs":
        return set(I80_COLUMNS) <= set(_header(head))
    if fmt == "cf-pairs-metric":
        return set(METRIC_COLUMNS) <= set(_header(head))
    return False


def read(path: Path, fmt: str = "cf-pairs", **options: Any) -> Tracks:
    """One file -> one Tracks (all its pairs)."""
    path = Path(path)
    if fmt == "cf-pairs":
        return _read_i80(path, **options)
    if fmt == "cf-pairs-metric":
        return _join_pairs(_read_metric(path, bool(options.get("allow_implausible"))), path)
    raise InputError(f"format {fmt!r} is not read by the car-following reader", file=path)


# ---------------------------------------------------------------------------- I-80 pairs

def _ids_from_name(path: Path) -> tuple[int, int]:
    m = _PAIR_NAME.search(path.stem)
    return (int(m.group(1)), int(m.group(2))) if m else (2, 1)


def _check_derived(df: pd.DataFrame, lines: np.ndarray, path: Path) -> None:
    """``spacing`` and ``dv`` are computed from the other columns of the row (exactly, on
    every real file: deviation 0); a row where they disagree beyond float rounding was
    damaged or cut (a truncated last row loses the digits of its last value)."""
    checks = (("dv", df["v_follower"] - df["v_leader"], df["v_follower"]),
              ("spacing", df["x_leader"] - df["x_follower"] - df["leader_length"], df["x_leader"]))
    for col, want, scale in checks:
        tol = 1e-12 * np.maximum(1.0, np.abs(scale.to_numpy()) + np.abs(want.to_numpy()))
        bad = np.abs(df[col].to_numpy() - want.to_numpy()) > tol
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError(f"{col} {df[col].iloc[i]!r} disagrees with the row's other columns "
                             f"({want.iloc[i]!r}): a damaged or truncated row", file=path,
                             row=int(lines[i]), column=col)


def _read_i80(path: Path, lane: int = 0, allow_implausible: bool = False, **_: Any) -> Tracks:
    df, lines = read_numeric_csv(path, I80_COLUMNS)
    if df.empty:
        raise InputError("no data rows", file=path, row=2)
    _check_derived(df, lines, path)
    frame, dt = frames_from_time(df["t"].to_numpy(), path, lines, "t")
    fid, lid = _ids_from_name(path)
    if fid == lid:
        raise InputError("follower and leader have the same id in the file name", file=path)
    L = df["leader_length"].to_numpy() * FT
    leader_vclass = "truck" if np.median(L) > 8.0 else "passenger"
    fol = vehicle_rows(fid, fid, frame, dt, df["x_follower"].to_numpy() * FT, df["v_follower"].to_numpy() * FT,
                   df["a_follower"].to_numpy() * FT, IMPUTED_LENGTH, lid, source_lane=lane)
    lea = vehicle_rows(lid, lid, frame, dt, df["x_leader"].to_numpy() * FT, df["v_leader"].to_numpy() * FT,
                   df["a_leader"].to_numpy() * FT, L, -1, leader_vclass, source_lane=lane)
    validate(fol, path, rows=lines, source_columns={"s": "x_follower", "v": "v_follower", "a": "a_follower", "time": "t"},
                 allow_implausible=allow_implausible)
    validate(lea, path, rows=lines, source_columns={"s": "x_leader", "v": "v_leader", "a": "a_leader",
                                                    "length": "leader_length", "time": "t"},
                 allow_implausible=allow_implausible)
    gap = df["x_leader"] - df["x_follower"] - df["leader_length"]
    err = np.abs(gap - df["spacing"]).to_numpy()
    notes = [f"follower {fid}, leader {lid} (from the file name); feet -> m",
             f"follower length imputed as {IMPUTED_LENGTH} m",
             f"spacing column = bumper gap x_leader - x_follower - leader_length (max deviation {err.max() * FT:.2g} m)"]
    out = pd.concat([fol, lea], ignore_index=True)
    meta = TracksMeta(dt=dt, dataset="cf-pairs", location="i-80", direction="eastbound",
                      source_files=(str(path),), notes=tuple(notes))
    return Tracks(df=normalise(out), meta=meta, road=one_lane_road(out["s"].to_numpy(), "i-80 pair"),
                  extra={"pairs": [(fid, lid)]})


@dataclass(frozen=True)
class PairFiles:
    """The pair files of a directory, after honouring its manifest.csv."""

    files: tuple[Path, ...]
    ignored: tuple[Path, ...] = ()     # in the folder but not in the manifest
    missing: tuple[str, ...] = ()      # in the manifest but not in the folder
    lanes: tuple[int, ...] = ()


def list_pair_files(path: str | Path) -> PairFiles:
    """Pair files under ``path`` (a directory, searched recursively for ``*.csv``).

    A ``manifest.csv`` in ``path`` or its parent with a ``path`` column lists the files the
    extraction kept (relative to the manifest); the rest are older extractions, ignored."""
    path = Path(path)
    if not path.is_dir():
        raise InputError("not a directory of pair files", file=path)
    all_csv = sorted(p for p in path.rglob("*.csv") if p.name != "manifest.csv")
    manifest = next((m for m in (path / "manifest.csv", path.parent / "manifest.csv") if m.exists()), None)
    if manifest is None:
        if not all_csv:
            raise InputError("no *.csv pair files", file=path)
        return PairFiles(files=tuple(all_csv), lanes=tuple(0 for _ in all_csv))
    man = pd.read_csv(manifest, dtype=str, keep_default_na=False)
    if "path" not in man.columns:
        raise InputError("manifest has no 'path' column", file=manifest, row=1)
    listed = [(manifest.parent / p).resolve() for p in man["path"]]
    lane_col = pd.to_numeric(man.get("lane", pd.Series(["0"] * len(man))), errors="coerce").fillna(0)
    present = {p.resolve() for p in all_csv}
    keep = [(p, int(ln)) for p, ln in zip(listed, lane_col) if p in present]
    missing = tuple(str(p) for p in listed if p not in present)
    ignored = tuple(p for p in all_csv if p.resolve() not in set(listed))
    if not keep:
        raise InputError("manifest lists none of the files in the folder", file=manifest)
    return PairFiles(files=tuple(p for p, _ in keep), ignored=ignored, missing=missing,
                     lanes=tuple(ln for _, ln in keep))


def read_pairs(path: str | Path | Iterable[str | Path]) -> list[Tracks]:
    """One Tracks per (follower, leader) pair; each has exactly one follower whose
    ``leader_id`` is its leader at every frame (the leader's is ``-1``).

    ``path``: a directory of I-80 pair files (manifest honoured, see
    :func:`list_pair_files`; what was ignored is in each Tracks' notes), one pair file, a
    metric pair file (one Tracks per ``trajectory_number``), an OpenACC file (one per
    consecutive recorded pair), or an iterable of pair files.
    """
    if not isinstance(path, (str, Path)):
        return [t for p in path for t in read_pairs(p)]
    path = Path(path)
    return [check_tracks(t, t.meta.source_files[0] if t.meta.source_files else path)
            for t in _pairs_of(path)]


def _pairs_of(path: Path) -> list[Tracks]:
    """:func:`read_pairs` of one path, before the schema check."""
    if path.is_dir():
        listing = list_pair_files(path)
        note = (f"manifest: {len(listing.files)} file(s) kept, {len(listing.ignored)} unlisted "
                f"file(s) ignored, {len(listing.missing)} listed file(s) absent")
        out = []
        for p, lane in zip(listing.files, listing.lanes):
            t = _read_i80(p, lane=lane)
            out.append(replace(t, meta=replace(t.meta, notes=t.meta.notes + (note,))))
        return out
    fmt = detect(path)
    if fmt == "cf-pairs":
        return [_read_i80(path)]
    if fmt == "cf-pairs-metric":
        return _read_metric(path)
    if fmt == "openacc":
        return split_platoon(read_platoon(path))
    raise InputError(f"a {fmt} file is not a car-following pair file", file=path)


# --------------------------------------------------------------------------- metric pairs

def _read_metric(path: Path, allow_implausible: bool = False) -> list[Tracks]:
    df, lines = read_numeric_csv(path, METRIC_COLUMNS)
    if df.empty:
        raise InputError("no data rows", file=path, row=2)
    traj = df["trajectory_number"].to_numpy()
    if np.any(traj != np.rint(traj)):
        i = int(np.flatnonzero(traj != np.rint(traj))[0])
        raise InputError("trajectory_number is not an integer", file=path, row=int(lines[i]),
                         column="trajectory_number")
    out = []
    for k in pd.unique(traj.astype(np.int64)):
        sel = traj == k
        sub, ln = df[sel], lines[sel]
        frame, dt = frames_from_time(sub["Time"].to_numpy(), path, ln, "Time")
        if np.any(np.diff(frame) <= 0):
            i = int(np.flatnonzero(np.diff(frame) <= 0)[0]) + 1
            raise InputError("time goes backwards within a trajectory", file=path, row=int(ln[i]), column="Time")
        fid, lid = 2 * int(k), 2 * int(k) - 1
        fol = vehicle_rows(fid, int(k), frame, dt, sub["follower_position(m)"].to_numpy(),
                       sub["follower_speed(m/s)"].to_numpy(), sub["follower_acc(m/s^2)"].to_numpy(),
                       IMPUTED_LENGTH, lid)
        lea = vehicle_rows(lid, int(k), frame, dt, sub["leader_position(m)"].to_numpy(),
                       sub["leader_speed(m/s)"].to_numpy(), sub["leader_acc(m/s^2)"].to_numpy(),
                       IMPUTED_LENGTH, -1)
        validate(fol, path, rows=ln, source_columns={"s": "follower_position(m)", "v": "follower_speed(m/s)",
                                                     "a": "follower_acc(m/s^2)", "time": "Time"},
                 allow_implausible=allow_implausible)
        validate(lea, path, rows=ln, source_columns={"s": "leader_position(m)", "v": "leader_speed(m/s)",
                                                     "a": "leader_acc(m/s^2)", "time": "Time"},
                 allow_implausible=allow_implausible)
        both = pd.concat([fol, lea], ignore_index=True)
        spacing = sub["leader_position(m)"] - sub["follower_position(m)"]
        notes = (f"trajectory_number {k}: follower id {fid}, leader id {lid}",
                 f"both lengths imputed as {IMPUTED_LENGTH} m (the file has none); min front-to-front "
                 f"spacing {spacing.min():.2f} m")
        meta = TracksMeta(dt=dt, dataset="cf-pairs-metric", location="ngsim", source_files=(str(path),), notes=notes)
        out.append(Tracks(df=normalise(both), meta=meta, road=one_lane_road(both["s"].to_numpy(), f"pair {k}"),
                          extra={"pairs": [(fid, lid)]}))
    return out


def _join_pairs(pairs: list[Tracks], path: Path) -> Tracks:
    """All pairs in one Tracks, each shifted in s so no two pairs ever share road."""
    dfs, offset = [], 0.0
    for t in pairs:
        df = t.df.copy()
        df["s"] = df["s"] - df["s"].min() + offset
        offset = float(df["s"].max()) + PAIR_SPACING
        dfs.append(df)
    df = pd.concat(dfs, ignore_index=True)
    notes = (f"{len(pairs)} pairs; each pair shifted in s to start {PAIR_SPACING:g} m beyond the previous one",
             f"all lengths imputed as {IMPUTED_LENGTH} m (the file has none)")
    meta = replace(pairs[0].meta, notes=notes)
    return Tracks(df=normalise(df), meta=meta, road=one_lane_road(df["s"].to_numpy(), "metric pairs"),
                  extra={"pairs": [p for t in pairs for p in t.extra["pairs"]]})
