"""Readers: one adapter per file format, all returning one :class:`~sumo_pf.data.tracks.Tracks`.

Each reader module exposes ``sniff(path: Path, head: str, fmt: str) -> bool`` (does the file's
CONTENT look like this format; ``head`` is the first ~64 KiB decoded leniently) and
``read(path: Path, fmt: str, **options) -> Tracks``. ``read`` below picks the format (``auto`` =
first reader whose ``sniff`` says yes, in ``FORMATS`` order) and turns any failure to
parse into an :class:`~sumo_pf.errors.InputError` that names the file.
"""
from __future__ import annotations

import importlib
from pathlib import Path
from types import ModuleType
from typing import Any

from sumo_pf.data.readers.csvtable import head_text
from sumo_pf.data.tracks import Tracks, check_tracks
from sumo_pf.errors import InputError

#: format name -> module in sumo_pf.data.readers. Order matters for ``auto`` (most specific
#: first).
FORMATS: dict[str, str] = {
    "highd": "highd",                        # NN_tracks.csv (+ tracksMeta, recordingMeta beside it)
    "commonroad": "commonroad",              # CommonRoad XML scenario
    "ngsim-csv": "ngsim.export",             # data.transportation.gov export, 25 columns, header
    "ngsim-coifman-li": "ngsim.coifman_li",  # Coifman & Li I-80 re-extraction, 8 columns, header
    "ngsim": "ngsim.raw",                    # raw trajectories-*.txt, 18 columns, no header
    "cf-pairs": "cfpairs",                   # one follower/leader pair per file (I-80 reconstructed)
    "cf-pairs-metric": "cfpairs",            # many pairs in one metric file (trajectory_number)
    "openacc": "openacc",                    # JRC OpenACC platoon file
}


def _module(fmt: str) -> ModuleType:
    return importlib.import_module(f"sumo_pf.data.readers.{FORMATS[fmt]}")


def detect(path: str | Path) -> str:
    """The format of ``path`` judged from its content (and, for highD, its siblings)."""
    path = Path(path)
    _check_file(path)
    head = head_text(path)
    for fmt in FORMATS:
        try:
            mod = _module(fmt)
        except ModuleNotFoundError:
            continue
        if mod.sniff(path, head, fmt):
            return fmt
    raise InputError("unknown format (not NGSIM, highD, CommonRoad, car-following pairs or "
                     "OpenACC); pass --format to say which it is", file=path)


def _check_file(path: Path) -> None:
    if not path.exists():
        raise InputError("no such file", file=path)
    if path.is_dir():
        raise InputError("is a directory, not a trajectory file", file=path)
    if path.stat().st_size == 0:
        raise InputError("file is empty", file=path)


def read(path: str | Path, format: str = "auto", **options: Any) -> Tracks:
    """Read one trajectory file into a Tracks table.

    ``options`` are passed to the reader: e.g. ``location`` (NGSIM CSV export),
    ``smooth`` (``None``, ``"savgol"``, ``"ema"``), ``time_range`` ((t0, t1) in s),
    ``direction`` (highD: 1 or 2), ``recording`` (highD folder: which NN),
    ``allow_implausible`` (keep rows outside the plausible ranges of
    :data:`sumo_pf.data.schema.BOUNDS`, counted in the notes, instead of refusing the file).
    Every table is checked against the Tracks schema before it is returned.
    """
    path = Path(path)
    allow = bool(options.get("allow_implausible"))
    if path.is_dir() and format in ("auto", "highd") and any(path.glob("*_tracks.csv")):
        # a highD folder: the reader picks the recording (option ``recording=``)
        tracks = check_tracks(_module("highd").read(path, fmt="highd", **options), path, allow)
        _check_location(tracks, options.get("location"), path)
        return tracks
    _check_file(path)
    fmt = detect(path) if format == "auto" else format
    if fmt not in FORMATS:
        raise InputError(f"unknown format {fmt!r}; known: auto, {', '.join(FORMATS)}")
    tracks = check_tracks(_module(fmt).read(path, fmt=fmt, **options), path, allow)
    _check_location(tracks, options.get("location"), path)
    return tracks


def _check_location(tracks: Tracks, given: Any, path: Path) -> None:
    """Refuse a ``location=`` (``--location``) that the file does not hold: a reader that
    has no use for the option (highD, CommonRoad, the I-80-only Coifman-Li files) used to
    ignore it silently."""
    if given is None:
        return
    from sumo_pf.data.readers.ngsim.common import canonical_location

    held = tracks.meta.location
    if canonical_location(str(given)) != held:
        raise InputError(f"--location {given} does not match the file: it holds "
                         f"{held or 'no named location'} ({tracks.meta.dataset} data); leave "
                         "--location out", file=path)
