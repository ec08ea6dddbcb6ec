"""A converted scenario: one folder with the Tracks table, its SUMO network and files.

``convert`` is the only place that turns data files into a scenario folder; everything
downstream opens one with :meth:`Scenario.load` and never touches the data files again.
The folder is written atomically (no half-written scenario on error) and deterministically
(same inputs -> same bytes; no timestamps in the manifest).

Layout: ``scenario.json`` (manifest), ``tracks.parquet``, ``scenario.net.xml``,
``scenario.vtypes.xml``, ``scenario.rou.xml``, ``scenario.fcd.xml``, ``scenario.sumocfg``
(one fixed stem, :data:`sumo_pf.sumo.files.FILE_STEM`, whatever the folder or the scenario
is called). Older folders named their files ``<name>.*``: ``load`` reads every file name
from the manifest, so they still load.
"""
from __future__ import annotations

import json
import re
import shutil
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pandas as pd

from sumo_pf.atomic import atomic_dir
from sumo_pf.errors import InputError
from sumo_pf.sumo.network import NetworkInfo, border_mismatch, fit_network, write_network
from sumo_pf.sumo.files import file_names, write_all
from sumo_pf.data.tracks import (COLUMNS, NO_LEADER, Road, Tracks, TracksMeta, check_tracks,
                                 normalise)
from sumo_pf.scenario.writing import ParallelFCD
from sumo_pf.scenario.manifest import (ROLES, check_fields, checksums, member, read_table,
                                       sha256_file, verify)

MANIFEST = "scenario.json"
TRACKS_FILE = "tracks.parquet"
FORMAT_VERSION = 1
_REQUIRED = ("format_version", "name", "dataset", "dt", "frames", "vehicles", "rows", "road",
             "meta", "network", "files")


def safe_name(text: str) -> str:
    """A file-name-safe scenario name (SUMO file names and ids are built from it)."""
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("._")
    return name or "scenario"


def _read_one(path: Path, format: str, reader_options: dict[str, Any]) -> Tracks:
    from sumo_pf.data.readers import read

    return read(path, format=format, **reader_options)


def concat_tracks(parts: Sequence[Tracks], files: Sequence[Path]) -> Tracks:
    """Several files of one recording as one Tracks: vehicle ids are offset so they stay
    unique (``source_id`` keeps the data's id). Files that do not fit together (another
    dataset, location, direction, dt, or road) are refused, naming the file."""
    if len(parts) == 1:
        return parts[0]
    base = parts[0]
    dfs, notes, sources = [], list(base.meta.notes), list(base.meta.source_files)
    offset = 0
    s_min, s_max = base.road.s_min, base.road.s_max
    for tr, f in zip(parts, files):
        for attr in ("dataset", "location", "direction"):
            if getattr(tr.meta, attr) != getattr(base.meta, attr):
                raise InputError(f"does not fit with {files[0]}: {attr} "
                                 f"{getattr(tr.meta, attr)!r} vs {getattr(base.meta, attr)!r}",
                                 file=f)
        if not np.isclose(tr.meta.dt, base.meta.dt):
            raise InputError(f"does not fit with {files[0]}: dt {tr.meta.dt} vs {base.meta.dt}", file=f)
        if tr.road.n_lanes != base.road.n_lanes or any(
                abs(a.d_left - b.d_left) > 0.05 or abs(a.d_right - b.d_right) > 0.05
                for a, b in zip(tr.road.lanes, base.road.lanes)):
            raise InputError(f"does not fit with {files[0]}: the lanes differ", file=f)
        df = tr.df.copy()
        df["vehicle_id"] += offset
        df.loc[df["leader_id"] != NO_LEADER, "leader_id"] += offset
        offset = int(df["vehicle_id"].max()) + 1 if len(df) else offset
        dfs.append(df)
        if tr is not base:
            notes += [f"{Path(f).name}: {n}" for n in tr.meta.notes]
            sources += list(tr.meta.source_files)
        s_min, s_max = min(s_min, tr.road.s_min), max(s_max, tr.road.s_max)
    notes.append(f"{len(parts)} files concatenated; vehicle ids offset per file (source_id keeps the data's id)")
    road = replace(base.road, s_min=s_min, s_max=s_max)
    meta = replace(base.meta, notes=tuple(notes), source_files=tuple(sources))
    return Tracks(df=normalise(pd.concat(dfs, ignore_index=True)), meta=meta, road=road)


