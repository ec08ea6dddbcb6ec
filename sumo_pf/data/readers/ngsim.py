"""NGSIM readers: raw ``trajectories-*.txt``, the data.transportation.gov CSV export, and
the Coifman & Li (2017) I-80 re-extraction. All three end in the same normalisation.

Source: U.S. DOT FHWA, Next Generation Simulation (NGSIM) Vehicle Trajectories. Units in
the files are feet, ft/s, ft/s^2 and ms; ``Local_Y`` is the FRONT centre of the vehicle
along the section, ``Local_X`` its lateral position from the LEFT edge of the section.

Normalisation (see :mod:`sumo_pf.tracks`): ``s = Local_Y * 0.3048``,
``d = -Local_X * 0.3048``; NGSIM lane 1 (leftmost) becomes the highest SUMO index;
``leader_id`` from ``Preceding`` (checked: present, ahead and in the same lane at that
frame, else the nearest vehicle ahead in the lane). Known problems handled here and
reported in ``meta.notes``: ``Frame_ID`` that is not a shared clock (use ``Global_Time``,
and put vehicles sampled with their own phase onto one grid), vehicle ids reused within a
file (split at frame gaps), ``Preceding`` ids absent from the frame, noisy speeds
(optional smoothing, :mod:`sumo_pf.smoothing`).

Location is decided from the data: the export's ``Location`` column, else the
``location=`` option, else the State-Plane coordinates (``Global_X``/``Global_Y``: I-80 is
in California zone III at ~(6.04e6, 2.13e6) ft, US-101 and Lankershim in zone V at
~(6.45e6, 1.87e6) ft, told apart by the lane labels; Peachtree in Georgia West at
~(2.23e6, 1.37e6) ft); the Coifman-Li layout exists only for I-80.
"""
from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np
import pandas as pd

from sumo_pf.errors import InputError
from sumo_pf.data.smoothing import METHODS as SMOOTH_METHODS
from sumo_pf.data.smoothing import smooth as smooth_tracks
from sumo_pf.data.tracks import (NO_LEADER, Lane, Road, Tracks, TracksMeta, drop_short_vehicles,
                      normalise, reconcile_leaders, validate)

FT = 0.3048  # m per international foot, exact
DEFAULT_LANE_WIDTH = 3.66  # m, 12 ft
NGSIM_DT_MS = 100  # NGSIM is recorded at 10 Hz
#: stated leader that is named but cannot be used: forces the same-lane fallback
_ABSENT = -2

RAW_COLUMNS = ("Vehicle_ID", "Frame_ID", "Total_Frames", "Global_Time", "Local_X", "Local_Y",
               "Global_X", "Global_Y", "v_Length", "v_Width", "v_Class", "v_Vel", "v_Acc",
               "Lane_ID", "Preceding", "Following", "Space_Headway", "Time_Headway")
CSV_COLUMNS = ("Vehicle_ID", "Frame_ID", "Total_Frames", "Global_Time", "Local_X", "Local_Y",
               "Global_X", "Global_Y", "v_length", "v_Width", "v_Class", "v_Vel", "v_Acc",
               "Lane_ID", "O_Zone", "D_Zone", "Int_ID", "Section_ID", "Direction", "Movement",
               "Preceding", "Following", "Space_Headway", "Time_Headway", "Location")
CL_COLUMNS = ("Vehicle_ID", "Frame_ID", "Local_Y", "v_Vel", "v_Acc", "Lane_ID", "Preceding",
              "Following")

#: per location: NGSIM lane labels from left to right, and the kind of each non-main lane.
LOCATIONS: dict[str, dict[str, Any]] = {
    "us-101": {"order": (1, 2, 3, 4, 5, 6, 7, 8), "main": 5,
               "kinds": {6: "aux", 7: "ramp", 8: "ramp"}, "direction": "southbound",
               "name": "US-101 Hollywood Freeway, Los Angeles"},
    # Coifman & Li label a handful of vehicles (seen nowhere else) lane 9: kept as 'aux'
    "i-80": {"order": (1, 2, 3, 4, 5, 6, 7, 9), "main": 6, "kinds": {7: "ramp", 9: "aux"},
             "direction": "eastbound", "name": "I-80, Emeryville"},
    "lankershim": {"order": None, "main": None, "kinds": {}, "direction": "",
                   "name": "Lankershim Boulevard, Los Angeles"},
    "peachtree": {"order": None, "main": None, "kinds": {}, "direction": "",
                  "name": "Peachtree Street, Atlanta"},
}
_LOCATION_ALIASES = {"us101": "us-101", "us-101": "us-101", "101": "us-101",
                     "i80": "i-80", "i-80": "i-80", "80": "i-80",
                     "lankershim": "lankershim", "peachtree": "peachtree"}
#: NGSIM's Direction codes in the export
DIRECTIONS = {1: "eastbound", 2: "northbound", 3: "westbound", 4: "southbound"}
VCLASS = {1: "motorcycle", 2: "passenger", 3: "truck"}

IMPUTED_LENGTH = 4.6  # m, cap of the imputed Coifman-Li vehicle length
IMPUTED_WIDTH = 1.8  # m
CHUNK_ROWS = 400_000


# --------------------------------------------------------------------------- sniffing
def _first_lines(head: str, n: int = 5) -> list[str]:
    return [ln for ln in head.splitlines() if ln.strip()][:n]


def _header(head: str) -> list[str]:
    lines = _first_lines(head, 1)
    if not lines:
        return []
    return [c.strip().strip('"').lower() for c in lines[0].split(",")]


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _raw_fields(line: str) -> list[str]:
    return line.strip().split(",") if "," in line else line.split()


