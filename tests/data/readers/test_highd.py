"""highD reader on a synthetic recording in the highD layout (tests/readers/highd_fixture.py)."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sumo_pf.errors import InputError
from sumo_pf.data.readers import detect, read
from sumo_pf.data.readers.highd import read as read_highd
from sumo_pf.data.tracks import gaps

from tests.helpers import LC_VEHICLE, LOWER, UPPER, write_highd_recording


@pytest.fixture()
def rec(tmp_path):
    return write_highd_recording(tmp_path / "rec", recording_id=3, n_vehicles=18, seed=7)


def _raw(rec, vid, frame):
    raw = pd.read_csv(rec)
    return raw[(raw["id"] == vid) & (raw["frame"] == frame)].iloc[0]


def _row(tracks, vid, frame):
    df = tracks.df
    return df[(df["vehicle_id"] == vid) & (df["frame"] == frame)].iloc[0]


def test_detects_any_of_the_three_files(rec):
    for name in ("03_tracks.csv", "03_tracksMeta.csv", "03_recordingMeta.csv"):
        assert detect(rec.parent / name) == "highd"
    a = read(rec.parent / "03_tracksMeta.csv")
    b = read_highd(rec.parent, recording=3)
    pd.testing.assert_frame_equal(a.df, b.df)


def test_direction2_corner_to_front_bumper_by_hand(rec):
    t = read(rec)  # default direction 2
    assert t.meta.direction == "2" and any("default 2" in n for n in t.meta.notes)
    raw = _raw(rec, 2, 100)  # vehicle 2 drives toward +x in the left (top) lane of the lower half
    row = _row(t, 2, 100)
    assert row["s"] == pytest.approx(raw["x"] + raw["width"])           # front = right edge
    assert row["d"] == pytest.approx(LOWER[0] - (raw["y"] + raw["height"] / 2))
    assert row["v"] == pytest.approx(raw["xVelocity"]) and row["v"] > 0
    assert row["time"] == pytest.approx(100 / 25)
    assert row["lane"] == 2 and row["source_lane"] == raw["laneId"]     # leftmost of 3
    assert row["length"] == raw["width"] and row["width"] == raw["height"]


def test_direction1_corner_to_front_bumper_by_hand(rec):
    t = read(rec, direction=1)
    raw = _raw(rec, 1, 50)   # vehicle 1 drives toward -x in the top lane = its rightmost lane
    row = _row(t, 1, 50)
    assert row["s"] == pytest.approx(-raw["x"])                          # front = left edge
    assert row["d"] == pytest.approx((raw["y"] + raw["height"] / 2) - UPPER[-1])
    assert row["v"] == pytest.approx(-raw["xVelocity"]) and row["v"] > 0
    assert row["a"] == pytest.approx(-raw["xAcceleration"])
    assert row["lane"] == 0
    # s grows along the driving direction
    v1 = t.vehicle(1)
    assert np.all(np.diff(v1["s"].to_numpy()) > 0)


@pytest.mark.parametrize("direction", [1, 2])
def test_one_direction_lanes_and_road(rec, direction):
    t = read(rec, direction=direction)
    meta = pd.read_csv(rec.parent / "03_tracksMeta.csv")
    want = set(meta.loc[meta["drivingDirection"] == direction, "id"])
    assert set(t.vehicle_ids) == want
    assert t.road.n_lanes == 3
    assert [l.index for l in t.road.lanes] == [0, 1, 2]
    assert t.road.lanes[2].d_left == pytest.approx(0.0)
    assert np.all(t.df["d"] < 0)
    for l in t.road.lanes:
        inl = t.df[t.df["lane"] == l.index]
        assert ((inl["d"] <= l.d_left) & (inl["d"] >= l.d_right)).all()
    assert set(t.df.loc[t.df["vclass"] == "truck", "vehicle_id"]) == \
        set(meta.loc[(meta["drivingDirection"] == direction) & (meta["class"] == "Truck"), "id"])


def test_lane_change_follows_the_markings(rec):
    t = read(rec)
    lc = t.vehicle(LC_VEHICLE)
    assert list(pd.unique(lc["lane"])) == [1, 2]   # middle -> left
    # the switch happens exactly when the centre crosses the marking
    crossed = lc["d"] > LOWER[0] - LOWER[1]
    assert (crossed == (lc["lane"] == 2)).all()


@pytest.mark.parametrize("direction", [1, 2])
def test_leaders_ahead_in_same_lane(rec, direction):
    t = read(rec, direction=direction)
    df = t.df
    has = df["leader_id"] >= 0
    assert has.sum() > 100
    lead = df.set_index(["vehicle_id", "frame"]).loc[list(zip(df.loc[has, "leader_id"], df.loc[has, "frame"]))]
    assert (lead["s"].to_numpy() > df.loc[has, "s"].to_numpy()).all()
    assert (lead["lane"].to_numpy() == df.loc[has, "lane"].to_numpy()).all()
    g = gaps(df)
    assert np.nanmin(g) > 0


def test_same_seed_same_table(tmp_path):
    a = read(write_highd_recording(tmp_path / "a", seed=3)).df
    b = read(write_highd_recording(tmp_path / "b", seed=3)).df
    pd.testing.assert_frame_equal(a, b)


def _corrupt(rec, line, column, value):
    lines = rec.read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[line - 1].split(",")
    cells[header.index(column)] = value
    lines[line - 1] = ",".join(cells)
    rec.write_text("\n".join(lines) + "\n")


def test_bad_cell_names_file_row_column(rec):
    _corrupt(rec, 7, "xVelocity", "fast")
    with pytest.raises(InputError) as e:
        read(rec)
    assert e.value.row == 7 and e.value.column == "xVelocity" and e.value.file.endswith("03_tracks.csv")


def test_truncated_row(rec):
    lines = rec.read_text().splitlines()
    lines[9] = ",".join(lines[9].split(",")[:5])
    rec.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError) as e:
        read(rec)
    assert e.value.row == 10


def test_missing_sibling_and_direction(rec):
    with pytest.raises(InputError, match="direction"):
        read(rec, direction=3)
    (rec.parent / "03_recordingMeta.csv").unlink()
    with pytest.raises(InputError, match="recordingMeta"):
        read(rec)


def test_unknown_vehicle_and_absurd_speed(rec):
    _corrupt(rec, 5, "id", "999")
    with pytest.raises(InputError, match="999") as e:
        read(rec)
    assert e.value.row == 5


def test_absurd_speed(rec):
    _corrupt(rec, 12, "xVelocity", "-300")
    with pytest.raises(InputError) as e:
        read(rec, direction=1)
    assert e.value.row == 12 and e.value.column == "xVelocity"
