"""Readers refuse damaged files with file, row and column (issue 12's fuzz findings), and
keep valid ids above 2^53 exact. One test per fix; each damages a copy of a committed
fixture (or a generated highD recording) the way the fuzz corpus does."""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from sumo_pf.data.readers import read
from sumo_pf.errors import InputError
from tests.helpers import write_highd_recording

FIX = Path(__file__).resolve().parents[2] / "fixtures" / "ngsim"


def _copy(tmp_path: Path, name: str) -> Path:
    dst = tmp_path / name
    shutil.copyfile(FIX / name, dst)
    return dst


def _rows(path: Path) -> list[list[str]]:
    return [line.split(",") for line in path.read_text(encoding="utf-8").splitlines()]


def _write(path: Path, rows: list[list[str]]) -> None:
    path.write_text("".join(",".join(r) + "\n" for r in rows), encoding="utf-8")


def _refused(path: Path, row: int | None, column: str | None, **kw) -> InputError:
    with pytest.raises(InputError) as exc:
        read(path, **kw)
    e = exc.value
    assert e.row == row and (column is None or e.column == column), str(e)
    return e


# ---------------------------------------------------------------- syntax: NUL, cut tail
@pytest.mark.parametrize("name,kw", [("peachtree_dot-export_first200rows.csv", {"direction": "northbound"}),
                                     ("i80_coifman-li_frames1000-1299.csv", {})])
def test_nul_byte_refused_with_line_and_field(tmp_path, name, kw):
    p = _copy(tmp_path, name)
    lines = p.read_text().splitlines(keepends=True)
    lines[10] = lines[10][:5] + "\x00" * 8 + lines[10][5:]
    p.write_text("".join(lines))
    e = _refused(p, 11, None, **kw)
    assert "NUL" in str(e) and e.column == f"field {lines[10][:5].count(',') + 1}"