def sniff(path: Path, head: str, fmt: str) -> bool:
    """Content-based: the header names (export, Coifman-Li) or 18 numeric fields per line
    with a millisecond Global_Time (raw); never the file name."""
    if fmt == "ngsim-csv":
        cols = set(_header(head))
        return {"vehicle_id", "frame_id", "local_y", "lane_id", "location"} <= cols
    if fmt == "ngsim-coifman-li":
        return _header(head) == [c.lower() for c in CL_COLUMNS]
    if fmt == "ngsim":
        lines = _first_lines(head, 5)
        if len(lines) < 1:
            return False
        for ln in lines[:-1] if len(lines) > 1 else lines:  # last may be cut by the head
            fields = _raw_fields(ln)
            if len(fields) != 18 or not all(_is_number(f) for f in fields):
                return False
            if float(fields[3]) < 1e8:  # Global_Time in ms since 1970
                return False
        return True
    return False


# --------------------------------------------------------------------------- parsing
def _line_text(path: Path, row: int) -> str:
    """Physical line ``row`` (1-based), for error messages only."""
    with open(path, "rb") as fh:
        for k, raw in enumerate(fh, start=1):
            if k == row:
                return raw.decode("utf-8", errors="replace").rstrip("\r\n")
    return ""


def _field_count(line: str, sep: str) -> int:
    if not line.strip():
        return 0
    return len(line.split(",")) if sep == "," else len(line.split())


def _parse_error_row(message: str) -> int | None:
    m = re.search(r"line (\d+)", message)
    return int(m.group(1)) if m else None


def _find_bad_number(path: Path, kw: dict[str, Any], skip: int, nrows: int,
                     numeric: list[str], first_line: int,
                     colname: Callable[[Any], str]) -> InputError:
    """Re-read one chunk as text to locate the cell the float parser rejected."""
    kw = {**kw, "dtype": str, "skiprows": skip, "nrows": nrows}
    kw.pop("chunksize", None)
    if kw.get("header") == 0:  # keep the header so the names stay
        kw["skiprows"] = range(1, 1 + skip)
    text = pd.read_csv(path, **kw)
    for j, c in enumerate(text.columns):
        if c not in numeric:
            continue
        col = text[c]
        bad = col.notna() & pd.to_numeric(col, errors="coerce").isna()
        if bad.any():
            i = int(np.flatnonzero(bad.to_numpy())[0])
            return InputError(f"value {col.iloc[i]!r} is not a number", file=path,
                              row=first_line + i, column=colname(c))
    return InputError("a value is not a number", file=path)


def _read_chunks(path: Path, *, sep: str, header: bool, n_fields: int,
                 numeric: list[Any], text_cols: list[Any],
                 colname: Callable[[Any], str], keep: Callable[[pd.DataFrame], pd.DataFrame],
                 chunksize: int, checked: list[Any] | None = None) -> pd.DataFrame:
    """Read ``path`` with pandas' C parser in chunks, keeping what ``keep`` returns.

    Every data row gets its physical 1-based line in ``_row``; blank lines are counted and
    skipped; every parser failure becomes an :class:`InputError` naming file, row, column.
    """
    first_data_line = 2 if header else 1
    dtype = {c: "float64" for c in numeric}
    dtype.update({c: str for c in text_cols})
    # no usecols ever: with any usecols, pandas silently ignores extra fields on a line
    kw: dict[str, Any] = dict(header=0 if header else None, dtype=dtype,
                              skip_blank_lines=False, chunksize=chunksize, engine="c",
                              na_filter=True, encoding="utf-8-sig", encoding_errors="replace")
    kw["sep"] = sep if sep == "," else r"\s+"
    kept: list[pd.DataFrame] = []
    consumed = 0
    try:
        reader = pd.read_csv(path, **kw)
        with reader:
            while True:
                try:
                    chunk = next(reader)
                except StopIteration:
                    break
                except ValueError as exc:
                    if isinstance(exc, pd.errors.ParserError):
                        raise
                    raise _find_bad_number(path, kw, consumed, chunksize, numeric,
                                           first_data_line + consumed, colname) from None
                rows = first_data_line + consumed + np.arange(len(chunk))
                consumed += len(chunk)
                chunk = chunk.assign(_row=rows)
                blank = chunk[[c for c in chunk.columns if c != "_row"]].isna().all(axis=1)
                if blank.any():  # count a row as blank only if its line really is empty
                    chunk = chunk[~blank.to_numpy()]
                _check_missing(path, chunk, checked if checked is not None else numeric + text_cols,
                               sep, n_fields, colname)
                chunk = keep(chunk)
                if len(chunk):
                    kept.append(chunk)
    except pd.errors.ParserError as exc:
        row = _parse_error_row(str(exc))
        found = re.search(r"saw (\d+)", str(exc))
        why = (f"has {found.group(1)} fields, expected {n_fields}" if found
               else f"cannot be parsed ({exc})")
        raise InputError(f"line {why}", file=path, row=row) from None
    except pd.errors.EmptyDataError:
        raise InputError("file holds no data", file=path) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"not a text file ({exc.reason})", file=path) from None
    if not kept:
        return pd.DataFrame()
    return pd.concat(kept, ignore_index=True)


def _check_missing(path: Path, chunk: pd.DataFrame, cols: list[Any], sep: str,
                   n_fields: int, colname: Callable[[Any], str]) -> None:
    """An empty or NaN cell: say whether the line is short (truncated) or the value bad."""
    miss = chunk[cols].isna().to_numpy()
    if not miss.any():
        return
    i, j = np.argwhere(miss)[0]
    row = int(chunk["_row"].iloc[i])
    line = _line_text(path, row)
    got = _field_count(line, sep)
    if got != n_fields:
        raise InputError(f"line has {got} fields, expected {n_fields} (truncated row?)",
                         file=path, row=row)
    raise InputError("value is missing or NaN", file=path, row=row, column=colname(cols[j]))


