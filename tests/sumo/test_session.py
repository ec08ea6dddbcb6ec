"""The libsumo primitives do exactly what the closed loop relies on."""
from __future__ import annotations

import numpy as np
import pytest

from sumo_pf.sumo.network import write_network
from sumo_pf.sumo.session import InsertionError, SumoSession
from sumo_pf.sumo.state import TargetState
from sumo_pf.data.tracks import lane_road

pytestmark = pytest.mark.usefixtures("sumo")


DT = 0.1


@pytest.fixture(scope="module")
def net(tmp_path_factory):
    road = lane_road([(0, -11.0, -7.4), (1, -7.4, -3.7), (2, -3.7, 0.0)], 0.0, 400.0, name="test")
    path = tmp_path_factory.mktemp("net") / "test.net.xml"
    info = write_network(road, path)
    return path, info, road


def _started(net, **kw) -> SumoSession:
    path, _, _ = net
    return SumoSession().start(path, DT, **kw)


def test_exact_insertion_at_a_state(net):
    _, info, road = net
    with _started(net) as s:
        s.ensure_type("car", 4.5, 1.8)
        lane = road.lane(1)
        x, y, v = 123.456, lane.d_right + lane.width / 2 + 0.37, 17.25
        s.add_vehicle("a", "car", lane=1, pos=x - info.x_start, speed=v, x=x, y=y)
        s.step()
        assert s.positions(["a"])[0] == pytest.approx([x, y], abs=1e-9)
        assert s.speeds(["a"])[0] == pytest.approx(v, abs=1e-12)
        assert s.lanes(["a"])[0] == 1
        assert s.time == pytest.approx(DT)


def test_set_acceleration_is_exact_under_ballistic(net):
    _, info, road = net
    accels = np.array([1.3, -2.7, 0.0, 2.2, -4.0])
    with _started(net) as s:
        s.ensure_type("car", 4.5, 1.8)
        y = road.lane(0).d_right + road.lane(0).width / 2
        s.add_vehicle("a", "car", lane=0, pos=50.0 - info.x_start, speed=10.0, x=50.0, y=y)
        s.step()
        x, v = s.positions(["a"])[0, 0], s.speeds(["a"])[0]
        for a in accels:
            s.set_accelerations(["a"], np.array([a]))
            s.step()
            x_exp = x + v * DT + 0.5 * a * DT ** 2
            v += a * DT
            x = x_exp
            assert s.speeds(["a"])[0] == pytest.approx(v, abs=1e-12)
            assert s.positions(["a"])[0, 0] == pytest.approx(x_exp, abs=1e-9)
            assert s.accelerations(["a"])[0] == pytest.approx(a, abs=1e-9)


def test_leader_gap_is_bumper_to_bumper(net):
    _, info, road = net
    with _started(net) as s:
        s.ensure_type("car", 4.5, 1.8)
        s.ensure_type("truck", 12.0, 2.5, vclass="truck")
        y = road.lane(2).d_right + road.lane(2).width / 2
        s.add_vehicle("1", "car", 2, 100.0 - info.x_start, 10.0, x=100.0, y=y)
        s.add_vehicle("2", "truck", 2, 130.0 - info.x_start, 8.0, x=130.0, y=y)
        s.step()
        # a non-zero minGap must not leak into the gap
        s.libsumo.vehicle.setMinGap("1", 2.5)
        st = TargetState(s, ["1", "2"])
        st.read()
        assert st.leader.tolist() == [2, -1]
        assert st.gap[0] == pytest.approx(130.0 - 12.0 - 100.0, abs=1e-9)
        assert st.v_lead[0] == pytest.approx(8.0, abs=1e-12)
        assert np.isinf(st.gap[1]) and np.isnan(st.v_lead[1])
        assert st.relinked == 0


def test_failed_insertion_raises(net):
    _, info, _ = net
    # with SUMO's insertion checks a vehicle too close to another stays pending forever
    with _started(net, insertion_checks="all") as s:
        s.ensure_type("car", 4.5, 1.8)
        s.add_vehicle("a", "car", 0, 100.0 - info.x_start, 10.0, control=False)
        s.add_vehicle("b", "car", 0, 102.0 - info.x_start, 10.0, control=False)
        with pytest.raises(InsertionError, match="'b'"):
            s.step()
        assert s.pending() == ("b",)


def test_insertion_off_every_lane_raises(net):
    _, info, _ = net
    with _started(net) as s:
        s.ensure_type("car", 4.5, 1.8)
        s.add_vehicle("lost", "car", 0, 10.0 - info.x_start, 5.0, x=10.0, y=500.0)
        with pytest.raises(InsertionError, match="lost"):
            s.step()


def test_second_session_is_refused(net):
    with _started(net):
        with pytest.raises(RuntimeError, match="singleton"):
            _started(net)
    with _started(net) as s:  # after closing, a new one starts
        assert s.time == 0.0


def test_collisions_are_reported_once_per_pair(net):
    _, info, road = net
    with _started(net) as s:
        s.ensure_type("car", 4.5, 1.8)
        y = road.lane(0).d_right + road.lane(0).width / 2
        s.add_vehicle("a", "car", 0, 100.0 - info.x_start, 10.0, x=100.0, y=y)
        s.add_vehicle("b", "car", 0, 102.0 - info.x_start, 10.0, x=102.0, y=y)
        s.step()
        seen = set()
        for _ in range(3):
            s.set_accelerations(["a", "b"], np.zeros(2))
            s.step()
            seen |= s.collisions()
        assert seen == {("a", "b")}
        assert s.teleports() == 0
        assert s.vehicle_ids() == ("a", "b")
