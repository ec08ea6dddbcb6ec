"""The SUMO network is exactly where the Road says (x = s, y = d), deterministically;
networks/ is what that code builds; an existing network is reused only if it fits."""
from __future__ import annotations

import importlib.util
import json
from dataclasses import replace

import pytest

from sumo_pf.data.tracks import Lane, Road, lane_road
from sumo_pf.errors import InputError
from sumo_pf.sumo.network import (border_mismatch, fit_network, lane_geometry, network_info,
                                  sumo_binary, write_network)

from tests.helpers import ROOT
NETWORKS = ROOT / "networks"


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


# ------------------------------------------------------------------ networks/
def _make_networks():
    """tools/make_networks.py as a module (tools/ is not a package)."""
    spec = importlib.util.spec_from_file_location("make_networks", ROOT / "tools" / "make_networks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _committed_roads() -> dict[str, Road]:
    index = json.loads((NETWORKS / "networks.json").read_text(encoding="utf-8"))
    return {name: Road.from_dict(entry["road"]) for name, entry in index.items()}


@pytest.fixture(scope="module")
def netconvert() -> str:
    try:
        return sumo_binary("netconvert")
    except RuntimeError as exc:
        pytest.skip(f"cannot rebuild networks/: {exc}")


def test_networks_folder_equals_a_fresh_build(netconvert, tmp_path):
    _make_networks().build(_committed_roads(), tmp_path)
    built = sorted(p.name for p in tmp_path.iterdir())
    assert built == sorted(p.name for p in NETWORKS.iterdir())
    for name in built:
        assert (tmp_path / name).read_bytes() == (NETWORKS / name).read_bytes(), name


def test_networks_roads_are_read_as_convert_reads_them(shared_data):
    assert _make_networks().read_roads(shared_data) == _committed_roads()


# ------------------------------------------------------------------ reusing a network
def test_a_network_fits_its_own_road_and_nearby_ones(tmp_path):
    road = _road_with_gap()
    info = write_network(road, tmp_path / "g.net.xml")
    assert fit_network(road, tmp_path / "g.net.xml") == (info, pytest.approx(0.2, abs=1e-6))
    inside = replace(road, s_min=50.0, s_max=300.0, lanes=tuple(
        replace(l, d_right=l.d_right + 0.1) for l in road.lanes))
    fitted, worst = fit_network(inside, tmp_path / "g.net.xml")
    assert (fitted.x_start, fitted.x_end) == (info.x_start, info.x_end)  # the network's extent
    assert fitted.partial_lanes == network_info(inside).partial_lanes  # the recording's lanes
    assert worst == pytest.approx(0.3, abs=1e-6)


@pytest.mark.parametrize("change,why", [
    (lambda r: lane_road([(0, -7.4, -3.77), (1, -3.77, 0.0)], r.s_min, r.s_max), "road 2"),
    (lambda r: replace(r, lanes=tuple(replace(l, d_right=l.d_right - 0.8) if l.index == 0 else l
                                      for l in r.lanes)), "lane 0 lies at"),
    (lambda r: replace(r, s_max=r.s_max + 10.0), "needs"),
])
def test_a_network_that_does_not_fit_is_refused(tmp_path, change, why):
    road = _road_with_gap()
    write_network(road, tmp_path / "g.net.xml")
    with pytest.raises(InputError, match=why) as e:
        fit_network(change(road), tmp_path / "g.net.xml")
    assert e.value.file == str(tmp_path / "g.net.xml")


def test_not_a_network_is_refused(tmp_path):
    bad = tmp_path / "x.net.xml"
    bad.write_text("<routes/>\n")
    with pytest.raises(InputError, match="not a sumo-pf network"):
        fit_network(_road_with_gap(), bad)