def _require_integers(path: Path, df: pd.DataFrame, cols: Iterable[str],
                      colname: Callable[[Any], str]) -> None:
    for c in cols:
        x = df[c].to_numpy()
        bad = x != np.round(x)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError(f"value {x[i]!r} is not an integer", file=path,
                             row=int(df["_row"].iloc[i]), column=colname(c))


# --------------------------------------------------------------------------- options
_KNOWN_OPTIONS = {"location", "direction", "time_range", "smooth", "smooth_window_s",
                  "resample", "clock", "max_gap_s", "chunksize", "min_frames"}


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


def _canonical_location(name: str | None) -> str | None:
    if name is None:
        return None
    key = str(name).strip().lower().replace("_", "-").replace(" ", "")
    return _LOCATION_ALIASES.get(key, key)


# --------------------------------------------------------------------------- formats
def _raw_colname(c: Any) -> str:
    return f"{int(c) + 1} ({RAW_COLUMNS[int(c)]})"


class _FrameFilter:
    """Chunk filter for ``time_range`` on Frame_ID, so a 150 MB file never sits in memory.

    Filtering on Frame_ID is sound only when Frame_ID is the clock. With ``clock="auto"``
    the first non-empty chunk decides (is Global_Time - 100 ms x Frame_ID one constant?);
    if not, nothing is filtered while reading and the range is cut once the clock is known.
    ``applied`` tells the caller whether rows were dropped on the Frame_ID assumption.
    """

    def __init__(self, time_range: tuple[float, float] | None, cols: tuple[Any, Any, Any],
                 clock: str) -> None:
        self.cols = cols  # (Vehicle_ID, Frame_ID, Global_Time) column keys; no Global_Time: None
        self.applied = time_range is not None and clock in ("auto", "frame")
        self.decided = clock == "frame" or cols[2] is None
        if time_range is not None:
            self.f0 = math.floor(float(time_range[0]) * 10 + 1e-9) - 1  # one frame of slack;
            self.f1 = math.ceil(float(time_range[1]) * 10 - 1e-9) + 1   # the exact cut is later

    def __call__(self, c: pd.DataFrame) -> pd.DataFrame:
        if not self.applied or c.empty:
            return c
        vid, frame, gt = self.cols
        if not self.decided:
            self.decided = True
            if _clock_kind(c[vid].to_numpy(), c[frame].to_numpy(), c[gt].to_numpy()) != "frame":
                self.applied = False
                return c
        f = c[frame].to_numpy()
        return c[(f >= self.f0) & (f <= self.f1)]


def _raw_sep(path: Path) -> str:
    from sumo_pf.data.readers import head_text

    lines = _first_lines(head_text(path, 4096), 1)
    if not lines:
        raise InputError("file holds no data", file=path)
    return "," if "," in lines[0] else " "


def _read_raw(path: Path, options: dict[str, Any], clock: str) -> tuple[pd.DataFrame, bool]:
    sep = _raw_sep(path)
    first = _first_lines(_head(path), 1)[0]
    if _field_count(first, sep) != 18:
        raise InputError(f"line has {_field_count(first, sep)} fields, expected the 18 of "
                         "raw NGSIM (no header)", file=path, row=_first_data_line(path))
    cols = list(range(18))
    time_filter = _FrameFilter(options.get("time_range"), (0, 1, 3), clock)
    df = _read_chunks(path, sep=sep, header=False, n_fields=18, numeric=cols,
                      text_cols=[], colname=_raw_colname, keep=time_filter,
                      chunksize=int(options.get("chunksize") or CHUNK_ROWS))
    if df.empty:
        return df, time_filter.applied
    _require_integers(path, df, [0, 1, 10, 13, 14], _raw_colname)
    names = {i: RAW_COLUMNS[i] for i in cols}
    return df.rename(columns=names), time_filter.applied


def _head(path: Path) -> str:
    from sumo_pf.data.readers import head_text

    return head_text(path, 65536)


def _first_data_line(path: Path) -> int:
    with open(path, "rb") as fh:
        for k, raw in enumerate(fh, start=1):
            if raw.strip():
                return k
    return 1


def _csv_header(path: Path, expected: Iterable[str]) -> tuple[list[str], dict[str, str]]:
    """The file's header and a map canonical name -> the file's spelling (case varies)."""
    lines = _head(path).splitlines()
    if not lines or not lines[0].strip():
        raise InputError("first line is empty; expected a header", file=path, row=1)
    cols = [c.strip().strip('"') for c in lines[0].split(",")]
    by_lower = {c.lower(): c for c in cols}
    spelling = {}
    for name in expected:
        if name.lower() not in by_lower:
            raise InputError(f"header lacks column {name!r}", file=path, row=1)
        spelling[name] = by_lower[name.lower()]
    return cols, spelling


