"""The FCD entries that end a vehicle in plain SUMO (no SUMO needed)."""
from __future__ import annotations

import re

import numpy as np
import pandas as pd

from sumo_pf.data.tracks import Lane, Road
from sumo_pf.sumo.files import ARRIVAL_SPACING, OFF_NETWORK_Y, fcd_xml, insertion_lanes, leave_rows
from sumo_pf.sumo.network import NetworkInfo


def _df() -> pd.DataFrame:
    rows = [(1, 0, 10.0, -1.0, 0), (1, 1, 11.0, -1.0, 0),   # ends at frame 1, lane 0
            (2, 0, 30.0, -1.2, 0), (2, 1, 31.0, -1.2, 0),   # ends at frame 1, lane 0 too
            (3, 0, 20.0, -4.0, 1), (3, 5, 25.0, -4.0, 1)]   # runs to the last frame
    return pd.DataFrame(rows, columns=["vehicle_id", "frame", "s", "d", "lane"])


def test_leave_rows_off_then_back_at_the_end():
    road = Road(lanes=(Lane(0, 3.0, -3.0, 0.0, 0.0, 100.0), Lane(1, 3.0, -6.0, -3.0, 0.0, 100.0)),
                s_min=0.0, s_max=100.0)
    info = NetworkInfo(edge="road", x_start=-50.0, x_end=150.0, lane_speed=40.0, partial_lanes=())
    out = leave_rows(_df(), frame1=5, road=road, info=info)
    off = out[out["d"] == OFF_NETWORK_Y]
    back = out[out["d"] != OFF_NETWORK_Y]
    assert sorted(off["vehicle_id"]) == [1, 2] and set(off["frame"]) == {2}  # vehicle 3 stays
    assert set(back["frame"]) == {3} and set(back["d"]) == {-1.5}  # lane 0's centre
    assert sorted(back["s"]) == [150.0 - ARRIVAL_SPACING, 150.0]  # apart on one lane
    only_off = leave_rows(_df(), frame1=5)
    assert len(only_off) == 2 and (only_off["d"] == OFF_NETWORK_Y).all()


# three 3.5 m lanes, centres -8.75 (lane 0), -5.25, -1.75; a car 4 m x 2 m
_CENTRES, _WIDTHS = np.array([-8.75, -5.25, -1.75]), np.full(3, 3.5)


def _cars(rows):
    df = pd.DataFrame(rows, columns=["vehicle_id", "frame", "s", "d"])
    return df.assign(length=4.0, width=2.0)


def _lanes(df):
    rows, ins = insertion_lanes(df, _CENTRES, _WIDTHS)
    return dict(zip(df["vehicle_id"].to_numpy()[rows].tolist(), ins.tolist()))


#: 1 reaches 0.3 m over lane 1's right border into lane 0, where 3 (behind it) touches it
#: from frame 2 on: SUMO sees that only through 1's shadow lane
_STRADDLER = [(1, f, 50.0 + f, -6.3) for f in range(4)]
_BEHIND = [(3, 0, 40.0, -8.1), (3, 1, 42.0, -8.1), (3, 2, 49.0, -8.1), (3, 3, 51.5, -8.1)]


def test_insertion_lane_of_a_straddler_is_the_lane_it_reaches_into():
    # so 1 is inserted on lane 0: its first move changes lane, which sets its shadow lane
    df = _cars(_STRADDLER + _BEHIND + [(2, 0, 20.0, -1.5), (2, 1, 21.0, -1.5)])
    assert _lanes(df) == {1: 0, 2: 2, 3: 0}
    # nobody to touch through the shadow: it stays on its own lane
    assert _lanes(_cars(_STRADDLER)) == {1: 1}


def test_insertion_lane_is_sumos_lane_not_the_data_label():
    df = _cars([(1, 0, 50.0, -1.9), (1, 1, 51.0, -1.9)]).assign(lane=0)  # labelled lane 0
    rows, ins = insertion_lanes(df, _CENTRES, _WIDTHS)
    assert ins.tolist() == [2]  # nearest centre line


def test_straddler_not_put_beside_a_vehicle_it_does_not_touch():
    # 5 drives beside 1 on lane 0's centre, 0.45 m from it: with 1 on lane 0's centre
    # (where SUMO checks it in its first two frames) SUMO would report 1 and 5, a pair the
    # recording does not have; lane 2, beside nobody, is taken instead
    beside = [(5, 0, 50.5, -8.75), (5, 1, 51.5, -8.75)]
    df = _cars(_STRADDLER + _BEHIND + beside)
    assert _lanes(df) == {1: 2, 3: 0, 5: 0}
    # with lane 2 taken beside it as well, it stays on its own lane
    df = _cars(_STRADDLER + _BEHIND + beside + [(4, 0, 50.0, -1.0), (4, 1, 51.0, -1.0)])
    assert _lanes(df) == {1: 1, 3: 0, 4: 2, 5: 0}


def test_fcd_first_entry_names_the_insertion_lane():
    road = Road(lanes=tuple(Lane(i, 3.5, -10.5 + 3.5 * i, -7.0 + 3.5 * i, 0.0, 200.0)
                            for i in range(3)), s_min=0.0, s_max=200.0)
    info = NetworkInfo(edge="road", x_start=-50.0, x_end=250.0, lane_speed=40.0, partial_lanes=())
    df = _cars([(1, 0, 50.0, -4.5), (1, 1, 51.0, -4.5)]).assign(v=10.0, lane=0)  # on lane 1
    assert re.findall(r'lane="road_(\d)"', fcd_xml(df, info, 0, 0.1, 1, road)) == ["1", "0"]
    assert re.findall(r'lane="road_(\d)"', fcd_xml(df, info, 0, 0.1, 1)) == ["0", "0"]