@dataclass
class Scenario:
    """A scenario folder opened for use; see the module doc for its layout."""

    dir: Path
    manifest: dict[str, Any]
    tracks: Tracks

    @property
    def name(self) -> str:
        return self.manifest["name"]

    @property
    def dt(self) -> float:
        return float(self.manifest["dt"])

    @property
    def network(self) -> NetworkInfo:
        return NetworkInfo.from_dict(self.manifest["network"])

    def _file(self, role: str) -> Path:
        return self.dir / self.manifest["files"][role]

    @property
    def net_file(self) -> Path:
        return self._file("net")

    @property
    def rou_file(self) -> Path:
        return self._file("rou")

    @property
    def vtypes_file(self) -> Path:
        return self._file("vtypes")

    @property
    def fcd_file(self) -> Path:
        return self._file("fcd")

    @property
    def cfg_file(self) -> Path:
        return self._file("cfg")

    @classmethod
    def load(cls, directory: str | Path) -> "Scenario":
        """Open a scenario folder: every field, path and checksum of the manifest checked,
        the table read as one file and held to the Tracks schema. Anything wrong is an
        InputError naming the file. A folder from before checksums loads with a note."""
        directory = Path(directory)
        mpath = directory / MANIFEST
        manifest = _read_manifest(directory, mpath)
        files = dict(manifest["files"])
        for role in ROLES:
            if role not in files:
                raise InputError(f"corrupt manifest: no {role!r} file", file=mpath)
            if not member(directory, files[role], mpath).is_file():
                raise InputError("missing scenario file", file=directory / files[role])
        verified = verify(directory, manifest, mpath)
        tpath = directory / files["tracks"]
        df = read_table(tpath)
        if list(df.columns) != list(COLUMNS):
            raise InputError(f"tracks table has columns {list(df.columns)}, expected {list(COLUMNS)}",
                             file=tpath)
        try:
            df = _as_columns(df)
            meta = TracksMeta.from_dict(manifest["meta"])
            road = Road.from_dict(manifest["road"])
        except (TypeError, KeyError, ValueError, OverflowError) as exc:
            raise InputError(f"corrupt manifest or table: {exc}", file=mpath) from None
        tracks = Tracks(df=df, meta=meta, road=road)
        check_tracks(tracks, tpath, bool(manifest.get("allow_implausible", False)))
        _check_counts(manifest, tracks, mpath, tpath)
        if not verified:
            tracks = _with_note(tracks, UNVERIFIED_NOTE)
        return cls(dir=directory, manifest=manifest, tracks=tracks)


def _as_columns(df: pd.DataFrame) -> pd.DataFrame:
    """The table in :data:`COLUMNS`' dtypes. Parquet round-trips strings as a string dtype;
    the object column is made through its categories, so each distinct class is ONE
    Python string shared by its rows (a 45-minute recording's 3 M rows held ~150 MB of
    copies of "passenger" otherwise), with the same values."""
    obj = [c for c, t in COLUMNS.items() if t == "object" and df[c].dtype != object]
    for c in obj:
        if df[c].isna().any():  # a missing class: the plain conversion keeps it as it was
            df[c] = df[c].astype(object)
        else:
            df[c] = pd.Series(pd.Categorical(df[c]).astype(object), index=df.index, dtype=object)
    return df.astype(COLUMNS)


#: said once per load of a folder whose manifest records no checksums
UNVERIFIED_NOTE = ("scenario.json records no checksums (written by an older sumo-pf): its files "
                   "were not verified; re-run sumo-pf convert to add them")


