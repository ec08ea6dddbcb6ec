"""Physical bounds and reader-level facts (issue 12, items 3 and 9): every reproducer is a
file built here from a committed fixture or from scratch, refused in one line naming file,
row and column - or, with allow_implausible, kept and counted in the notes."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sumo_pf.data.readers import read
from sumo_pf.data.readers.cfpairs import I80_COLUMNS, read_pairs
from sumo_pf.data.schema import BOUNDS, MAX_FRAME_SPAN
from sumo_pf.data.tracks import Tracks, TracksMeta, check_tracks, lane_road
from sumo_pf.errors import InputError

RAW = "ngsim/i80_18col_40-46s.txt"
COIFMAN = "ngsim/i80_coifman-li_frames1000-1299.csv"


def _raw_with(fixtures: Path, tmp_path: Path, col: int, value: str, line: int | None = 1) -> Path:
    """The 18-column fixture with field ``col`` (1-based) set to ``value`` on ``line``
    (every line when None)."""
    lines = (fixtures / RAW).read_text().splitlines()
    for k in range(len(lines)) if line is None else [line - 1]:
        f = lines[k].split(",")
        f[col - 1] = value
        lines[k] = ",".join(f)
    out = tmp_path / "x.txt"
    out.write_text("\n".join(lines) + "\n")
    return out


def _refused(path: Path, match: str, row: int | None = None, column: str | None = None,
             **opts) -> InputError:
    with pytest.raises(InputError) as info:
        read(path, **opts)
    e = info.value
    assert match in e.message, e.one_line()
    assert e.file == str(path)
    if row is not None:
        assert e.row == row, e.one_line()
    if column is not None:
        assert column in str(e.column), e.one_line()
    assert "\n" not in e.one_line()
    return e


# ----------------------------------------------------------------------------- NGSIM raw
def test_local_x_1e9_is_refused_before_sumo_sees_it(fixtures, tmp_path):
    # the segfault input: awk '{$5="1e9"}' on every line
    p = _raw_with(fixtures, tmp_path, 5, "1e9", line=None)
    _refused(p, "not a position on a road", row=1, column="Local_X")
    # a flag for implausible values cannot let it through: it is a hard bound
    _refused(p, "not a position on a road", row=1, column="Local_X", allow_implausible=True)


def test_local_y_1e12_one_row_is_refused_with_its_row(fixtures, tmp_path):
    p = _raw_with(fixtures, tmp_path, 6, "1e12", line=7)
    _refused(p, "not a position on a road", row=7, column="Local_Y")


def test_negative_width_refused_or_kept_and_counted(fixtures, tmp_path):
    p = _raw_with(fixtures, tmp_path, 10, "-3.28", line=3)
    _refused(p, "implausibly small vehicle width", row=3, column="v_Width")
    t = read(p, allow_implausible=True)
    note = [n for n in t.meta.notes if n.startswith("allow_implausible")]
    assert len(note) == 1 and "1 implausible row(s)" in note[0] and "width" in note[0]
    assert (t.df["width"] < 0).sum() == 1  # marked, not altered


def test_plausible_input_gets_no_implausible_note(fixtures):
    t = read(fixtures / RAW, allow_implausible=True)
    assert not [n for n in t.meta.notes if "implausible" in n]
    assert read(fixtures / RAW).df.equals(t.df)


@pytest.mark.parametrize("col,value,column,why", [
    (12, "400", "v_Vel", "absurd speed"), (12, "-10", "v_Vel", "negative speed"),
    (13, "99", "v_Acc", "absurd acceleration"), (9, "200", "v_Length", "absurd vehicle length"),
    (9, "0.5", "v_Length", "implausibly small vehicle length"), (10, "20", "v_Width", "absurd"),
    (12, "inf", "v_Vel", "not a finite number"),
])
def test_each_bound_is_enforced_with_row_and_column(fixtures, tmp_path, col, value, column, why):
    p = _raw_with(fixtures, tmp_path, col, value, line=5)
    _refused(p, why, row=5, column=column)


def test_ids_above_2_53_stay_distinct(fixtures, tmp_path):
    # ids 2^53 + k: through float64, 2^53 + 1 would become 2^53 and merge two vehicles
    raw = pd.read_csv(fixtures / COIFMAN, dtype=str)
    base = 2 ** 53
    for c in ("Vehicle_ID", "Preceding", "Following"):
        raw[c] = [str(base + int(x)) if int(x) > 0 else x for x in raw[c]]
    p = tmp_path / "big.csv"
    raw.to_csv(p, index=False)
    t, ref = read(p), read(fixtures / COIFMAN)
    assert t.n_vehicles == ref.n_vehicles
    assert set(t.df["source_id"]) == {base + int(i) for i in ref.df["source_id"].unique()}
    assert (t.df["leader_id"] != -1).sum() == (ref.df["leader_id"] != -1).sum()


@pytest.mark.parametrize("value", [str(2 ** 63), "99999999999999999999999", "-9223372036854775809"])
def test_id_beyond_int64_is_refused_in_one_line(fixtures, tmp_path, value):
    p = _raw_with(fixtures, tmp_path, 1, value, line=4)
    _refused(p, "does not fit in 64 bits", row=4, column="Vehicle_ID")


def test_id_that_is_not_an_integer_is_refused(fixtures, tmp_path):
    p = _raw_with(fixtures, tmp_path, 1, "1.5", line=4)
    _refused(p, "not an integer", row=4, column="Vehicle_ID")


def test_two_vehicles_sharing_an_id_at_overlapping_times_are_refused(fixtures, tmp_path):
    lines = (fixtures / RAW).read_text().splitlines()
    ids = [ln.split(",")[0] for ln in lines]
    a, b = ids[0], next(i for i in ids if i != ids[0])
    out = []
    for ln in lines:
        f = ln.split(",")
        if f[0] == b:
            f[0] = a
        out.append(",".join(f))
    p = tmp_path / "dup.txt"
    p.write_text("\n".join(out) + "\n")
    e = _refused(p, "used by two vehicles at overlapping times", column="Vehicle_ID")
    assert e.row is not None


# --------------------------------------------------------------------- pairs and OpenACC
def _pair_file(tmp_path: Path, t: list[float]) -> Path:
    rows = [[x, 10 + i, 10, 0, 40 + i, 10, 0, 15, 15 + i * 0, 0] for i, x in enumerate(t)]
    df = pd.DataFrame(rows, columns=I80_COLUMNS)
    df["spacing"] = df["x_leader"] - df["x_follower"] - df["leader_length"]
    p = tmp_path / "pair_f2_l1.csv"
    df.to_csv(p, index=False)
    return p


def test_pair_file_reads_when_sane(tmp_path):
    t = read(_pair_file(tmp_path, [0.0, 0.1, 0.2, 0.3]))
    assert t.n_vehicles == 2 and t.dt == pytest.approx(0.1)


def test_pair_time_jumping_back_is_refused(tmp_path):
    p = _pair_file(tmp_path, [300.0, 300.1, 300.2, 10.3, 10.4])
    _refused(p, "does not increase", row=5, column="t")


def test_one_row_pair_file_is_refused(tmp_path):
    _refused(_pair_file(tmp_path, [5.0]), "at least 2", column="t")
    with pytest.raises(InputError, match="at least 2"):
        read_pairs(_pair_file(tmp_path, [5.0]))


def _openacc(tmp_path: Path, rows: list[str]) -> Path:
    head = ["Date,8,10,2019", "Vehicle_order,A,B,", "Number_of_vehicles,2", "ACC,1",
            "Distance_setting,M", "Time,Speed1,E1,N1,Speed2,E2,N2,IVS1"]
    p = tmp_path / "acc.csv"
    p.write_text("\n".join(head + rows) + "\n")
    return p


def _acc_rows(n: int = 40) -> list[str]:
    return [f"{100 + 0.1 * k:.1f},10,{100 + k:.1f},0,10,{80 + k:.1f},0,15.5" for k in range(n)]


def test_openacc_sane_file_reads(tmp_path):
    t = read(_openacc(tmp_path, _acc_rows()))
    assert t.n_vehicles == 2


def test_openacc_truncated_row_is_refused_not_dropped(tmp_path):
    rows = _acc_rows()
    rows[10] = rows[10].rsplit(",", 3)[0]
    _refused(_openacc(tmp_path, rows), "truncated", row=17)


@pytest.mark.parametrize("text", ["inf", "-inf", "nan"])
def test_openacc_inf_is_refused_not_dropped(tmp_path, text):
    rows = _acc_rows()
    f = rows[12].split(",")
    f[1] = text
    rows[12] = ",".join(f)
    _refused(_openacc(tmp_path, rows), "not a", row=19, column="Speed1")


def test_openacc_time_jumping_back_is_refused(tmp_path):
    rows = _acc_rows()
    f = rows[20].split(",")
    f[0] = "-190.0"
    rows[20] = ",".join(f)
    _refused(_openacc(tmp_path, rows), "does not increase", row=27, column="Time")


# ------------------------------------------------------------------------- whole tables
def _table(**changes) -> Tracks:
    n = 10
    df = pd.DataFrame({"vehicle_id": [1] * n + [2] * n, "frame": list(range(n)) * 2,
                       "s": np.r_[np.arange(n) + 50.0, np.arange(n) + 20.0], "d": -1.8,
                       "lane": 0, "v": 10.0, "a": 0.0, "length": 4.5, "width": 1.8,
                       "vclass": "passenger", "leader_id": [-1] * n + [1] * n,
                       "source_id": [1] * n + [2] * n, "source_lane": 0})
    df["time"] = df["frame"] * 0.1
    for key, (i, value) in changes.items():
        df.loc[i, key] = value
    road = lane_road([(0, -3.66, 0.0)], 0.0, 100.0)
    return Tracks(df=df, meta=TracksMeta(dt=0.1, dataset="x"), road=road)


def test_a_sane_table_passes_unchanged():
    t = _table()
    assert check_tracks(t, "t") is t


@pytest.mark.parametrize("change,match", [
    ({"s": (3, np.nan)}, "not a finite number"), ({"time": (3, 7.0)}, "not frame x dt"),
    ({"lane": (3, 99)}, "not a lane of the road"), ({"leader_id": (12, 77)}, "names no vehicle"),
    ({"frame": (5, MAX_FRAME_SPAN + 10)}, "frames after"),
    ({"frame": (4, 3)}, "second row"), ({"s": (2, 5e6)}, "beyond"),
])
def test_hard_rules_refuse_even_when_implausible_is_allowed(change, match):
    t = _table(**change)
    if "frame" in change:
        t.df["time"] = t.df["frame"] * 0.1
    for allow in (False, True):
        with pytest.raises(InputError, match=match) as info:
            check_tracks(t, "tracks.parquet", allow)
        assert info.value.file == "tracks.parquet" and "vehicle" in info.value.message


@pytest.mark.parametrize("change,match", [
    ({"v": (3, 1e12)}, "absurd speed"), ({"a": (3, -20.0)}, "absurd acceleration"),
    ({"s": (3, 400.0)}, "off the road"), ({"d": (3, -30.0)}, "outside the road's width"),
    ({"width": (3, -1.0)}, "vehicle width"), ({"length": (3, 31.0)}, "vehicle length"),
])
def test_implausible_rows_refused_or_counted(change, match):
    t = _table(**change)
    with pytest.raises(InputError, match=match):
        check_tracks(t, "x")
    kept = check_tracks(t, "x", allow_implausible=True)
    assert kept.df.equals(t.df)
    assert any("1 implausible row(s)" in n for n in kept.meta.notes)


def test_bad_dt_and_road_are_refused():
    from dataclasses import replace
    t = _table()
    for dt in (0.0, -1.0, float("nan"), 1e12):
        with pytest.raises(InputError, match="time step"):
            check_tracks(replace(t, meta=replace(t.meta, dt=dt)), "x")
    with pytest.raises(InputError, match="road extent"):
        check_tracks(replace(t, road=replace(t.road, s_max=3e11)), "x")


def test_leader_gap_in_recording_is_a_note_not_a_refusal():
    from dataclasses import replace
    t = _table()
    t = replace(t, df=t.df.drop(index=4).reset_index(drop=True))  # leader absent at frame 4
    out = check_tracks(t, "x")
    assert any("without a row at that frame" in n for n in out.meta.notes)


def test_bounds_table_is_documented():
    for name, b in BOUNDS.items():
        assert b.lo < b.hi and b.unit and len(b.why) > 20, name
    assert BOUNDS["v"].hi == 90.0 and BOUNDS["width"].lo == 0.5 and BOUNDS["length"].hi == 30.0
