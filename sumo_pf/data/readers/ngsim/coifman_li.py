"""The Coifman & Li (2017) re-extraction of NGSIM I-80: 8 columns with a header
(``Vehicle_ID, Frame_ID, Local_Y, v_Vel, v_Acc, Lane_ID, Preceding, Following``).

``Frame_ID`` is a shared 10 Hz clock; there is no lateral position, length or width, so
lanes are 12 ft, vehicles sit at their lane centre and lengths are imputed
(:func:`sumo_pf.data.readers.ngsim.normalise.to_tracks`). The layout exists only for I-80.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

from sumo_pf.data.readers.csvtable import csv_header, read_chunked, require_integers
from sumo_pf.data.readers.ngsim.clock import FrameFilter
from sumo_pf.data.readers.ngsim.common import (HEADER_SOURCE_COLUMNS, checked_options, chunk_rows,
                                               header_names, ids_from_text, require_rows)
from sumo_pf.data.readers.ngsim.normalise import Recording, to_tracks
from sumo_pf.data.tracks import Tracks
from sumo_pf.errors import InputError

COLUMNS = ("Vehicle_ID", "Frame_ID", "Local_Y", "v_Vel", "v_Acc", "Lane_ID", "Preceding",
           "Following")


def sniff(path: Path, head: str, fmt: str) -> bool:
    """Exactly this layout's header."""
    return header_names(head) == [c.lower() for c in COLUMNS]


def _read_rows(path: Path, options: dict[str, Any]) -> pd.DataFrame:
    cols, sp = csv_header(path, COLUMNS)
    if len(cols) != len(COLUMNS):
        raise InputError(f"header has {len(cols)} columns, expected {len(COLUMNS)}",
                         file=path, row=1)
    ids = [sp[c] for c in ("Vehicle_ID", "Preceding", "Following")]  # int64 from the text
    numeric = [sp[c] for c in COLUMNS if sp[c] not in ids]
    frames = FrameFilter(options.get("time_range"), (sp["Vehicle_ID"], sp["Frame_ID"], None), "frame")
    df = read_chunked(path, sep=",", header=True, n_fields=len(cols),
                      numeric=numeric, text_cols=ids, colname=str,
                      keep=lambda c: ids_from_text(path, frames(c), ids, str),
                      chunksize=chunk_rows(options))
    if df.empty:
        return df
    require_integers(path, df, [sp[c] for c in ("Frame_ID", "Lane_ID")], str)
    return df.rename(columns={v: k for k, v in sp.items()})


def read(path: Path, fmt: str = "ngsim-coifman-li", **options: Any) -> Tracks:
    """Read a Coifman-Li file; the options of :func:`sumo_pf.data.readers.ngsim.raw.read`
    (``clock`` is accepted but Frame_ID is always the clock here)."""
    path = Path(path)
    opts = checked_options(path, options)
    raw = _read_rows(path, opts)
    require_rows(raw, path)
    rec = Recording(path=path, fmt=fmt, source_columns=HEADER_SOURCE_COLUMNS, location="i-80",
                    how="the Coifman & Li layout (an I-80 re-extraction only)", clock="frame")
    return to_tracks(raw, rec, opts)
