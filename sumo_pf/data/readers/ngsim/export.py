"""The data.transportation.gov NGSIM CSV export: 25 columns with a header (``Vehicle_ID``
... ``Location``, plus ``O_Zone``, ``D_Zone``, ``Int_ID``, ``Section_ID``, ``Direction``,
``Movement``). One file may hold several locations and directions: one of each is read."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sumo_pf.data.readers.csvtable import csv_header, read_chunked, require_integers
from sumo_pf.data.readers.ngsim.clock import FrameFilter, load_on_clock
from sumo_pf.data.readers.ngsim.common import (HEADER_SOURCE_COLUMNS, canonical_location,
                                               checked_options, chunk_rows, header_names,
                                               ids_from_text, require_rows)
from sumo_pf.data.readers.ngsim.normalise import Recording, to_tracks
from sumo_pf.data.tracks import Tracks
from sumo_pf.errors import InputError

#: the export's columns this reader uses (the others may hold anything, even nothing)
NEEDED = ("Vehicle_ID", "Frame_ID", "Global_Time", "Local_X", "Local_Y", "Global_X",
          "Global_Y", "v_length", "v_Width", "v_Class", "v_Vel", "v_Acc", "Lane_ID",
          "Direction", "Preceding", "Location")
#: NGSIM's Direction codes in the export
DIRECTIONS = {1: "eastbound", 2: "northbound", 3: "westbound", 4: "southbound"}


def sniff(path: Path, head: str, fmt: str) -> bool:
    """A header naming at least the id, frame, position, lane and Location columns."""
    cols = set(header_names(head))
    return {"vehicle_id", "frame_id", "local_y", "lane_id", "location"} <= cols


class _LocationFilter:
    """Chunk filter: canonical ``Location`` names, only the wanted one kept, every one
    seen remembered (to name them when the choice is missing or wrong)."""

    def __init__(self, column: str, want: str | None, then: FrameFilter) -> None:
        self.column, self.want, self.then = column, want, then
        self.seen: set[str] = set()

    def __call__(self, c: pd.DataFrame) -> pd.DataFrame:
        loc = c[self.column].map(canonical_location)
        c = c.assign(**{self.column: loc})
        self.seen.update(loc.unique().tolist())
        if self.want is not None:
            c = c[loc.to_numpy() == self.want]
        return self.then(c)

    def check(self, path: Path) -> None:
        available = ", ".join(sorted(self.seen)) or "none"
        if self.want is not None and self.want not in self.seen:
            raise InputError(f"--location {self.want!r} is not in the file; it holds: {available}",
                             file=path, column=self.column)
        if self.want is None and len(self.seen) > 1:
            raise InputError(f"the file holds several locations ({available}); choose one with "
                             "--location (location= in Python)", file=path, column=self.column)


def _read_rows(path: Path, options: dict[str, Any], clock: str
               ) -> tuple[pd.DataFrame, list[str], bool]:
    cols, sp = csv_header(path, NEEDED)
    ids = [sp["Vehicle_ID"], sp["Preceding"]]  # int64 from the text, never through float
    numeric = [sp[c] for c in NEEDED if c != "Location" and sp[c] not in ids]
    # every column is parsed (pandas ignores extra fields on a line when usecols is a
    # subset); those not used are kept as text, so they may hold anything, even nothing
    loc_col = sp["Location"]
    time_keep = FrameFilter(options.get("time_range"),
                            (sp["Vehicle_ID"], sp["Frame_ID"], sp["Global_Time"]), clock)
    keep = _LocationFilter(loc_col, canonical_location(options.get("location")), time_keep)
    text_cols = [c for c in cols if c not in numeric]
    checked = numeric + ids + ([loc_col, cols[-1]] if cols[-1] not in numeric else [loc_col])
    df = read_chunked(path, sep=",", header=True, n_fields=len(cols),
                      numeric=numeric, text_cols=text_cols, colname=str,
                      keep=lambda c: ids_from_text(path, keep(c), ids, str),
                      checked=list(dict.fromkeys(checked)), chunksize=chunk_rows(options))
    keep.check(path)
    if df.empty:
        return df, [], time_keep.applied
    require_integers(path, df, [sp[c] for c in ("Frame_ID", "v_Class", "Lane_ID", "Direction")],
                     str)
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


def _select_direction(path: Path, df: pd.DataFrame, direction: Any
                      ) -> tuple[pd.DataFrame, list[str]]:
    present = sorted(int(x) for x in np.unique(df["Direction"].to_numpy()))
    names = ", ".join(f"{DIRECTIONS.get(c, c)} ({c})" for c in present)
    code = _direction_code(direction)
    if code is None:
        if len(present) > 1:
            raise InputError(f"the file holds several directions ({names}); choose one with "
                             "--direction (direction= in Python)", file=path, column="Direction")
        return df, []
    if code not in present:
        raise InputError(f"--direction {direction!r} is not in the file; it holds: {names}",
                         file=path, column="Direction")
    kept = df[df["Direction"].to_numpy() == code].reset_index(drop=True)
    return kept, [f"kept direction {DIRECTIONS.get(code, code)} ({len(kept)} of {len(df)} rows)"]


def read(path: Path, fmt: str = "ngsim-csv", **options: Any) -> Tracks:
    """Read one location and direction of an export file. Options: ``location`` (which
    Location, when several), ``direction`` (which Direction code or name, when several),
    and those of :func:`sumo_pf.data.readers.ngsim.raw.read`."""
    path = Path(path)
    opts = checked_options(path, options)
    raw, notes, clock = load_on_clock(lambda c: _read_rows(path, opts, c),
                                      opts.get("clock", "auto"))
    require_rows(raw, path)
    direction = ""
    if "Direction" in raw and raw["Direction"].nunique() == 1:
        direction = DIRECTIONS.get(int(raw["Direction"].iloc[0]), "")
    rec = Recording(path=path, fmt=fmt, source_columns=HEADER_SOURCE_COLUMNS,
                    location=str(raw["Location"].iloc[0]), how="the file's Location column",
                    clock=clock, notes=notes, direction=direction)
    return to_tracks(raw, rec, opts)
