"""The SUMO network is exactly where the Road says (x = s, y = d), deterministically."""
from __future__ import annotations

import pytest

from sumo_pf.errors import InputError
from sumo_pf.sumo.network import border_mismatch, lane_geometry, network_info, write_network
from sumo_pf.data.tracks import Lane, Road, lane_road


def _road_with_gap() -> Road:
    # irregular widths, a 1 cm overlap, a 0.4 m gap and an auxiliary lane over part of s
    lanes = (Lane(0, 3.5, -11.3, -7.8, 120.0, 300.0, kind="aux"),
             Lane(1, 3.63, -7.4, -3.77, 0.0, 400.0),
             Lane(2, 3.78, -3.78, -0.003, 0.0, 400.0))
    return Road(lanes=lanes, s_min=0.0, s_max=400.0, name="gappy")


def test_lanes_are_where_the_road_says(tmp_path):
    road = lane_road([(0, -10.95, -7.31), (1, -7.31, -3.655), (2, -3.655, 0.0)], -20.0, 350.0)
    info = write_network(road, tmp_path / "r.net.xml")
    geo = lane_geometry(tmp_path / "r.net.xml")
    assert sorted(geo) == [0, 1, 2]
    for lane in road.lanes:
        y, width, x0, x1 = geo[lane.index]
        assert y == pytest.approx((lane.d_left + lane.d_right) / 2, abs=1e-6)
        assert width == pytest.approx(lane.width, abs=1e-6)
        assert x0 == info.x_start and x1 == info.x_end
    # lead-in / lead-out: room to insert upstream and to predict 5 s beyond the data
    assert info.x_start <= road.s_min - 100 - 5 * info.lane_speed
    assert info.x_end >= road.s_max + 100 + 5 * info.lane_speed


def test_gaps_are_split_and_partial_lanes_recorded(tmp_path):
    road = _road_with_gap()
    write_network(road, tmp_path / "g.net.xml")
    geo = lane_geometry(tmp_path / "g.net.xml")
    # SUMO lanes touch: the 0.4 m gap between lanes 0 and 1 is split in the middle
    assert geo[0][0] + geo[0][1] / 2 == pytest.approx(-7.6, abs=1e-6)
    assert geo[1][0] - geo[1][1] / 2 == pytest.approx(-7.6, abs=1e-6)
    assert geo[2][0] + geo[2][1] / 2 == pytest.approx(0.0, abs=1e-6)
    assert border_mismatch(road) == pytest.approx(0.2, abs=1e-9)
    partial = network_info(road).partial_lanes
    assert [p["index"] for p in partial] == [0]
    assert partial[0]["s_start"] == 120.0 and partial[0]["kind"] == "aux"


def test_same_road_same_bytes(tmp_path):
    road = _road_with_gap()
    write_network(road, tmp_path / "a.net.xml")
    write_network(road, tmp_path / "b.net.xml")
    a, b = (tmp_path / "a.net.xml").read_bytes(), (tmp_path / "b.net.xml").read_bytes()
    assert a == b
    assert b"generated on" not in a  # no date, no temporary paths
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.net.xml", "b.net.xml"]


def test_overlapping_lanes_are_refused(tmp_path):
    road = lane_road([(0, -7.0, -2.5), (1, -3.5, 0.0)], 0.0, 100.0)
    with pytest.raises(InputError, match="overlap"):
        write_network(road, tmp_path / "x.net.xml")
    assert not (tmp_path / "x.net.xml").exists()
