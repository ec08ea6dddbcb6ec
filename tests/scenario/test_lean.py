"""What keeps a whole recording's memory down changes no byte: the FCD written in pieces of
any size, the table loaded with shared class strings, the filter fed only its columns."""
from __future__ import annotations

import numpy as np
import pandas as pd

import sumo_pf.sumo.files as files
from sumo_pf.cli.estimate import ESTIMATE_COLUMNS, drivers_with_context, lean
from sumo_pf.data.schema import COLUMNS
from sumo_pf.estimation.config import default_config
from sumo_pf.estimation.pf.estimate import estimate
from sumo_pf.scenario.folder import Scenario

from tests.helpers import ROOT

SAMPLE = ROOT / "scenarios" / "i80-sample"


def test_fcd_pieces_do_not_depend_on_the_piece_size(monkeypatch):
    """Pieces end inside a timestep (rows, not frames): the text joined is the same."""
    sc = Scenario.load(SAMPLE)
    f0, f1 = sc.tracks.frames
    args = (sc.tracks.df, sc.network, f0, sc.dt, f1, sc.tracks.road)
    whole = files.fcd_xml(*args)
    monkeypatch.setattr(files, "FCD_CHUNK_ROWS", 7)
    pieces = list(files.fcd_pieces(*args))
    assert len(pieces) > 100 and "".join(pieces) == whole
    # and it is the scenario's own FCD file, written by convert
    assert whole == sc.fcd_file.read_text(encoding="utf-8")


def test_first_rows_are_each_vehicles_entry_in_depart_order():
    df = Scenario.load(SAMPLE).tracks.df.sample(frac=1.0, random_state=1)  # any row order
    first = files.first_rows(df)
    want = (df.sort_values(["vehicle_id", "frame"], kind="stable").drop_duplicates("vehicle_id")
            .sort_values(["frame", "vehicle_id"], kind="stable").reset_index(drop=True))
    pd.testing.assert_frame_equal(first, want)


def test_load_shares_one_string_per_class():
    df = Scenario.load(SAMPLE).tracks.df
    assert dict(df.dtypes.astype(str)) == {c: ("object" if t == "object" else t) for c, t in COLUMNS.items()}
    cls = df["vclass"].to_numpy()
    assert len({id(x) for x in cls}) == len(set(cls.tolist()))


def test_the_filter_on_the_lean_table_gives_the_same_drivers():
    tracks = Scenario.load(SAMPLE).tracks
    small = lean(tracks)
    assert list(small.df.columns) == list(ESTIMATE_COLUMNS)
    cfg = default_config(n_particles=64)
    out = []
    for t in (tracks, small):
        est = estimate(t, window=(0.0, 2.0), config=cfg, seed=5)
        drivers_with_context(est, t)
        out.append(est.drivers)
    pd.testing.assert_frame_equal(out[0], out[1])
    assert np.isfinite(out[0]["length"]).all()