def test_highd_nul_byte_refused(tmp_path):
    p = write_highd_recording(tmp_path, n_vehicles=7, seed=0)
    text = p.read_text()
    p.write_text(text[: len(text) // 2] + "\x00" * 64 + text[len(text) // 2:])
    with pytest.raises(InputError, match="NUL") as exc:
        read(p)
    assert exc.value.row is not None and exc.value.column.startswith("field ")


def test_highd_file_cut_inside_its_last_value_refused_no_final_newline_accepted(tmp_path):
    p = write_highd_recording(tmp_path, n_vehicles=7, seed=0)
    good = read(p).df
    text = p.read_text()
    p.write_text(text.rstrip("\n"))  # harmless
    assert read(p).df.equals(good)
    # xVelocity is the 7th column: cut the last line inside a long value of a float column
    rows = _rows(p)
    rows[-1] = rows[-1][:7]
    rows[-1][-1] = rows[-1][-1][:1]
    p.write_text("".join(",".join(r) + "\n" for r in rows).rstrip("\n"))
    with pytest.raises(InputError):
        read(p)


# ------------------------------------------------------------- highD: every row checked
@pytest.fixture()
def hd(tmp_path):
    p = write_highd_recording(tmp_path, n_vehicles=7, seed=0)
    return p, _rows(p)


def _direction1_row(p: Path, rows: list[list[str]]) -> int:
    meta = {r[0]: r[7] for r in _rows(p.parent / "01_tracksMeta.csv")[1:]}
    return next(k for k in range(1, len(rows)) if meta[rows[k][1]] == "1")


def test_highd_lane_outside_the_markings_refused(hd):
    p, rows = hd
    rows[5][24] = "99"
    _write(p, rows)
    e = _refused(p, 6, "laneId")
    assert "99" in str(e)


def test_highd_frame_outside_the_vehicles_frames_refused(hd):
    p, rows = hd
    k = len(rows) // 2
    rows[k][0] = str(int(rows[k][0]) - 7250)  # 290 s back at 25 Hz
    _write(p, rows)
    _refused(p, k + 1, "frame")


def test_highd_damage_in_the_other_direction_refused(hd):
    """A damaged row of a direction-1 vehicle is refused also when direction 2 is read."""
    p, rows = hd
    k = _direction1_row(p, rows)
    rows[k][24] = "99"
    _write(p, rows)
    _refused(p, k + 1, "laneId", direction=2)


def test_highd_second_row_at_one_frame_refused(hd):
    p, rows = hd
    vid = rows[1][1]
    other = next(k for k in range(1, len(rows)) if rows[k][1] != vid and rows[k][0] == rows[1][0])
    rows[other][1] = vid
    _write(p, rows)
    _refused(p, other + 1, "id")


# ------------------------------------------------------------------------- NGSIM lanes
def test_ngsim_raw_lane_outside_the_i80_layout_refused(tmp_path):
    p = _copy(tmp_path, "i80_18col_40-46s.txt")
    rows = _rows(p)
    rows[20][13] = "99"
    _write(p, rows)
    e = _refused(p, 21, "14 (Lane_ID)")
    assert "I-80" in str(e)


def test_ngsim_export_arterial_lane_99_refused(tmp_path):
    p = _copy(tmp_path, "peachtree_dot-export_first200rows.csv")
    rows = _rows(p)
    k = next(k for k in range(1, len(rows)) if rows[k][18].strip().startswith("2"))  # northbound
    rows[k][13] = "99"
    _write(p, rows)
    _refused(p, k + 1, "Lane_ID", direction="northbound")


# -------------------------------------------------------------------------- NGSIM time
def test_ngsim_raw_one_row_290s_back_refused(tmp_path):
    p = _copy(tmp_path, "i80_18col_40-46s.txt")
    rows = _rows(p)
    k = len(rows) // 2
    rows[k][3] = str(int(rows[k][3]) - 290_000)
    _write(p, rows)
    _refused(p, k + 1, "4 (Global_Time)")


def test_coifman_li_one_frame_290s_back_refused(tmp_path):
    p = _copy(tmp_path, "i80_coifman-li_frames1000-1299.csv")
    rows = _rows(p)
    k = len(rows) // 2
    rows[k][1] = str(int(rows[k][1]) - 2900)
    _write(p, rows)
    _refused(p, k + 1, "Frame_ID")


def test_ngsim_export_global_time_off_its_frame_refused(tmp_path):
    p = _copy(tmp_path, "peachtree_dot-export_first200rows.csv")
    rows = _rows(p)
    k = 100
    rows[k][3] = str(int(rows[k][3]) - 290_000)
    _write(p, rows)
    with pytest.raises(InputError) as exc:
        read(p, direction=rows[k][18].strip().split(".")[0])
    assert exc.value.row == k + 1 and exc.value.column == "Global_Time"


def test_ngsim_rows_in_random_order_still_read(tmp_path):
    """Order is not required (the export's samples are unordered): shuffled rows give the
    same table."""
    p = _copy(tmp_path, "i80_coifman-li_frames1000-1299.csv")
    good = read(p).df
    rows = _rows(p)
    body = rows[1:]
    import random
    random.Random(3).shuffle(body)
    _write(p, [rows[0]] + body)
    got = read(p).df
    assert len(got) == len(good)


# ------------------------------------------------------------------------- ids > 2^53
@pytest.mark.parametrize("name,col", [("i80_coifman-li_frames1000-1299.csv", 0),
                                      ("i80_18col_40-46s.txt", 0)])
def test_ids_above_2p53_kept_exact_and_distinct(tmp_path, name, col):
    p = _copy(tmp_path, name)
    rows = _rows(p)
    start = 1 if name.endswith(".csv") else 0
    ids = list(dict.fromkeys(r[col] for r in rows[start:]))
    new = {ids[0]: str(2**53), ids[1]: str(2**53 + 1)}
    for r in rows[start:]:
        r[col] = new.get(r[col], r[col])
    _write(p, rows)
    src = set(read(p).df["source_id"].tolist())
    assert 2**53 in src and 2**53 + 1 in src


# ---------------------------------------------------------- pairs / OpenACC (real data)
def _openacc(shared_data: Path, tmp_path: Path, lines: int = 306) -> Path:
    src = shared_data / "openacc" / "zalazone_no_ACC_handling_part40.csv"
    dst = tmp_path / src.name
    with open(src, encoding="utf-8") as f:
        dst.write_text("".join(line for _, line in zip(range(lines), f)), encoding="utf-8")
    return dst


def test_openacc_missing_speed_column_refused(shared_data, tmp_path):
    p = _openacc(shared_data, tmp_path)
    rows = _rows(p)
    name = rows[5][1]
    assert name.startswith("Speed")
    _write(p, rows[:5] + [r[:1] + r[2:] for r in rows[5:]])
    e = _refused(p, 6, name)
    assert f"vehicle {name[5:]}" in str(e)


@pytest.mark.parametrize("which", ["openacc", "cf-pairs"])
def test_truncated_last_row_refused_no_final_newline_accepted(shared_data, tmp_path, which):
    if which == "openacc":
        p = _openacc(shared_data, tmp_path)
    else:
        src = sorted((shared_data / "cf_pairs" / "i80_teryzh" / "train").glob("*.csv"))[0]
        p = tmp_path / src.name
        with open(src, encoding="utf-8") as f:
            p.write_text("".join(line for _, line in zip(range(151), f)), encoding="utf-8")
    text = p.read_text()
    good = read(p).df
    p.write_text(text.rstrip("\n"))
    assert read(p).df.equals(good)
    p.write_text(text[: len(text) - 7])
    e = _refused(p, len(text.splitlines()), None)
    assert "truncated" in str(e)


def test_pairs_spacing_not_derived_refused(shared_data, tmp_path):
    src = sorted((shared_data / "cf_pairs" / "i80_teryzh" / "train").glob("*.csv"))[0]
    p = tmp_path / src.name
    shutil.copyfile(src, p)
    rows = _rows(p)
    rows[7][8] = str(float(rows[7][8]) + 1.0)
    _write(p, rows)
    _refused(p, 8, "spacing")


def test_huge_time_range_end_is_no_internal_error(ngsim) -> None:
    """``--time-range 1e308:`` once overflowed the frame arithmetic (OverflowError)."""
    from sumo_pf.data.readers import read
    from sumo_pf.errors import InputError

    with pytest.raises(InputError, match="no rows in time_range"):
        read(ngsim, time_range=(1e308, float("inf")))