def _read_csv_export(path: Path, options: dict[str, Any], clock: str
                     ) -> tuple[pd.DataFrame, list[str], bool]:
    need = ("Vehicle_ID", "Frame_ID", "Global_Time", "Local_X", "Local_Y", "Global_X",
            "Global_Y", "v_length", "v_Width", "v_Class", "v_Vel", "v_Acc", "Lane_ID",
            "Direction", "Preceding", "Location")
    cols, sp = _csv_header(path, need)
    numeric = [sp[c] for c in need if c != "Location"]
    # every column is parsed (pandas ignores extra fields on a line when usecols is a
    # subset); those not used are kept as text, so they may hold anything, even nothing
    want = _canonical_location(options.get("location"))
    seen: set[str] = set()
    loc_col = sp["Location"]
    time_keep = _FrameFilter(options.get("time_range"),
                             (sp["Vehicle_ID"], sp["Frame_ID"], sp["Global_Time"]), clock)

    def keep(c: pd.DataFrame) -> pd.DataFrame:
        loc = c[loc_col].map(_canonical_location)
        c = c.assign(**{loc_col: loc})
        seen.update(loc.unique().tolist())
        if want is not None:
            c = c[loc.to_numpy() == want]
        return time_keep(c)

    text_cols = [c for c in cols if c not in numeric]
    checked = numeric + [loc_col, cols[-1]] if cols[-1] not in numeric else numeric + [loc_col]
    df = _read_chunks(path, sep=",", header=True, n_fields=len(cols),
                      numeric=numeric, text_cols=text_cols, colname=str, keep=keep,
                      checked=list(dict.fromkeys(checked)),
                      chunksize=int(options.get("chunksize") or CHUNK_ROWS))
    available = ", ".join(sorted(seen)) or "none"
    if want is not None and want not in seen:
        raise InputError(f"location {want!r} is not in the file; it holds: {available}",
                         file=path, column=loc_col)
    if want is None and len(seen) > 1:
        raise InputError(f"the file holds several locations ({available}); choose one with "
                         "location=", file=path, column=loc_col)
    if df.empty:
        return df, [], time_keep.applied
    _require_integers(path, df, [sp[c] for c in ("Vehicle_ID", "Frame_ID", "v_Class",
                                                 "Lane_ID", "Preceding", "Direction")], str)
    df = df.rename(columns={v: k for k, v in sp.items()}).rename(columns={"v_length": "v_Length"})
    df, notes = _select_direction(path, df, options.get("direction"))
    return df, notes, time_keep.applied


def _direction_code(value: Any) -> int | None:
    if value is None:
        return None
    text = str(value).strip().lower()
    if text.isdigit():
        return int(text)
    for code, name in DIRECTIONS.items():
        if name.startswith(text) or text == name[0] + "b":
            return code
    return -1


def _select_direction(path: Path, df: pd.DataFrame, direction: Any) -> tuple[pd.DataFrame, list[str]]:
    present = sorted(int(x) for x in np.unique(df["Direction"].to_numpy()))
    names = ", ".join(f"{DIRECTIONS.get(c, c)} ({c})" for c in present)
    code = _direction_code(direction)
    if code is None:
        if len(present) > 1:
            raise InputError(f"the file holds several directions ({names}); choose one with "
                             "direction=", file=path, column="Direction")
        return df, []
    if code not in present:
        raise InputError(f"direction {direction!r} is not in the file; it holds: {names}",
                         file=path, column="Direction")
    kept = df[df["Direction"].to_numpy() == code].reset_index(drop=True)
    return kept, [f"kept direction {DIRECTIONS.get(code, code)} ({len(kept)} of {len(df)} rows)"]


def _read_coifman_li(path: Path, options: dict[str, Any]) -> pd.DataFrame:
    cols, sp = _csv_header(path, CL_COLUMNS)
    if len(cols) != len(CL_COLUMNS):
        raise InputError(f"header has {len(cols)} columns, expected {len(CL_COLUMNS)}",
                         file=path, row=1)
    numeric = [sp[c] for c in CL_COLUMNS]
    df = _read_chunks(path, sep=",", header=True, n_fields=len(cols),
                      numeric=numeric, text_cols=[], colname=str,
                      keep=_FrameFilter(options.get("time_range"),
                                        (sp["Vehicle_ID"], sp["Frame_ID"], None), "frame"),
                      chunksize=int(options.get("chunksize") or CHUNK_ROWS))
    if df.empty:
        return df
    _require_integers(path, df, [sp[c] for c in ("Vehicle_ID", "Frame_ID", "Lane_ID",
                                                 "Preceding")], str)
    return df.rename(columns={v: k for k, v in sp.items()})


# --------------------------------------------------------------------------- clock
def _offsets(df: pd.DataFrame) -> np.ndarray:
    return df["Global_Time"].to_numpy() - NGSIM_DT_MS * df["Frame_ID"].to_numpy()


def _clock_kind(vid: np.ndarray, frame: np.ndarray, gt: np.ndarray) -> str:
    """``frame``: Global_Time - 100 ms x Frame_ID is one constant, Frame_ID is the clock.
    ``periods``: a few constants, each shared by many vehicles: several recording periods
    in one file (the export's Peachtree rows), Frame_ID is the clock within each.
    ``global_time``: anything else (e.g. Frame_ID renumbered per vehicle)."""
    off = gt - NGSIM_DT_MS * frame
    vals, inverse, counts = np.unique(off, return_inverse=True, return_counts=True)
    if counts.max() >= 0.999 * len(off):
        return "frame"
    per_group = pd.Series(vid).groupby(inverse).nunique()
    if len(vals) <= 10 and per_group.min() >= 2:
        return "periods"
    return "global_time"


def _clock_of(raw: pd.DataFrame) -> str:
    return _clock_kind(raw["Vehicle_ID"].to_numpy(), raw["Frame_ID"].to_numpy(),
                       raw["Global_Time"].to_numpy())


def _period_frames(df: pd.DataFrame) -> tuple[np.ndarray, int, int]:
    """Frame_ID shifted by ``rank(period) * stride`` so periods follow one another on one
    clock (stride: a power of ten above every Frame_ID, so no two periods overlap)."""
    off = _offsets(df)
    vals, rank = np.unique(off, return_inverse=True)
    f = df["Frame_ID"].to_numpy().astype(np.int64)
    stride = 10 ** (len(str(int(f.max()))) )
    return f + rank.astype(np.int64) * stride, len(vals), stride


