"""What every NGSIM layout shares: units, the study areas' lane layouts, the options.

Location is decided from the data: the export's ``Location`` column, else the
``location=`` option, else the State-Plane coordinates (see :func:`.road.detect_location`);
the Coifman-Li layout exists only for I-80.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

from sumo_pf.data.readers.csvtable import first_lines, int64_column
from sumo_pf.data.smoothing import METHODS as SMOOTH_METHODS
from sumo_pf.errors import InputError

FT = 0.3048  # m per international foot, exact
DEFAULT_LANE_WIDTH = 3.66  # m, 12 ft
NGSIM_DT_MS = 100  # NGSIM is recorded at 10 Hz
CHUNK_ROWS = 400_000

RAW_COLUMNS = ("Vehicle_ID", "Frame_ID", "Total_Frames", "Global_Time", "Local_X", "Local_Y",
               "Global_X", "Global_Y", "v_Length", "v_Width", "v_Class", "v_Vel", "v_Acc",
               "Lane_ID", "Preceding", "Following", "Space_Headway", "Time_Headway")
#: Tracks column -> the column it comes from, in the layouts with a header (for messages)
HEADER_SOURCE_COLUMNS = {"s": "Local_Y", "d": "Local_X", "v": "v_Vel", "a": "v_Acc",
                         "length": "v_length", "width": "v_Width", "time": "Frame_ID"}

#: per location: NGSIM lane labels from left to right, and the kind of each non-main lane.
#: the posted limit of the two NGSIM freeways, 65 mph (the files carry none; it is what
#: ``export-vtypes --speed relative`` divides desired speeds by). The arterials' limits are
#: left unknown rather than guessed: a user gives ``--speed-limit``.
FREEWAY_LIMIT = round(65 * 0.44704, 4)  # m/s

LOCATIONS: dict[str, dict[str, Any]] = {
    "us-101": {"order": (1, 2, 3, 4, 5, 6, 7, 8), "main": 5,
               "kinds": {6: "aux", 7: "ramp", 8: "ramp"}, "direction": "southbound",
               "name": "US-101 Hollywood Freeway, Los Angeles", "speed_limit": FREEWAY_LIMIT},
    # Coifman & Li label a handful of vehicles (seen nowhere else) lane 9: kept as 'aux'
    "i-80": {"order": (1, 2, 3, 4, 5, 6, 7, 9), "main": 6, "kinds": {7: "ramp", 9: "aux"},
             "direction": "eastbound", "name": "I-80, Emeryville", "speed_limit": FREEWAY_LIMIT},
    "lankershim": {"order": None, "main": None, "kinds": {}, "direction": "",
                   "name": "Lankershim Boulevard, Los Angeles"},
    "peachtree": {"order": None, "main": None, "kinds": {}, "direction": "",
                  "name": "Peachtree Street, Atlanta"},
}
_LOCATION_ALIASES = {"us101": "us-101", "us-101": "us-101", "101": "us-101",
                     "i80": "i-80", "i-80": "i-80", "80": "i-80",
                     "lankershim": "lankershim", "peachtree": "peachtree"}

_KNOWN_OPTIONS = {"location", "direction", "time_range", "smooth", "smooth_window_s",
                  "resample", "clock", "max_gap_s", "chunksize", "min_frames",
                  "allow_implausible"}


def header_names(head: str) -> list[str]:
    """The first non-blank line of ``head`` as lower-case column names (for sniffing)."""
    lines = first_lines(head, 1)
    if not lines:
        return []
    return [c.strip().strip('"').lower() for c in lines[0].split(",")]


def canonical_location(name: str | None) -> str | None:
    """``US 101``, ``us101``, ``101`` ... -> ``us-101``; an unknown name is kept, normalised."""
    if name is None:
        return None
    key = str(name).strip().lower().replace("_", "-").replace(" ", "")
    return _LOCATION_ALIASES.get(key, key)


def _check_options(options: dict[str, Any]) -> None:
    unknown = sorted(k for k, v in options.items() if k not in _KNOWN_OPTIONS and v is not None)
    if unknown:
        raise InputError(f"NGSIM reader: unknown option(s) {', '.join(unknown)}; known: "
                         f"{', '.join(sorted(_KNOWN_OPTIONS))}")
    smooth = options.get("smooth")
    if smooth is not None and smooth not in SMOOTH_METHODS:
        raise InputError(f"unknown smoothing {smooth!r}; use none, {', '.join(SMOOTH_METHODS)}")
    tr = options.get("time_range")
    if tr is not None:
        try:
            t0, t1 = (float(t) for t in tr)
        except (TypeError, ValueError):
            raise InputError(f"time_range must be two numbers (t0, t1) in s, got {tr!r}") from None
        if not t0 <= t1:
            raise InputError(f"time_range start {t0:g} s is after its end {t1:g} s")
    if options.get("clock", "auto") not in ("auto", "frame", "global_time"):
        raise InputError("clock must be auto, frame or global_time")


def checked_options(path: Path, options: dict[str, Any]) -> dict[str, Any]:
    """Refuse a missing or empty file and unknown or malformed options before any parsing;
    a copy of ``options`` the reader may add to."""
    if not path.exists():
        raise InputError("no such file", file=path)
    if path.is_dir() or path.stat().st_size == 0:
        raise InputError("file is empty" if path.is_file() else "is a directory", file=path)
    _check_options(options)
    return dict(options)


def chunk_rows(options: dict[str, Any]) -> int:
    return int(options.get("chunksize") or CHUNK_ROWS)


def ids_from_text(path: Path, df: pd.DataFrame, cols: list[Any], colname: Any) -> pd.DataFrame:
    """Id columns (read as text) -> int64 parsed from the text, never through float64:
    ids above 2^53 stay distinct, ids beyond int64 are refused naming row and column."""
    rows = df["_row"].to_numpy()
    out = df.copy()
    for c in cols:
        out[c] = int64_column(path, df[c], rows, colname(c))
    return out


def require_rows(raw: pd.DataFrame, path: Path) -> None:
    if raw.empty:
        raise InputError("no data rows (after the requested location/time filters)", file=path)
