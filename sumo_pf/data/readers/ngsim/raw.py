"""Raw NGSIM ``trajectories-*.txt``: 18 numeric columns, no header, comma or whitespace
separated, ``Global_Time`` in ms since 1970. The study area is not in the file: it comes
from ``location=`` or the State-Plane coordinates."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

from sumo_pf.data.readers.csvtable import (field_count, first_data_line, first_lines, head_text,
                                           read_chunked, require_integers)
from sumo_pf.data.readers.ngsim.clock import FrameFilter, load_on_clock
from sumo_pf.data.readers.ngsim.common import (RAW_COLUMNS, canonical_location, checked_options,
                                               chunk_rows, ids_from_text, require_rows)
from sumo_pf.data.readers.ngsim.normalise import Recording, to_tracks
from sumo_pf.data.readers.ngsim.road import detect_location
from sumo_pf.data.tracks import Tracks
from sumo_pf.errors import InputError

#: Tracks column -> the raw column (1-based number and name) it comes from
SOURCE_COLUMNS = {"s": "6 (Local_Y)", "d": "5 (Local_X)", "v": "12 (v_Vel)", "a": "13 (v_Acc)",
                  "length": "9 (v_Length)", "width": "10 (v_Width)", "time": "4 (Global_Time)"}


#: raw columns checked while reading (numbers, integer ids) but not kept: nothing after the
#: reader reads them, and a 45-minute file's table is ~20 % smaller without them
UNUSED = (2, 15, 16, 17)  # Total_Frames, Following, Space_Headway, Time_Headway


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _fields(line: str) -> list[str]:
    return line.strip().split(",") if "," in line else line.split()


def sniff(path: Path, head: str, fmt: str) -> bool:
    """18 numeric fields per line with a millisecond Global_Time; never the file name."""
    lines = first_lines(head, 5)
    if len(lines) < 1:
        return False
    for ln in lines[:-1] if len(lines) > 1 else lines:  # last may be cut by the head
        fields = _fields(ln)
        if len(fields) != 18 or not all(_is_number(f) for f in fields):
            return False
        if float(fields[3]) < 1e8:  # Global_Time in ms since 1970
            return False
    return True


def _colname(c: Any) -> str:
    return f"{int(c) + 1} ({RAW_COLUMNS[int(c)]})"


def _separator(path: Path) -> str:
    lines = first_lines(head_text(path, 4096), 1)
    if not lines:
        raise InputError("file holds no data", file=path)
    return "," if "," in lines[0] else " "


def _read_rows(path: Path, options: dict[str, Any], clock: str
               ) -> tuple[pd.DataFrame, list[str], bool]:
    sep = _separator(path)
    first = first_lines(head_text(path), 1)[0]
    if field_count(first, sep) != 18:
        raise InputError(f"line has {field_count(first, sep)} fields, expected the 18 of "
                         "raw NGSIM (no header)", file=path, row=first_data_line(path))
    cols = list(range(18))
    ids = [0, 14, 15]  # Vehicle_ID, Preceding, Following: int64 from the text
    time_filter = FrameFilter(options.get("time_range"), (0, 1, 3), clock)
    df = read_chunked(path, sep=sep, header=False, n_fields=18,
                      numeric=[c for c in cols if c not in ids], text_cols=ids,
                      colname=_colname, chunksize=chunk_rows(options),
                      keep=lambda c: ids_from_text(path, time_filter(c), ids,
                                                   _colname).drop(columns=list(UNUSED)))
    if df.empty:
        return df, [], time_filter.applied
    require_integers(path, df, [1, 10, 13], _colname)
    names = {i: RAW_COLUMNS[i] for i in cols if i not in UNUSED}
    return df.rename(columns=names), [], time_filter.applied


def read(path: Path, fmt: str = "ngsim", **options: Any) -> Tracks:
    """Read a raw NGSIM file. Options: ``location`` (overrides the coordinate guess),
    ``time_range`` ((t0, t1) in s of the Tracks clock; rows are filtered while reading),
    ``smooth`` (None, "savgol", "ema") and ``smooth_window_s``, ``resample`` (default True:
    put per-vehicle-phase samples on one grid), ``clock`` ("auto", "frame",
    "global_time"), ``max_gap_s`` (frame gap that splits a reused id, default 1 s),
    ``chunksize``, ``min_frames``."""
    path = Path(path)
    opts = checked_options(path, options)
    raw, notes, clock = load_on_clock(lambda c: _read_rows(path, opts, c),
                                      opts.get("clock", "auto"))
    require_rows(raw, path)
    location, how = detect_location(raw, canonical_location(opts.get("location")), path)
    rec = Recording(path=path, fmt=fmt, source_columns=SOURCE_COLUMNS, location=location,
                    how=how, clock=clock, notes=notes)
    return to_tracks(raw, rec, opts)