def _global_time_frames(df: pd.DataFrame) -> tuple[np.ndarray, int]:
    """Frames on the Global_Time clock: (Global_Time - min) / step, with step the largest
    common divisor of the times (100 ms in NGSIM), so every row lands on an integer."""
    g = df["Global_Time"].to_numpy().astype(np.int64)
    rel = g - g.min()
    step = int(np.gcd.reduce(rel)) if len(rel) > 1 and rel.any() else NGSIM_DT_MS
    if step < 10:  # jittery times: snap to NGSIM's 10 Hz
        step = NGSIM_DT_MS
        rel = np.round(rel / step).astype(np.int64) * step
    return rel // step, step


def _resample_to_grid(df: pd.DataFrame, step_frames: int) -> pd.DataFrame:
    """Linear interpolation of each vehicle onto frames that are multiples of
    ``step_frames`` (vectorised: each grid point lies between two consecutive samples).

    For files where every vehicle was downsampled with its own phase: afterwards all
    vehicles share the grid, so a leader is observed at the same instant as its follower.
    Discrete columns (lane, leader, class, row) come from the nearer sample.
    """
    df = df.sort_values(["_src", "frame"], kind="stable").reset_index(drop=True)
    f = df["frame"].to_numpy()
    src = df["_src"].to_numpy()
    g = -(-f // step_frames) * step_frames  # first grid frame at or after each sample
    nxt = np.empty(len(f), dtype=np.int64)
    nxt[:-1] = f[1:]
    same = np.zeros(len(f), dtype=bool)
    same[:-1] = src[1:] == src[:-1]
    take = np.where(same, g < np.where(same, nxt, 0), g == f) | (g == f)
    k = np.flatnonzero(take)
    k1 = np.where(same[k] & (g[k] != f[k]), k + 1, k)
    span = (f[k1] - f[k]).astype(float)
    w = np.divide(g[k] - f[k], span, out=np.zeros(len(k)), where=span > 0)
    out = df.iloc[np.where(w < 0.5, k, k1)].reset_index(drop=True)
    for col in ("s", "d", "v", "a"):
        x = df[col].to_numpy()
        out[col] = x[k] + w * (x[k1] - x[k])
    out["frame"] = g[k] // step_frames
    return out


# --------------------------------------------------------------------------- location / road
def _detect_location(df: pd.DataFrame, given: str | None, stated: str | None) -> tuple[str, str]:
    """(location, how it was decided)."""
    if stated:
        return stated, "the file's Location column"
    if given:
        return given, "the location= option"
    if "Global_X" in df:
        gx = float(np.median(df["Global_X"].to_numpy()))
        gy = float(np.median(df["Global_Y"].to_numpy()))
        labels = set(np.unique(df["Lane_ID"].to_numpy()).astype(int).tolist())
        if 5.9e6 < gx < 6.2e6 and 2.0e6 < gy < 2.25e6:
            return "i-80", "Global_X/Global_Y (California State Plane zone III, Emeryville)"
        if 6.3e6 < gx < 6.6e6 and 1.8e6 < gy < 1.95e6:
            if labels <= set(range(1, 9)):
                return "us-101", "Global_X/Global_Y (Los Angeles) and lane labels 1-8"
            return "lankershim", "Global_X/Global_Y (Los Angeles) and turn-bay lane labels"
        if 2.1e6 < gx < 2.35e6 and 1.3e6 < gy < 1.45e6:
            return "peachtree", "Global_X/Global_Y (Georgia State Plane, Atlanta)"
    return "", "unknown (no Location column, option or known coordinates)"


def _lane_order(df: pd.DataFrame, location: str) -> tuple[list[int], dict[int, str], list[str]]:
    """NGSIM labels from left to right and the kind of each; known freeways use their
    layout (all main lanes kept even if empty), others are ordered by observed position."""
    present = sorted(int(x) for x in np.unique(df["source_lane"].to_numpy()))
    info = LOCATIONS.get(location)
    notes: list[str] = []
    if info and info["order"]:
        order = [l for l in info["order"] if l in present or l <= info["main"]]
        unknown = [l for l in present if l not in info["order"]]
        if unknown:
            notes.append(f"lane label(s) {unknown} are not in the {location} layout; "
                         "placed right of the others as 'aux'")
            order += unknown
        kinds = {l: info["kinds"].get(l, "main" if l <= info["main"] else "aux") for l in order}
        return order, kinds, notes
    if df["_has_x"].iloc[0]:
        centre = df.groupby("source_lane")["d"].median()
        order = sorted(present, key=lambda l: (-centre[l], l))
        notes.append("lanes ordered left to right by their median lateral position")
    else:
        order = present
    return order, {l: "main" for l in order}, notes


def _build_road(df: pd.DataFrame, order: list[int], kinds: dict[int, str], has_x: bool,
                from_left_edge: bool, location: str
                ) -> tuple[Road, dict[int, int], float, list[str]]:
    """Lanes with borders estimated from the lateral positions (12 ft lanes otherwise) and
    s-extents from the data; label -> SUMO index (leftmost label = highest index); the
    shift to subtract from ``d`` so the left edge is at ``d = 0``."""
    notes: list[str] = []
    n = len(order)
    index = {lab: n - 1 - k for k, lab in enumerate(order)}
    centre = df.groupby("source_lane")["d"].median() if has_x else pd.Series(dtype=float)
    counts = df.groupby("source_lane").size()
    c = [float(centre[l]) if has_x and l in centre.index and counts[l] >= 5 else math.nan
         for l in order]
    mains = [k for k, l in enumerate(order) if kinds[l] == "main"]
    diffs = [c[k] - c[k + 1] for k in mains[:-1] if k + 1 in mains
             and not math.isnan(c[k]) and not math.isnan(c[k + 1])]
    w0 = float(np.median(diffs)) if diffs else DEFAULT_LANE_WIDTH
    if not 2.5 <= w0 <= 5.5:
        w0 = DEFAULT_LANE_WIDTH
    if has_x:
        notes.append(f"lane borders estimated from Local_X (typical width {w0:.2f} m)")
    else:
        notes.append(f"no lateral positions in the data: {DEFAULT_LANE_WIDTH} m (12 ft) lanes "
                     "assumed and every vehicle put at its lane centre")
    # NGSIM's Local_X = 0 is the left edge; otherwise put the left edge half a lane left of
    # the leftmost lane's centre and shift everything so that edge is d = 0
    shift = 0.0 if from_left_edge or math.isnan(c[0]) else c[0] + w0 / 2
    c = [x - shift for x in c]
    left = 0.0
    s = df["s"].to_numpy()
    s_back = s - df["length"].to_numpy()
    s_min, s_max = float(np.floor(s_back.min())) + 0.0, float(np.ceil(s.max())) + 0.0
    lanes = []
    for k, lab in enumerate(order):
        right = left - w0
        if k + 1 < n and not math.isnan(c[k]) and not math.isnan(c[k + 1]):
            mid = 0.5 * (c[k] + c[k + 1])
            if 2.0 <= left - mid <= 6.0:
                right = mid
        elif not math.isnan(c[k]) and 2.5 <= 2 * (left - c[k]) <= 5.5:
            right = left - 2 * (left - c[k])
        if kinds[lab] == "main":
            s0, s1 = s_min, s_max
        else:
            m = df["source_lane"].to_numpy() == lab
            s0 = float(np.floor(s_back[m].min())) if m.any() else s_min
            s1 = float(np.ceil(s[m].max())) + 0.0 if m.any() else s_max
        lanes.append(Lane(index=index[lab], width=round(left - right, 4), d_right=round(right, 4),
                          d_left=round(left, 4), s_start=s0, s_end=s1, kind=kinds[lab],
                          source_lane=lab))
        left = right
    lanes.sort(key=lambda l: l.index)
    name = LOCATIONS.get(location, {}).get("name", location or "road")
    return Road(lanes=tuple(lanes), s_min=s_min, s_max=s_max, name=name), index, shift, notes


# --------------------------------------------------------------------------- normalisation
def _split_reused_ids(df: pd.DataFrame, max_gap_frames: int) -> tuple[pd.DataFrame, list[str]]:
    """One Tracks vehicle per run of a source id without a gap > ``max_gap_frames``: NGSIM
    reuses ids within a file. The first run keeps the source id; later runs get
    ``source_id + k * stride`` (stride a power of ten above every id)."""
    df = df.sort_values(["_src", "frame"], kind="stable").reset_index(drop=True)
    src = df["_src"].to_numpy()
    f = df["frame"].to_numpy()
    new = np.ones(len(df), dtype=bool)
    new[1:] = (src[1:] != src[:-1]) | (f[1:] - f[:-1] > max_gap_frames)
    first_of_src = np.ones(len(df), dtype=bool)
    first_of_src[1:] = src[1:] != src[:-1]
    run = np.cumsum(new)
    run_of_src_start = np.maximum.accumulate(np.where(first_of_src, run, 0))
    k = run - run_of_src_start  # 0 for the first run of each source id
    stride = 10 ** max(6, len(str(int(src.max()))) + 1)
    df["vehicle_id"] = src + k * stride
    notes = []
    n_split = int(np.unique(src[k > 0]).size)
    if n_split:
        notes.append(f"{n_split} vehicle id(s) reused within the file (frame gap > "
                     f"{max_gap_frames} frames) were split into separate vehicles; "
                     f"later ones got id + k*{stride}; source_id keeps the original")
    return df, notes


def _stated_leaders(df: pd.DataFrame) -> tuple[np.ndarray, list[str]]:
    """Preceding (a source id) -> Tracks vehicle id at that frame; named but absent, or in
    another lane, becomes a marker that :func:`reconcile_leaders` replaces."""
    key = pd.MultiIndex.from_arrays([df["_src"].to_numpy(), df["frame"].to_numpy()])
    table = pd.DataFrame({"vid": df["vehicle_id"].to_numpy(), "lane": df["lane"].to_numpy()},
                         index=key)
    table = table[~table.index.duplicated()]
    pre = df["_pre"].to_numpy()
    probe = pd.MultiIndex.from_arrays([pre, df["frame"].to_numpy()])
    hit = table.reindex(probe)
    vid = hit["vid"].to_numpy()
    lane = hit["lane"].to_numpy()
    named = pre > 0
    found = named & ~np.isnan(vid)
    same_lane = found & (lane == df["lane"].to_numpy())
    out = np.full(len(df), NO_LEADER, dtype=np.int64)
    out[named] = _ABSENT
    out[same_lane] = vid[same_lane].astype(np.int64)
    notes = []
    other = int((found & ~same_lane).sum())
    if other:
        notes.append(f"(of those, {other} row(s) name a Preceding vehicle that is in another "
                     "lane at that frame)")
    return out, notes


def _impute_lengths(df: pd.DataFrame) -> np.ndarray:
    """Per vehicle: min(4.6 m, 0.9 x the smallest front-to-front spacing to any follower
    that has it as leader), so a replay never overlaps two vehicles that did not collide."""
    lead = df["leader_id"].to_numpy()
    has = lead != NO_LEADER
    key = pd.MultiIndex.from_arrays([df["vehicle_id"].to_numpy(), df["frame"].to_numpy()])
    s_of = pd.Series(df["s"].to_numpy(), index=key)
    s_lead = s_of.reindex(pd.MultiIndex.from_arrays([lead[has], df["frame"].to_numpy()[has]]))
    spacing = pd.Series(s_lead.to_numpy() - df["s"].to_numpy()[has], index=lead[has])
    min_sp = spacing.groupby(level=0).min()
    cap = np.minimum(IMPUTED_LENGTH, 0.9 * min_sp)
    return pd.Series(df["vehicle_id"].to_numpy()).map(cap).fillna(IMPUTED_LENGTH).to_numpy()


def _normalise(path: Path, fmt: str, raw: pd.DataFrame, options: dict[str, Any],
               location: str, how: str, clock: str, notes: list[str]) -> Tracks:
    """Shared second half of every NGSIM reader: raw columns (file units) -> Tracks."""
    has_x = "Local_X" in raw
    df = pd.DataFrame({
        "_src": raw["Vehicle_ID"].to_numpy().astype(np.int64),
        "_row": raw["_row"].to_numpy().astype(np.int64),
        "s": raw["Local_Y"].to_numpy() * FT,
        "v": raw["v_Vel"].to_numpy() * FT,
        "a": raw["v_Acc"].to_numpy() * FT,
        "source_lane": raw["Lane_ID"].to_numpy().astype(np.int64),
        "_pre": raw["Preceding"].to_numpy().astype(np.int64),
    })
    df["_has_x"] = has_x
    reversed_axis = _runs_against_local_y(raw)
    if reversed_axis:  # e.g. southbound on Peachtree: s must grow in the driving direction
        df["s"] = -df["s"]
        notes.append("vehicles drive towards decreasing Local_Y: s = -Local_Y and d = Local_X "
                     "+ const (left of these drivers is +Local_X), the left edge put half a "
                     "lane left of the leftmost lane's median position")
    if has_x:
        x = raw["Local_X"].to_numpy() * FT
        df["d"] = x if reversed_axis else -x
        df["length"] = raw["v_Length"].to_numpy() * FT
        df["width"] = raw["v_Width"].to_numpy() * FT
        cls = raw["v_Class"].to_numpy().astype(np.int64)
        df["vclass"] = pd.Series(cls).map(VCLASS).fillna("passenger").to_numpy()
        odd = int((~np.isin(cls, list(VCLASS))).sum())
        if odd:
            notes.append(f"{odd} row(s) with an unknown v_Class were taken as cars")
    else:
        df["d"] = 0.0
        df["length"] = IMPUTED_LENGTH
        df["width"] = IMPUTED_WIDTH
        df["vclass"] = "passenger"
    # ---- the clock
    dt = NGSIM_DT_MS / 1000.0
    if clock == "frame":
        df["frame"] = raw["Frame_ID"].to_numpy().astype(np.int64)
    elif clock == "periods":
        df["frame"], n_periods, stride = _period_frames(raw)
        notes.append(f"the file holds {n_periods} recording periods (Global_Time - 100 ms x "
                     f"Frame_ID takes {n_periods} values); Frame_ID is the clock within each, "
                     f"and period k (by Global_Time) starts at frame Frame_ID + k*{stride}")
    else:
        frames, step = _global_time_frames(raw)
        df["frame"] = frames
        dt = step / 1000.0
        notes.append(f"Frame_ID is not a shared clock in this file (Global_Time - 100 ms x "
                     f"Frame_ID varies); Global_Time was used, dt = {dt:g} s")
    # ---- validation of the values as read, before anything is derived from them
    validate(df.assign(vehicle_id=df["_src"], source_id=df["_src"], time=df["frame"] * dt),
             path, rows=df["_row"].to_numpy(), source_columns=_source_names(fmt))
    src_sorted = df.sort_values(["_src", "frame"], kind="stable")
    steps = np.diff(src_sorted["frame"].to_numpy())[
        (np.diff(src_sorted["_src"].to_numpy()) == 0)]
    steps = steps[steps > 0]
    if (clock != "frame" and options.get("resample", True) and len(steps)
            and np.median(steps) > 1 and np.mean(steps == np.median(steps)) > 0.9):
        k = int(np.median(steps))
        df = _resample_to_grid(df, k)
        dt *= k
        notes.append(f"each vehicle was sampled every {k} frames with its own phase; positions, "
                     f"speeds and accelerations were linearly interpolated onto one shared "
                     f"{dt:g} s grid (discrete columns from the nearer sample)")
    max_gap = max(1, int(round(float(options.get("max_gap_s") or 1.0) / dt)))
    df, split_notes = _split_reused_ids(df, max_gap)
    notes += split_notes
    df["time"] = df["frame"] * dt
    df["source_id"] = df["_src"]
    df["leader_id"] = NO_LEADER
    tr = options.get("time_range")
    if tr is not None:
        t = df["time"].to_numpy()
        df = df[(t >= float(tr[0]) - 1e-9) & (t <= float(tr[1]) + 1e-9)].reset_index(drop=True)
        notes.append(f"kept time range {float(tr[0]):g}-{float(tr[1]):g} s")
        if df.empty:
            raise InputError(f"no rows in time_range {tuple(tr)} s", file=path)
    df, short = drop_short_vehicles(df, int(options.get("min_frames") or 2))
    notes += short
    if df.empty:
        raise InputError("no vehicle is left after dropping vehicles seen in fewer than 2 frames",
                         file=path)
    # ---- lanes and the road
    order, kinds, lane_notes = _lane_order(df, location)
    notes += lane_notes
    road, index, shift, road_notes = _build_road(df, order, kinds, has_x, not reversed_axis,
                                                 location)
    notes += road_notes
    df["d"] = df["d"] - shift
    df["lane"] = df["source_lane"].map(index).to_numpy().astype(np.int64)
    if not has_x:
        centre = {l.index: 0.5 * (l.d_left + l.d_right) for l in road.lanes}
        df["d"] = df["lane"].map(centre).to_numpy()
    # ---- smoothing (optional), then leaders on the final positions
    method = options.get("smooth")
    if method:
        df = smooth_tracks(df, method, dt, options.get("smooth_window_s"))
        win = options.get("smooth_window_s")
        notes.append(f"positions smoothed ({method}{'' if win is None else f', window {win} s'}); "
                     "v and a re-derived from them by central differences")
    else:
        notes.append("speeds and accelerations are the data's own (noisy; smooth= not applied)")
    stated, lead_notes = _stated_leaders(df)
    leaders, rec_notes = reconcile_leaders(df, stated)
    df["leader_id"] = leaders
    notes += rec_notes + lead_notes
    if not has_x:
        df["length"] = _impute_lengths(df)
        notes.append(f"no vehicle lengths in the data: each imputed as min({IMPUTED_LENGTH} m, "
                     "0.9 x its smallest front-to-front spacing to a follower) so the replay "
                     f"never overlaps vehicles that did not collide; width {IMPUTED_WIDTH} m")
        road = _build_road(df, order, kinds, has_x, not reversed_axis, location)[0]
    info = LOCATIONS.get(location, {})
    notes.insert(0, f"location {location or 'unknown'} decided from {how}")
    meta = TracksMeta(dt=dt, dataset="ngsim", location=location,
                      direction=str(options.get("_direction") or info.get("direction", "")),
                      source_files=(str(path),), notes=tuple(notes))
    return Tracks(df=normalise(df), meta=meta, road=road, extra={"format": fmt})


def _runs_against_local_y(raw: pd.DataFrame) -> bool:
    """Most vehicles' Local_Y decreases with Frame_ID (judged on consecutive samples)."""
    r = raw.sort_values(["Vehicle_ID", "Frame_ID"], kind="stable")
    same = np.diff(r["Vehicle_ID"].to_numpy()) == 0
    dy = np.diff(r["Local_Y"].to_numpy())[same]
    dy = dy[dy != 0]
    return bool(len(dy)) and float(np.mean(dy < 0)) > 0.5


def _source_names(fmt: str) -> dict[str, str]:
    if fmt == "ngsim":
        return {"s": "6 (Local_Y)", "d": "5 (Local_X)", "v": "12 (v_Vel)", "a": "13 (v_Acc)",
                "length": "9 (v_Length)", "width": "10 (v_Width)", "time": "4 (Global_Time)"}
    names = {"s": "Local_Y", "d": "Local_X", "v": "v_Vel", "a": "v_Acc", "length": "v_length",
             "width": "v_Width", "time": "Frame_ID"}
    return names


# --------------------------------------------------------------------------- entry point
def read(path: Path, fmt: str = "ngsim", **options: Any) -> Tracks:
    """Read an NGSIM file (``fmt`` = ``ngsim``, ``ngsim-csv`` or ``ngsim-coifman-li``).

    Options: ``location`` (export: which Location; raw: overrides the coordinate guess),
    ``direction`` (export: which Direction code/name when several), ``time_range`` ((t0, t1)
    in s of the Tracks clock; rows are filtered while reading), ``smooth`` (None, "savgol",
    "ema") and ``smooth_window_s``, ``resample`` (default True: put per-vehicle-phase
    samples on one grid), ``clock`` ("auto", "frame", "global_time"), ``max_gap_s``
    (frame gap that splits a reused id, default 1 s), ``chunksize``, ``min_frames``.
    """
    path = Path(path)
    if not path.exists():
        raise InputError("no such file", file=path)
    if path.is_dir() or path.stat().st_size == 0:
        raise InputError("file is empty" if path.is_file() else "is a directory", file=path)
    _check_options(options)
    opts = dict(options)
    notes: list[str] = []
    if fmt == "ngsim-coifman-li":
        raw = _read_coifman_li(path, opts)
        _nonempty(raw, path)
        return _normalise(path, fmt, raw, opts, "i-80",
                          "the Coifman & Li layout (an I-80 re-extraction only)", "frame", notes)
    if fmt not in ("ngsim", "ngsim-csv"):
        raise InputError(f"the NGSIM reader does not read format {fmt!r}", file=path)
    forced = opts.get("clock", "auto")

    def load(clock: str) -> tuple[pd.DataFrame, list[str], bool]:
        if fmt == "ngsim":
            return _with_notes(_read_raw(path, opts, clock))
        return _read_csv_export(path, opts, clock)

    raw, notes, filtered = load(forced)
    clock = forced if forced != "auto" else (_clock_of(raw) if not raw.empty else "frame")
    if filtered and clock != "frame":  # rows were cut on Frame_ID, which is not the clock
        raw, notes, _ = load(clock)
    _nonempty(raw, path)
    if fmt == "ngsim-csv":
        stated = str(raw["Location"].iloc[0])
        if "Direction" in raw and raw["Direction"].nunique() == 1:
            opts["_direction"] = DIRECTIONS.get(int(raw["Direction"].iloc[0]), "")
        return _normalise(path, fmt, raw, opts, stated, "the file's Location column", clock, notes)
    given = _canonical_location(opts.get("location"))
    location, how = _detect_location(raw, given, None)
    return _normalise(path, fmt, raw, opts, location, how, clock, notes)


def _with_notes(result: tuple[pd.DataFrame, bool]) -> tuple[pd.DataFrame, list[str], bool]:
    return result[0], [], result[1]


def _nonempty(raw: pd.DataFrame, path: Path) -> None:
    if raw.empty:
        raise InputError("no data rows (after the requested location/time filters)", file=path)
