"""The FCD entries that end a vehicle in plain SUMO (no SUMO needed)."""
from __future__ import annotations

import pandas as pd

from sumo_pf.data.tracks import Lane, Road
from sumo_pf.sumo.files import ARRIVAL_SPACING, OFF_NETWORK_Y, leave_rows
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
