"""Checks of a scenario folder before anything in it is trusted: fields, paths, checksums.

Why: everything downstream (replay, estimate, run) reads only the folder, so a flipped
byte, an edited field or a path pointing elsewhere must be refused here, in one line
naming the file - not show up as a silently different result or a SUMO crash.
"""
from __future__ import annotations

import hashlib
import math
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Any

import pandas as pd
import pyarrow.parquet as pq

from sumo_pf.data.schema import MAX_COORD, check_dt
from sumo_pf.errors import InputError

ROLES = ("tracks", "net", "vtypes", "rou", "fcd", "cfg")


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def checksums(folder: Path, files: dict[str, str]) -> dict[str, str]:
    """File name -> sha256 of every file the manifest names (recorded by convert)."""
    return {name: sha256_file(folder / name) for name in sorted(set(files.values()))}


def _fail(why: str, mpath: Path) -> InputError:
    return InputError(f"corrupt manifest: {why}", file=mpath)


def _number(manifest: dict[str, Any], key: str, mpath: Path, integer: bool = False) -> float:
    x = manifest[key]
    ok = isinstance(x, int) if integer else isinstance(x, (int, float)) and math.isfinite(x)
    if isinstance(x, bool) or not ok:
        raise _fail(f"{key} = {x!r} is not {'an integer' if integer else 'a finite number'}", mpath)
    return x


def check_fields(manifest: dict[str, Any], mpath: Path) -> None:
    """Every field the loader uses has the right type and a sane value."""
    check_dt(_number(manifest, "dt", mpath), mpath, "dt")
    for key in ("rows", "vehicles"):
        if _number(manifest, key, mpath, integer=True) < 1:
            raise _fail(f"{key} = {manifest[key]} is not positive", mpath)
    frames = manifest["frames"]
    if not (isinstance(frames, list) and len(frames) == 2
            and all(isinstance(f, int) and not isinstance(f, bool) for f in frames)
            and frames[0] <= frames[1]):
        raise _fail(f"frames = {frames!r} is not [first, last]", mpath)
    if not isinstance(manifest["name"], str) or not manifest["name"]:
        raise _fail("name is not a non-empty string", mpath)
    for key in ("road", "meta", "network", "files"):
        if not isinstance(manifest[key], dict):
            raise _fail(f"{key} is not an object", mpath)
    net = manifest["network"]
    try:
        x0, x1, speed = (float(net[k]) for k in ("x_start", "x_end", "lane_speed"))
        edge = net["edge"]
    except (KeyError, TypeError, ValueError) as exc:
        raise _fail(f"network: {exc}", mpath) from None
    if not (isinstance(edge, str) and edge and -MAX_COORD <= x0 < x1 <= MAX_COORD
            and 0 < speed <= 1000):
        raise _fail(f"network {net!r} is not an edge with x_start < x_end and a positive speed", mpath)


def member(directory: Path, name: Any, mpath: Path) -> Path:
    """``directory / name`` for a plain relative name that stays inside the folder (no
    ``..``, no absolute path, no symlink out): the manifest may not point elsewhere."""
    if not isinstance(name, str) or not name or "\0" in name:
        raise _fail(f"file name {name!r} is not a string", mpath)
    parts = PurePosixPath(name).parts
    if (PurePosixPath(name).is_absolute() or PureWindowsPath(name).is_absolute()
            or PureWindowsPath(name).drive or ".." in parts or "\\" in name):
        raise InputError(f"file name {name!r} points outside the scenario folder", file=mpath)
    path = directory / name
    if not path.resolve().is_relative_to(directory.resolve()):
        raise InputError(f"file name {name!r} resolves outside the scenario folder", file=mpath)
    return path


def verify(directory: Path, manifest: dict[str, Any], mpath: Path) -> bool:
    """Compare every named file with its recorded sha256. False when the manifest records
    none (written before sumo-pf recorded checksums): then nothing could be verified."""
    recorded = manifest.get("checksums")
    if recorded is None:
        return False
    if not isinstance(recorded, dict):
        raise _fail("checksums is not an object", mpath)
    for name in sorted(set(manifest["files"].values())):
        want = recorded.get(name)
        if not isinstance(want, str):
            raise _fail(f"no checksum for {name}", mpath)
        if sha256_file(member(directory, name, mpath)) != want:
            raise InputError("file differs from the checksum recorded in scenario.json "
                             "(damaged or edited; re-run sumo-pf convert)", file=directory / name)
    return True


def read_table(path: Path) -> pd.DataFrame:
    """tracks.parquet as ONE file: ``pd.read_parquet`` would treat ``key=value`` folders
    in the path as partitions (a scenario under ``seed=1/`` would gain a column)."""
    try:
        table = pq.ParquetFile(path).read()
        # each column handed over as it is converted: the table is not held twice
        return table.to_pandas(self_destruct=True, split_blocks=True)
    except Exception as exc:  # pyarrow raises several types for a damaged file
        raise InputError(f"cannot read tracks table: {' '.join(str(exc).split())}",
                         file=path) from None
