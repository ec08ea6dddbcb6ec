"""NGSIM readers on the real files (../shared/data) and on the committed real fixtures.

Expected values are computed here from the raw text of specific lines, never copied from
a run: 1 ft = 0.3048 m, s = Local_Y, d = -Local_X, NGSIM lane 1 = the highest SUMO index.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sumo_pf.errors import InputError
from sumo_pf.data.readers import detect, read
from sumo_pf.data.readers.ngsim.common import FT
from sumo_pf.data.tracks import NO_LEADER, gaps

CL_REAL = "ngsim/i80-0400-0415_camera6_coifman-li_part1.csv"
RAW_REAL = "ngsim/i80-0400-0415_first60s_downsampled_18col.txt"
DOT_REAL = "ngsim/peachtree_dot-export_5000-random-rows.csv"
CL_FIX = "ngsim/i80_coifman-li_frames1000-1299.csv"
RAW_FIX = "ngsim/i80_18col_40-46s.txt"
DOT_FIX = "ngsim/peachtree_dot-export_first200rows.csv"


@pytest.fixture(params=["fixture", "real"])
def where(request, fixtures):
    """Run a test on the committed fixture and on the real file in ../shared/data."""
    if request.param == "real":
        return request.getfixturevalue("shared_data")
    return fixtures


def _pick(n_lines: int, first: int) -> list[int]:
    """A few spread-out 1-based data lines (first, middle, last)."""
    return sorted({first, (first + n_lines) // 2, n_lines})


def _fields(path: Path, line: int) -> list[str]:
    text = path.read_text().splitlines()[line - 1]
    return text.strip().split(",") if "," in text else text.split()


def _row(df: pd.DataFrame, source_id: int, frame_mask: np.ndarray) -> pd.Series:
    hit = df[(df["source_id"] == source_id) & frame_mask]
    assert len(hit) == 1, hit
    return hit.iloc[0]


def _assert_leaders_consistent(df: pd.DataFrame) -> None:
    """Every stated leader is present at that frame, in the same lane, and ahead."""
    has = df["leader_id"].to_numpy() != NO_LEADER
    assert has.any()
    key = pd.MultiIndex.from_arrays([df["vehicle_id"], df["frame"]])
    table = pd.DataFrame({"s": df["s"].to_numpy(), "lane": df["lane"].to_numpy()}, index=key)
    probe = pd.MultiIndex.from_arrays([df["leader_id"][has], df["frame"][has]])
    lead = table.reindex(probe)
    assert lead["s"].notna().all()
    assert (lead["lane"].to_numpy() == df["lane"][has].to_numpy()).all()
    assert (lead["s"].to_numpy() > df["s"][has].to_numpy()).all()


def _assert_lane_mapping(tracks, freeway: bool = True) -> None:
    """Freeway: NGSIM lane 1 (leftmost) is the highest SUMO index and indices fall with the
    label. Arterial (turn bays labelled 11, 31 ...): indices follow the lateral position."""
    df = tracks.df
    top = tracks.road.n_lanes - 1
    if freeway:
        assert (df.loc[df["source_lane"] == 1, "lane"] == top).all()
        assert tracks.road.lane(top).source_lane == 1
        main = sorted((l for l in tracks.road.lanes if l.kind == "main"),
                      key=lambda l: l.source_lane)
        assert [l.index for l in main] == sorted((l.index for l in main), reverse=True)
    else:
        med = df.groupby("lane")["d"].median()
        assert med.index.tolist() == sorted(med.index) and med.is_monotonic_increasing
    for l in tracks.road.lanes:  # the data's label kept with the index
        assert (df.loc[df["lane"] == l.index, "source_lane"] == l.source_lane).all()
    for lane in tracks.road.lanes:  # borders contiguous from d = 0 going right
        assert lane.d_left > lane.d_right
    assert max(l.d_left for l in tracks.road.lanes) == 0.0


# ------------------------------------------------------------------ Coifman & Li
def test_coifman_li_units_lanes_leaders(where):
    path = where / (CL_REAL if where.name == "data" else CL_FIX)
    assert detect(path) == "ngsim-coifman-li"
    tracks = read(path)
    df = tracks.df
    assert tracks.dt == 0.1 and tracks.meta.location == "i-80"
    n_lines = len(path.read_text().splitlines())
    for line in _pick(n_lines, 2):
        vid, frame, y, vel, acc, lane, pre, fol = _fields(path, line)
        r = _row(df, int(vid), df["frame"].to_numpy() == int(frame))
        assert r["s"] == pytest.approx(float(y) * 0.3048, abs=1e-9)
        assert r["v"] == pytest.approx(float(vel) * 0.3048, abs=1e-9)
        assert r["a"] == pytest.approx(float(acc) * 0.3048, abs=1e-9)
        assert r["time"] == pytest.approx(int(frame) * 0.1)
        assert r["source_lane"] == int(lane)
        centre = tracks.road.lane(int(r["lane"]))
        assert r["d"] == pytest.approx(0.5 * (centre.d_left + centre.d_right))
    _assert_leaders_consistent(df)
    _assert_lane_mapping(tracks)
    # imputed lengths never make a follower overlap its leader
    g = gaps(df)
    assert (g[np.isfinite(g)] > 0).all()
    assert (df["length"] <= 4.6).all()
    assert any("imputed" in n for n in tracks.meta.notes)


def test_coifman_li_fixture_is_a_usable_sample(fixtures):
    """The bundled scenario needs vehicles with a leader over 3 s history + 5 s horizon."""
    df = read(fixtures / CL_FIX).df
    with_leader = df[df["leader_id"] != NO_LEADER].groupby("vehicle_id").size()
    assert (with_leader >= 80).sum() >= 10
    assert df["vehicle_id"].nunique() >= 50


def test_time_range_keeps_only_that_range(shared_data):
    path = shared_data / CL_REAL
    t = read(path, time_range=(150.0, 160.0))
    assert t.df["time"].min() >= 150.0 - 1e-9 and t.df["time"].max() <= 160.0 + 1e-9
    raw = pd.read_csv(path)
    sub = raw[(raw["Frame_ID"] >= 1500) & (raw["Frame_ID"] <= 1600)]
    counts = sub.groupby("Vehicle_ID").size()
    expected = counts[counts >= 2]
    assert t.n_vehicles == len(expected)
    assert len(t.df) == int(expected.sum())
    _assert_leaders_consistent(t.df)


# ------------------------------------------------------------------ raw 18 columns
def test_raw_units_on_own_clock(where):
    """resample=False keeps every row; frame = (Global_Time - min) / 100 ms."""
    path = where / (RAW_REAL if where.name == "data" else RAW_FIX)
    assert detect(path) == "ngsim"
    tracks = read(path, resample=False)
    df = tracks.df
    assert tracks.dt == pytest.approx(0.1)
    assert any("not a shared clock" in n for n in tracks.meta.notes)
    lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
    g_min = min(int(ln.split(",")[3]) for ln in lines)
    for line in _pick(len(lines), 1):
        f = _fields(path, line)
        frame = (int(f[3]) - g_min) // 100
        r = _row(df, int(f[0]), df["frame"].to_numpy() == frame)
        assert r["s"] == pytest.approx(float(f[5]) * 0.3048, abs=1e-9)
        assert r["d"] == pytest.approx(-float(f[4]) * 0.3048, abs=1e-9)
        assert r["length"] == pytest.approx(float(f[8]) * 0.3048)
        assert r["width"] == pytest.approx(float(f[9]) * 0.3048)
        assert r["v"] == pytest.approx(float(f[11]) * 0.3048)
        assert r["a"] == pytest.approx(float(f[12]) * 0.3048)
        assert r["vclass"] == {"1": "motorcycle", "2": "passenger", "3": "truck"}[f[10]]
        assert r["source_lane"] == int(f[13])


def test_raw_resampled_to_shared_grid(where):
    path = where / (RAW_REAL if where.name == "data" else RAW_FIX)
    tracks = read(path)
    df = tracks.df
    assert tracks.dt == pytest.approx(0.5)
    steps = df.groupby("vehicle_id")["frame"].diff().dropna()
    assert (steps == 1).all()
    raw = pd.read_csv(path, header=None)
    g_min = raw[3].min()
    on_grid = raw[(raw[3] - g_min) % 500 == 0]
    assert len(on_grid)
    for _, f in on_grid.head(20).iterrows():  # samples on the grid are kept exactly
        r = _row(df, int(f[0]), df["frame"].to_numpy() == (f[3] - g_min) // 500)
        assert r["s"] == pytest.approx(f[5] * FT, abs=1e-9)
    _assert_leaders_consistent(df)
    _assert_lane_mapping(tracks)
    assert tracks.meta.location == "i-80"
    ramp = [l for l in tracks.road.lanes if l.source_lane == 7]
    assert ramp and ramp[0].kind == "ramp" and ramp[0].index == 0


def _raw_line(vid, frame, gt, y, lane=2, pre=0, x=6.0, vel=30.0, acc=0.0, sep=","):
    f = [vid, frame, 99, gt, x, y, 6042841.5, 2133123.9, 15.0, 6.0, 2, vel, acc, lane, pre,
         0, 0.0, 0.0]
    return sep.join(str(v) for v in f)


def _write_raw(path: Path, vehicles: dict[int, list[int]], sep=",", lead=None) -> Path:
    """A small raw file on a shared 10 Hz clock (Global_Time = t0 + 100 ms x Frame_ID)."""
    lines = []
    for vid, frames in vehicles.items():
        for k, fr in enumerate(frames):
            lines.append(_raw_line(vid, fr, 1113433000000 + 100 * fr, 100.0 + 50 * vid + 3.0 * fr,
                                   pre=(lead or {}).get(vid, 0), sep=sep))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_reused_id_is_split(tmp_path):
    p = _write_raw(tmp_path / "t.txt", {5: list(range(1, 21)) + list(range(200, 221)),
                                        6: list(range(1, 30))})
    t = read(p)
    assert t.dt == pytest.approx(0.1)
    ids = t.df.groupby("vehicle_id")["source_id"].first()
    assert sorted(ids.tolist()) == [5, 5, 6]
    assert 5 in ids.index  # the first run keeps its id
    runs = t.df[t.df["source_id"] == 5].groupby("vehicle_id")["frame"].agg(["min", "max"])
    assert sorted(map(tuple, runs.to_numpy().tolist())) == [(1, 20), (200, 220)]
    assert any("reused" in n for n in t.meta.notes)


def test_whitespace_and_time_range_on_raw(tmp_path):
    vehicles = {1: list(range(0, 300)), 2: list(range(50, 400)), 3: list(range(100, 120))}
    a = read(_write_raw(tmp_path / "comma.txt", vehicles), time_range=(10.0, 20.0))
    ws = tmp_path / "ws.txt"
    _write_raw(ws, vehicles, sep="   ")
    ws.write_text("".join("  " + ln + "\n" for ln in ws.read_text().splitlines()))
    b = read(ws, time_range=(10.0, 20.0), chunksize=97)  # small chunks: filter per chunk
    pd.testing.assert_frame_equal(a.df, b.df)
    assert a.df["frame"].min() == 100 and a.df["frame"].max() == 200
    assert sorted(a.df["source_id"].unique()) == [1, 2, 3]


def test_stated_leader_used_and_absent_one_replaced(tmp_path):
    # s grows with the id: 3 is ahead of 2, ahead of 1, all in lane 2.
    # 1 names 3 (ahead, not the nearest: kept as stated); 2 names 1 (behind: replaced by
    # the nearest ahead, 3); 3 names 9, absent (replaced: nobody is ahead of 3)
    p = _write_raw(tmp_path / "l.txt", {1: list(range(10)), 2: list(range(10)),
                                        3: list(range(10))}, lead={1: 3, 2: 1, 3: 9})
    t = read(p)
    lead = t.df.groupby("vehicle_id")["leader_id"].unique()
    assert lead[1].tolist() == [3]
    assert lead[2].tolist() == [3]
    assert lead[3].tolist() == [NO_LEADER]
    assert any("20 row(s) name a leader that is absent" in n for n in t.meta.notes)


# ------------------------------------------------------------------ DOT export
def test_dot_export_units_and_direction(where):
    path = where / (DOT_REAL if where.name == "data" else DOT_FIX)
    assert detect(path) == "ngsim-csv"
    with pytest.raises(InputError, match="several directions"):
        read(path)
    t = read(path, direction="northbound")
    df = t.df
    assert t.meta.location == "peachtree" and t.meta.direction == "northbound"
    raw = pd.read_csv(path)
    stride = 10 ** len(str(int(raw["Frame_ID"].max())))
    lines = path.read_text().splitlines()
    header = [h.lower() for h in lines[0].split(",")]
    checked = 0
    for line in range(2, len(lines) + 1):
        f = dict(zip(header, lines[line - 1].split(",")))
        if f["direction"] not in ("2.0", "2"):
            continue
        hit = df[(df["source_id"] == int(f["vehicle_id"]))
                 & (df["frame"] % stride == int(f["frame_id"]))]
        if len(hit) != 1:  # a one-frame vehicle, dropped and reported
            continue
        r = hit.iloc[0]
        assert r["s"] == pytest.approx(float(f["local_y"]) * 0.3048, abs=1e-9)
        assert r["v"] == pytest.approx(float(f["v_vel"]) * 0.3048)
        assert r["length"] == pytest.approx(float(f["v_length"]) * 0.3048)
        checked += 1
        if checked == 5:
            break
    assert checked == 5
    assert any("dropped" in n for n in t.meta.notes)
    if (df["leader_id"] != NO_LEADER).any():
        _assert_leaders_consistent(df)
    _assert_lane_mapping(t, freeway=False)


def _with_locations(src: Path, dst: Path, n_other: int) -> Path:
    lines = src.read_text().splitlines()
    out = [lines[0]] + [ln.rsplit(",", 1)[0] + ",us-101" if k < n_other else ln
                        for k, ln in enumerate(lines[1:])]
    dst.write_text("\n".join(out) + "\n")
    return dst


def test_dot_location_selection(fixtures, tmp_path):
    p = _with_locations(fixtures / DOT_FIX, tmp_path / "two.csv", 10)
    with pytest.raises(InputError, match="several locations.*peachtree, us-101"):
        read(p, direction=2)
    with pytest.raises(InputError, match="'lankershim' is not in the file.*peachtree, us-101"):
        read(p, location="lankershim", direction=2)
    t = read(p, location="Peachtree", direction=2)
    assert t.meta.location == "peachtree"
    assert len(t.df) < len(read(fixtures / DOT_FIX, direction=2).df)  # us-101 rows left out
    with pytest.raises(InputError, match="us-101"):
        read(fixtures / DOT_FIX, location="us-101")


def test_dot_column_case_varies(fixtures, tmp_path):
    lines = (fixtures / DOT_FIX).read_text().splitlines()
    p = tmp_path / "upper.csv"
    p.write_text("\n".join([lines[0].upper()] + lines[1:]) + "\n")
    pd.testing.assert_frame_equal(read(p, direction=2).df, read(fixtures / DOT_FIX, direction=2).df)


# ------------------------------------------------------------------ sniffing, determinism
@pytest.mark.parametrize("name,fmt", [(CL_FIX, "ngsim-coifman-li"), (RAW_FIX, "ngsim"),
                                      (DOT_FIX, "ngsim-csv")])
def test_sniffing_uses_content_not_name(fixtures, tmp_path, name, fmt):
    p = tmp_path / "renamed.dat"
    shutil.copyfile(fixtures / name, p)
    assert detect(p) == fmt
    opts = {"direction": 2} if fmt == "ngsim-csv" else {}
    a, b = read(p, **opts), read(fixtures / name, **opts)
    pd.testing.assert_frame_equal(a.df, b.df)  # same bytes in -> same table out


def test_smoothing_option_noted(fixtures):
    t = read(fixtures / CL_FIX, smooth="savgol")
    assert any("smoothed (savgol" in n for n in t.meta.notes)
    raw = read(fixtures / CL_FIX)
    assert not np.allclose(t.df["v"], raw.df["v"])
    assert np.abs(t.df["s"] - raw.df["s"]).max() < 1.0
    with pytest.raises(InputError, match="smoothing"):
        read(fixtures / CL_FIX, smooth="kalman")


# ------------------------------------------------------------------ bad input
def _cl_lines(fixtures: Path, n: int = 40) -> list[str]:
    return (fixtures / CL_FIX).read_text().splitlines()[:n]


def _expect(path: Path, row: int | None, column: str | None = None, match: str = "", **opts):
    with pytest.raises(InputError) as info:
        read(path, **opts)
    e = info.value
    assert e.file == str(path)
    assert e.row == row
    if column is not None:
        assert column in str(e.column)
    assert match in e.message
    assert "\n" not in e.one_line()
    return e


def test_missing_and_empty_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read(tmp_path / "nope.txt")
    (tmp_path / "empty.txt").write_text("")
    with pytest.raises(InputError, match="empty"):
        read(tmp_path / "empty.txt", format="ngsim")


@pytest.mark.parametrize("fmt_file", ["cl", "raw"])
def test_wrong_field_count(fixtures, tmp_path, fmt_file):
    if fmt_file == "cl":
        lines = _cl_lines(fixtures)
        lines[6] += ",7"
        p = tmp_path / "extra.csv"
        p.write_text("\n".join(lines) + "\n")
        _expect(p, 7, match="9 fields, expected 8")
    else:
        lines = (fixtures / RAW_FIX).read_text().splitlines()[:50]
        lines[9] = lines[9].rsplit(",", 2)[0]  # two fields short, mid-file
        p = tmp_path / "short.txt"
        p.write_text("\n".join(lines) + "\n")
        _expect(p, 10, match="16 fields, expected 18", format="ngsim")


def test_truncated_last_row(fixtures, tmp_path):
    text = "\n".join(_cl_lines(fixtures))
    p = tmp_path / "trunc.csv"
    p.write_text(text[: text.rfind(",", 0, len(text) - 8)])  # cut inside the last line
    _expect(p, 40, match="expected 8 (truncated", format="ngsim-coifman-li")


def test_non_numeric_value(fixtures, tmp_path):
    lines = _cl_lines(fixtures)
    f = lines[20].split(",")
    f[3] = "fast"
    lines[20] = ",".join(f)
    p = tmp_path / "text.csv"
    p.write_text("\n".join(lines) + "\n")
    _expect(p, 21, "v_Vel", match="not a number", format="ngsim-coifman-li")
    # the same in a later chunk of the raw format (column named by index and name)
    raw = (fixtures / RAW_FIX).read_text().splitlines()[:60]
    g = raw[44].split(",")
    g[5] = "12.5.3"
    raw[44] = ",".join(g)
    q = tmp_path / "text.txt"
    q.write_text("\n".join(raw) + "\n")
    _expect(q, 45, "Local_Y", match="not a number", format="ngsim", chunksize=16)


def test_nan_value(fixtures, tmp_path):
    lines = _cl_lines(fixtures)
    f = lines[11].split(",")
    f[2] = "NaN"
    lines[11] = ",".join(f)
    p = tmp_path / "nan.csv"
    p.write_text("\n".join(lines) + "\n")
    _expect(p, 12, "Local_Y", match="missing or NaN")


@pytest.mark.parametrize("speed,why", [(-10.0, "negative speed"), (400.0, "absurd speed")])
def test_bad_speed(fixtures, tmp_path, speed, why):
    lines = _cl_lines(fixtures)
    f = lines[30].split(",")
    f[3] = str(speed)
    lines[30] = ",".join(f)
    p = tmp_path / "speed.csv"
    p.write_text("\n".join(lines) + "\n")
    _expect(p, 31, "v_Vel", match=why)


def test_duplicated_vehicle_frame(fixtures, tmp_path):
    lines = _cl_lines(fixtures)
    lines.insert(15, lines[14])
    p = tmp_path / "dup.csv"
    p.write_text("\n".join(lines) + "\n")
    e = _expect(p, 16, match="duplicated")
    assert "frame" in e.message


def test_nothing_left_after_dropping(tmp_path):
    p = _write_raw(tmp_path / "single.txt", {1: [5], 2: [9], 3: [300]})
    with pytest.raises(InputError, match="no vehicle is left"):
        read(p)


def test_bad_header_and_blank_lines(fixtures, tmp_path):
    lines = _cl_lines(fixtures)
    p = tmp_path / "blank.csv"
    p.write_text("\n".join(lines[:10] + [""] + lines[10:]) + "\n")  # a blank line is skipped
    t = read(p, format="ngsim-coifman-li")
    assert len(t.df) <= len(lines) - 1
    f = lines[19].split(",")
    f[4] = "99"  # absurd acceleration (99 ft/s^2 = 30.2 m/s^2), after the blank line
    q = tmp_path / "acc.csv"
    q.write_text("\n".join(lines[:10] + [""] + lines[10:19] + [",".join(f)] + lines[20:]) + "\n")
    _expect(q, 21, "v_Acc", match="absurd acceleration", format="ngsim-coifman-li")
    r = tmp_path / "hdr.csv"
    r.write_text("Vehicle_ID,Frame_ID,Local_Y\n1,2,3\n")
    with pytest.raises(InputError, match="lacks column"):
        read(r, format="ngsim-coifman-li")


def test_time_range_on_global_time_clock(fixtures):
    """Frame_ID is not the clock here: the reader must not filter on it while reading."""
    path = fixtures / RAW_FIX
    full = read(path).df
    part = read(path, time_range=(2.0, 4.0), chunksize=50).df  # first chunk decides the clock
    assert part["time"].min() >= 2.0 and part["time"].max() <= 4.0
    sub = full[(full["time"] >= 2.0) & (full["time"] <= 4.0)]
    sub = sub[sub.groupby("vehicle_id")["frame"].transform("size") >= 2]
    cols = ["vehicle_id", "frame", "s", "d", "v", "lane"]
    pd.testing.assert_frame_equal(part[cols].reset_index(drop=True),
                                  sub[cols].reset_index(drop=True))


def test_location_option_overrides_coordinates_and_bad_options(fixtures, tmp_path):
    # an option that contradicts the coordinates is refused (issue 11: it laid US-101's
    # lanes over I-80 data); without known coordinates the option decides
    with pytest.raises(InputError, match="--location us-101 contradicts the file"):
        read(fixtures / RAW_FIX, location="US-101")
    rows = [line.split(",") for line in (fixtures / RAW_FIX).read_text().splitlines() if line.strip()]
    nowhere = tmp_path / "nowhere.txt"  # Global_X, Global_Y (columns 7, 8) at 0: no known place
    nowhere.write_text("".join(",".join(r[:6] + ["0", "0"] + r[8:]) + "\n" for r in rows))
    t = read(nowhere, location="US-101")
    assert t.meta.location == "us-101"
    kinds = {l.source_lane: l.kind for l in t.road.lanes}
    assert kinds[6] == "aux" and kinds[7] == "ramp" and kinds[5] == "main"
    assert any("location= option" in n for n in t.meta.notes)
    with pytest.raises(InputError, match="unknown option"):
        read(fixtures / RAW_FIX, colour="red")
    with pytest.raises(InputError, match="time_range"):
        read(fixtures / RAW_FIX, time_range=(5.0, 1.0))
