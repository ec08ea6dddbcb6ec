"""CommonRoad reader on the 15 real US-101 scenes (skipped without ../shared/data)."""
from __future__ import annotations

import numpy as np
import pytest
from lxml import etree
from matplotlib.path import Path as Polygon

from sumo_pf.errors import InputError
from sumo_pf.data.readers import detect, read

SCENES = [f"USA_US101-{k}_1_T-1.xml" for k in (1, 2, 3, 4, 5, 6, 8, 9, 10, 11, 12, 13, 14, 15, 22)]
_cache: dict[str, object] = {}


def _scene(shared_data, name):
    path = shared_data / "commonroad" / "us101" / name
    if name not in _cache:
        _cache[name] = (path, read(path), etree.parse(str(path)).getroot())
    return _cache[name]


def _xml_states(root):
    """(id, time step, x, y) of every state, straight from the XML (independent of the reader)."""
    out = []
    for ob in root.findall("dynamicObstacle"):
        for st in ob.findall("initialState") + ob.findall("trajectory/state"):
            out.append((int(ob.get("id")), int(st.findtext("time/exact")),
                        float(st.findtext("position/point/x")), float(st.findtext("position/point/y"))))
    return np.array(out)


@pytest.mark.parametrize("name", SCENES)
def test_scene_reads_and_maps_back(shared_data, name):
    path, t, root = _scene(shared_data, name)
    assert detect(path) == "commonroad"
    assert t.meta.location == root.get("benchmarkID") and t.dt == pytest.approx(0.1)
    assert t.n_vehicles == len(root.findall("dynamicObstacle"))
    xml = _xml_states(root)
    df = t.df.set_index(["vehicle_id", "frame"]).loc[list(zip(xml[:, 0].astype(int), xml[:, 1].astype(int)))]
    xy = t.extra["reference_line"].point(df["s"] - df["length"] / 2, df["d"])
    assert np.abs(xy - xml[:, 2:]).max() < 0.01          # metres: (s, d) -> (x, y) exact
    # vehicles drive along +s: positions increase over time
    ds = t.df.groupby("vehicle_id")["s"].diff().dropna()
    assert (ds > -0.05).mean() > 0.999


@pytest.mark.parametrize("name", SCENES)
def test_lanes_match_lanelet_membership(shared_data, name):
    path, t, root = _scene(shared_data, name)
    lanelets = {}
    for ll in root.findall("lanelet"):
        pts = lambda b: [(float(p.findtext("x")), float(p.findtext("y"))) for p in ll.find(b).findall("point")]
        lanelets[int(ll.get("id"))] = Polygon(np.array(pts("leftBound") + pts("rightBound")[::-1]))
    xml = _xml_states(root)
    df = t.df.set_index(["vehicle_id", "frame"]).loc[list(zip(xml[:, 0].astype(int), xml[:, 1].astype(int)))]
    inside = np.column_stack([poly.contains_points(xml[:, 2:]) for poly in lanelets.values()])
    one = inside.sum(axis=1) == 1
    ids = np.array(list(lanelets))[inside.argmax(axis=1)]
    agree = (df["source_lane"].to_numpy() == ids)[one]
    assert one.mean() > 0.95 and agree.mean() > 0.995
    # a lanelet belongs to exactly one SUMO lane
    pairs = df.loc[one, ["source_lane", "lane"]].drop_duplicates()
    assert not pairs["source_lane"].duplicated().any()
    # lanes: 0 rightmost, contiguous borders, leftmost starts at d = 0 (to the fit's precision)
    lanes = t.road.lanes
    assert [l.index for l in lanes] == list(range(len(lanes)))
    main = [l for l in lanes if l.kind == "main"]
    assert abs(main[-1].d_left) < 0.1
    assert all(abs(a.d_left - b.d_right) < 0.15 for a, b in zip(main, main[1:]))
    assert all(3.0 < l.width < 4.2 for l in main)


@pytest.mark.parametrize("name", SCENES)
def test_leaders_ahead_in_lane_and_speed(shared_data, name):
    path, t, root = _scene(shared_data, name)
    df = t.df
    has = df["leader_id"] >= 0
    if has.any():
        lead = df.set_index(["vehicle_id", "frame"]).loc[list(zip(df.loc[has, "leader_id"], df.loc[has, "frame"]))]
        assert (lead["s"].to_numpy() > df.loc[has, "s"].to_numpy()).all()
        assert (lead["lane"].to_numpy() == df.loc[has, "lane"].to_numpy()).all()
    # the stated velocity matches the position differences (centred) to within 0.5 m/s median
    g = df.groupby("vehicle_id")
    v_pos = (g["s"].shift(-1) - g["s"].shift(1)) / (2 * t.dt)
    err = (v_pos - df["v"]).abs().dropna()
    assert err.median() < 0.5


def test_bad_xml(tmp_path, shared_data):
    src = (shared_data / "commonroad" / "us101" / "USA_US101-1_1_T-1.xml").read_text()
    bad = tmp_path / "cut.xml"
    bad.write_text(src[: len(src) // 2])
    with pytest.raises(InputError) as e:
        read(bad, format="commonroad")
    assert e.value.file == str(bad) and e.value.row is not None
    nan = tmp_path / "nan.xml"
    i = src.index("<velocity>")
    j = src.index("<exact>", i) + len("<exact>")
    nan.write_text(src[:j] + "fast" + src[src.index("</exact>", j):])
    with pytest.raises(InputError) as e:
        read(nan)
    assert e.value.column == "velocity" and e.value.row == src[:j].count("\n") + 1