def _read_manifest(directory: Path, mpath: Path) -> dict[str, Any]:
    if not directory.is_dir():
        raise InputError("no such scenario directory", file=directory)
    if not mpath.exists():
        raise InputError("not a scenario: scenario.json is missing (make one with sumo-pf convert)",
                         file=mpath)
    try:
        manifest = json.loads(mpath.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise InputError(f"corrupt manifest: {exc}", file=mpath) from None
    if not isinstance(manifest, dict):
        raise InputError("corrupt manifest: not a JSON object", file=mpath)
    missing = [k for k in _REQUIRED if k not in manifest]
    if missing:
        raise InputError(f"corrupt manifest: missing {missing}", file=mpath)
    if manifest["format_version"] != FORMAT_VERSION:
        raise InputError(f"scenario format {manifest['format_version']!r}, this sumo-pf reads "
                         f"{FORMAT_VERSION}; re-run sumo-pf convert", file=mpath)
    check_fields(manifest, mpath)
    return manifest


def _check_counts(manifest: dict[str, Any], tracks: Tracks, mpath: Path, tpath: Path) -> None:
    """The manifest's summary fields agree with the table it names."""
    df = tracks.df
    if len(df) != manifest["rows"]:
        raise InputError(f"tracks table has {len(df)} rows, the manifest says {manifest['rows']}",
                         file=tpath)
    if not np.isclose(float(manifest["dt"]), tracks.meta.dt, rtol=1e-12, atol=0):
        raise InputError(f"corrupt manifest: dt {manifest['dt']} differs from meta.dt "
                         f"{tracks.meta.dt}", file=mpath)
    found = {"frames": list(tracks.frames), "vehicles": tracks.n_vehicles}
    for key, value in found.items():
        if manifest[key] != value:
            raise InputError(f"corrupt manifest: {key} {manifest[key]} but the table has {value}",
                             file=mpath)


def build_manifest(name: str, tracks: Tracks, inputs: Sequence[Path], fmt: str,
                   info: NetworkInfo, files: dict[str, str], mismatch: float,
                   folder: Path | None = None, allow_implausible: bool = False) -> dict[str, Any]:
    """The scenario.json content; ``mismatch``: largest data vs SUMO lane border distance;
    ``folder``: where the named files already are, to record their sha256 (``checksums``)."""
    from sumo_pf._version import __version__

    df = tracks.df
    f0, f1 = tracks.frames
    return {
        "format_version": FORMAT_VERSION,
        "name": name,
        "sumo_pf_version": __version__,
        "sources": [{"path": str(p), "name": p.name, "sha256": sha256_file(p), "bytes": p.stat().st_size}
                    for p in inputs],
        "format": fmt,
        "dataset": tracks.meta.dataset,
        "location": tracks.meta.location,
        "direction": tracks.meta.direction,
        "dt": tracks.dt,
        "frames": [f0, f1],
        "time_span": [float(df["time"].min()), float(df["time"].max())],
        "duration": (f1 - f0) * tracks.dt,
        "time_origin_frame": f0,  # SUMO time in the rou/fcd/cfg files = (frame - this) * dt
        "vehicles": tracks.n_vehicles,
        "rows": int(len(df)),
        "lanes": tracks.road.n_lanes,
        "road": tracks.road.to_dict(),
        "sumo_border_mismatch": mismatch,
        "network": info.to_dict(),
        "meta": tracks.meta.to_dict(),
        "files": {"tracks": TRACKS_FILE, **files},
        **({"checksums": checksums(folder, {"tracks": TRACKS_FILE, **files})} if folder else {}),
        **({"allow_implausible": True} if allow_implausible else {}),
    }


def read_recording(inputs: Sequence[Path], format: str = "auto", **reader_options: Any) -> Tracks:
    """The Tracks a scenario is made of: every input read (``None`` options dropped),
    concatenated, normalised, each lane a lane of the road, held to the Tracks schema.
    tools/make_networks.py reads the study areas' roads through here too, so networks/ is
    what convert would build."""
    opts = {k: v for k, v in reader_options.items() if v is not None}
    parts = [_read_one(p, format, opts) for p in inputs]
    for tr, p in zip(parts, inputs):
        if tr.df.empty:
            raise InputError("no vehicle trajectories left after reading (all rows filtered out)", file=p)
    tracks = concat_tracks(parts, inputs)
    tracks = Tracks(df=normalise(tracks.df), meta=tracks.meta, road=tracks.road, extra=tracks.extra)
    bad_lane = ~tracks.df["lane"].between(0, tracks.road.n_lanes - 1)
    if bad_lane.any():
        i = int(np.flatnonzero(bad_lane.to_numpy())[0])
        raise InputError(f"lane {tracks.df['lane'].iloc[i]} of vehicle {tracks.df['source_id'].iloc[i]} "
                         f"is not a lane of the road (0..{tracks.road.n_lanes - 1})", file=inputs[0])
    # the concatenation too (each part was checked by its reader; its notes are kept)
    check_tracks(tracks, inputs[0], bool(opts.get("allow_implausible")))
    return tracks


def _with_note(tracks: Tracks, note: str) -> Tracks:
    return replace(tracks, meta=replace(tracks.meta, notes=tracks.meta.notes + (note,)))


def convert(inputs: Sequence[str | Path], out: str | Path, format: str = "auto", force: bool = False,
            name: str | None = None, network: str | Path | None = None,
            allow_implausible: bool = False, **reader_options: Any) -> Scenario:
    """Read ``inputs`` (one recording; several files are concatenated) and write the
    scenario folder ``out`` atomically. ``reader_options`` (``location``, ``smooth``,
    ``time_range``, ``direction`` ...) go to the reader; ``None`` values are dropped.

    ``network``: an existing sumo-pf network (e.g. networks/i-80.net.xml) to copy instead
    of building one from the recording's road; refused unless its lanes fit that road
    (:func:`~sumo_pf.sumo.network.fit_network`). ``allow_implausible``: keep rows outside
    the plausible ranges (counted in the notes; recorded in the manifest so load accepts
    them) instead of refusing the input."""
    inputs = [Path(p) for p in inputs]
    if not inputs:
        raise InputError("no input files given")
    out = Path(out)
    if out.exists() and not force:  # fail before the (possibly slow) reading
        raise InputError(f"{out} exists; pass --force to replace it")
    if allow_implausible:
        reader_options = {**reader_options, "allow_implausible": True}
    tracks = read_recording(inputs, format, **reader_options)
    name = safe_name(name or inputs[0].stem)
    fitted = None
    if network is not None:
        network = Path(network)
        fitted, mismatch = fit_network(tracks.road, network)
        tracks = _with_note(tracks, f"network {network.name} reused: its lane borders lie within "
                                    f"{mismatch:.3f} m of the recording's")
    else:
        mismatch = border_mismatch(tracks.road)
    if mismatch > 0.1:
        tracks = _with_note(tracks, f"SUMO lane borders differ from the data's by up to {mismatch:.2f} m "
                                    "(gaps between lanes split in the middle; positions are exact)")
    f0, f1 = tracks.frames
    with atomic_dir(out, force=force) as tmp:
        net_file = tmp / file_names()["net"]
        if fitted is None:
            info = write_network(tracks.road, net_file)
        else:
            shutil.copyfile(network, net_file)
            info = fitted
        files = {"net": net_file.name}
        with ParallelFCD() as fcd:  # the FCD's later parts are formatted meanwhile
            files.update(write_all(tmp, name, tracks.df, tracks.road, info, f0, f1, tracks.dt,
                                   write_fcd=fcd))
            tracks.df.to_parquet(tmp / TRACKS_FILE, index=False)
            fcd.finish()
        manifest = build_manifest(name, tracks, inputs, format, info, files, mismatch,
                                  folder=tmp, allow_implausible=allow_implausible)
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=1, sort_keys=False) + "\n",
                                    encoding="utf-8")
    return Scenario(dir=out, manifest=manifest, tracks=tracks)


def summary(sc: Scenario) -> str:
    """What the CLI prints after a conversion: size, extent, and what the reader dropped."""
    m = sc.manifest
    lines = [f"scenario {m['name']} -> {sc.dir}",
             f"  {m['dataset']} {m['location']} {m['direction']}".rstrip(),
             f"  {m['vehicles']} vehicles, {m['rows']} rows, frames {m['frames'][0]}..{m['frames'][1]} "
             f"(dt {m['dt']:g} s, {m['duration']:.1f} s), {m['lanes']} lanes, "
             f"s {m['road']['s_min']:.1f}..{m['road']['s_max']:.1f} m"]
    partial = m["network"]["partial_lanes"]
    if partial:
        lines.append("  partial lanes: " + ", ".join(
            f"{p['index']} ({p['kind']}, s {p['s_start']:.0f}..{p['s_end']:.0f})" for p in partial))
    for n in m["meta"]["notes"]:
        lines.append(f"  note: {n}")
    return "\n".join(lines)
