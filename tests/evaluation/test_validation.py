"""sumo-pf validate's comparison: the distances, the measures on constructed traffic, the
type file's ids, and the studies in SUMO (departures at the recorded state, own types)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from lxml import etree

from sumo_pf.errors import InputError
from sumo_pf.evaluation import validation as V
from sumo_pf.models.idm import PRESETS
from sumo_pf.scenario.folder import Scenario
from sumo_pf.sumo.vtypes import additional_xml, vtype_element

from tests.helpers import SAMPLE


def type_file(path: Path, vids, v_des: float = 30.0, distribution: bool = True,
              prefix: str = "driver_") -> Path:
    """A tiny export-vtypes-like file: one IDM type per vehicle id, and a distribution."""
    root = etree.Element("additional")
    for v in vids:
        vtype_element(root, f"{prefix}{v}", {**PRESETS["default"].to_dict(), "v_des": v_des},
                      0.1, 4.5, 1.8)
    if distribution:
        dist = etree.SubElement(root, "vTypeDistribution", id="drivers")
        for v in vids:
            etree.SubElement(dist, "vType", refId=f"{prefix}{v}", probability=repr(1 / len(vids)))
    path.write_text(additional_xml(root), encoding="utf-8")
    return path


def test_distances_are_zero_for_equal_samples_and_measure_a_shift():
    rng = np.random.default_rng(0)
    a = rng.normal(10, 2, 500)
    same = V.distances(a, a.copy())
    assert same["ks"] == 0 and same["wasserstein"] == 0
    shifted = V.distances(a, a + 3.0)
    assert shifted["wasserstein"] == pytest.approx(3.0)
    assert V.distances(a, a + 100)["ks"] == 1.0
    assert V.distances(a, np.zeros(0))["ks"] is None


class _Road:
    s_min, s_max = 0.0, 100.0


def test_measure_constructed_traffic():
    """Two cars 20 m apart at 10 m/s in lane 0 for 10 s (dt 0.5), a third standing and
    changing lane once: headway 2 s, gap 20 - 5 m, Edie density / flow by hand."""
    dt, n = 0.5, 20
    rows = []
    for k in range(n):
        s1 = 10.0 + 10.0 * k * dt
        rows += [(k, 1, s1 + 20.0, 0, 10.0), (k, 2, s1, 0, 10.0),
                 (k, 3, 5.0, 1 if k < 10 else 2, 0.0)]
    df = pd.DataFrame(rows, columns=["frame", "vehicle_id", "s", "lane", "v"])
    m = V.measure(df, {1: 5.0, 2: 5.0, 3: 4.0}, _Road, (0, n - 1), dt, bin_s=5.0)
    inside = df[(df.s >= 0) & (df.s <= 100)]
    pairs = inside[inside.lane == 0].groupby("frame").size().eq(2).sum()
    assert len(m.samples["headway"]) == pairs and np.allclose(m.samples["headway"], 2.0)
    assert np.allclose(m.per_lane["gap"][0], 15.0)
    assert 1 not in m.per_lane["headway"] or len(m.per_lane["headway"][1]) == 0  # one car alone
    # Edie: vehicle-seconds / (length x bin), vehicle-metres likewise
    b = (inside.frame * dt // 5.0).astype(int)
    k0 = (b == 0).sum() * dt / (100.0 * 5.0) * 1000
    assert m.series["density"][0] == pytest.approx(k0)
    q0 = (inside.v[b == 0] * dt).sum() / (100.0 * 5.0) * 3600
    assert m.series["flow"][0] == pytest.approx(q0)
    assert m.lane_change_total == 1 and sorted(m.samples["lane_changes"]) == [0, 0, 1]
    # travel time over s 10..90 at 10 m/s: 8 s for the follower (it starts at s 10)
    assert np.allclose(m.samples["travel_time"], [8.0])


def test_type_file_ids_and_bad_files(tmp_path):
    tf = V.read_type_file(type_file(tmp_path / "t.xml", [50, 61]))
    assert tf.type_ids == ("driver_50", "driver_61") and tf.distribution == "drivers"
    assert V.driver_types(tf, [50, 61, 66], "driver_") == {50: "driver_50", 61: "driver_61"}
    with pytest.raises(InputError, match="names a vehicle of the scenario"):
        V.driver_types(tf, [1, 2], "driver_")
    with pytest.raises(InputError, match="no vTypeDistribution 'other'"):
        V.read_type_file(tmp_path / "t.xml", "other")
    (tmp_path / "empty.xml").write_text("<additional/>")
    with pytest.raises(InputError, match="defines no vType"):
        V.read_type_file(tmp_path / "empty.xml")
    (tmp_path / "bad.xml").write_text("<additional>")
    with pytest.raises(InputError, match="not an XML type file"):
        V.read_type_file(tmp_path / "bad.xml")
    (tmp_path / "routes.xml").write_text("<routes/>")
    with pytest.raises(InputError, match="expected <additional>"):
        V.read_type_file(tmp_path / "routes.xml")
    with pytest.raises(InputError, match="no such type file"):
        V.read_type_file(tmp_path / "absent.xml")


@pytest.fixture(scope="module")
def sample_studies(tmp_path_factory):
    out = tmp_path_factory.mktemp("studies")
    sc = Scenario.load(SAMPLE)
    # vehicle 50 gets a slow own type (v_des 3 m/s); every other vehicle draws from it
    tf = V.read_type_file(type_file(out / "types.xml", [50], v_des=3.0))
    own = V.driver_types(tf, sc.tracks.df["vehicle_id"].unique(), "driver_")
    return sc, {st.model: st for st in V.write_studies(sc, tf, own, out / "study", [3])}


def test_every_vehicle_departs_at_its_recorded_state(sumo, sample_studies):
    sc, studies = sample_studies
    sim, events = V.run_study(sc, studies["idm-default"], seed=0, isolate=False)
    first_sim = sim.sort_values("frame").drop_duplicates("vehicle_id").set_index("vehicle_id")
    first_rec = (sc.tracks.df.sort_values("frame").drop_duplicates("vehicle_id")
                 .set_index("vehicle_id").loc[first_sim.index])
    assert len(first_sim) == sc.tracks.n_vehicles
    assert (first_sim["frame"] == first_rec["frame"]).all()
    assert (first_sim["lane"] == first_rec["lane"]).all()
    assert np.abs(first_sim["s"] - first_rec["s"]).max() < 1e-3  # rou.xml holds 4 decimals
    assert np.abs(first_sim["v"] - first_rec["v"]).max() < 1e-3
    assert set(events) == {"collisions", "collisions_at_insertion", "emergency_braking",
                           "departure_above_desired"}


def test_own_type_is_used_and_a_seed_repeats_bit_for_bit(sumo, sample_studies):
    sc, studies = sample_studies
    own, _ = V.run_study(sc, studies["per-driver"], seed=3, isolate=False)
    again, _ = V.run_study(sc, studies["per-driver"], seed=3, isolate=False)
    pd.testing.assert_frame_equal(own, again)
    idm, _ = V.run_study(sc, studies["idm-default"], seed=3, isolate=False)
    last = lambda d: d[d.vehicle_id == 50].sort_values("frame")["v"].iloc[-1]  # noqa: E731
    assert last(own) < 3.5 < last(idm)  # its own v_des 3 m/s, not the default IDM's 30


def test_draws_admit_the_recorded_speed(tmp_path):
    root = etree.Element("additional")
    for tid, v_des in (("slow", 15.0), ("fast", 25.0), ("faster", 28.0)):
        vtype_element(root, tid, {**PRESETS["default"].to_dict(), "v_des": v_des}, 0.1, 4.5, 1.8)
    dist = etree.SubElement(root, "vTypeDistribution", id="d", vTypes="slow fast faster",
                            probabilities="0.8 0.1 0.1")
    assert dist is not None
    (tmp_path / "t.xml").write_text(additional_xml(root))
    tf = V.read_type_file(tmp_path / "t.xml")
    assert tf.members == ("slow", "fast", "faster") and tf.probabilities == (0.8, 0.1, 0.1)
    first = pd.DataFrame({"vehicle_id": np.arange(200), "v": np.r_[np.full(100, 20.0), np.full(99, 10.0), 30.0]})
    drawn, none = V.draw_types(tf, first, 70.0, np.random.default_rng(1))
    assert none == 1 and drawn[199] == "faster"  # 30 m/s: no member admits it, the fastest
    assert {drawn[i] for i in range(100)} <= {"fast", "faster"}
    assert "slow" in {drawn[i] for i in range(100, 199)}
    again, _ = V.draw_types(tf, first, 70.0, np.random.default_rng(1))
    assert again == drawn
    # relative types: the lane's limit times speedFactor caps the top speed
    assert tf.top_speed["fast"](20.0) == 20.0


def test_exit_speeds_are_the_front_vehicle_of_each_lane(tmp_path):
    road = type("R", (), {"s_min": 0.0, "s_max": 100.0})()
    df = pd.DataFrame({"frame": [0, 0, 0, 1, 1, 1], "vehicle_id": [1, 2, 3, 1, 2, 3],
                       "s": [50.0, 90.0, 20.0, 51.0, 101.0, 21.0], "lane": [0, 0, 1, 0, 0, 1],
                       "v": [10.0, 8.0, 12.0, 10.0, 8.0, 12.0]})
    v = V.exit_speeds(df, road, (0, 2), 3)
    assert v.shape == (3, 3)
    assert v[0, 0] == 8.0 and v[0, 1] == 12.0 and np.isnan(v[0, 2])
    assert v[1, 0] == 10.0  # vehicle 2 left the section: vehicle 1 is lane 0's front now
    assert np.isnan(v[2]).all()

    class Veh:  # records the boundary's setSpeed calls
        def __init__(self):
            self.calls = []

        def setSpeed(self, vid, speed):
            self.calls.append((vid, speed))

    veh = Veh()
    held = V._hold_beyond(veh, ("a", "b", "c"), np.array([120.0, 50.0, 130.0]), np.array([0, 0, 2]),
                          np.array([8.0, 12.0, np.nan]), 100.0, set())
    # a past the end in lane 0: lane 0's exit speed; c in empty lane 2: the lanes' mean
    assert held == {"a", "c"} and veh.calls == [("a", 8.0), ("c", 10.0)]
    veh.calls.clear()
    held = V._hold_beyond(veh, ("a", "c"), np.array([121.0, 131.0]), np.array([0, 2]),
                          np.full(3, np.nan), 100.0, held)
    assert held == set() and sorted(veh.calls) == [("a", -1.0), ("c", -1.0)]  # released


def test_relative_types_carry_the_limit_they_were_written_for(tmp_path):
    from sumo_pf.sumo.vtypes import vtypes_tree

    d = pd.DataFrame({"vehicle_id": [1, 2], "n_obs": 50, "ess": 10.0, "log_evidence": -1.0,
                      "estimable": True, "v_des_mean": [25.0, 30.0], "tau_mean": 1.2})
    tree, _ = vtypes_tree(d, "d.csv", speed="relative", speed_limit=27.5)
    tree.write(str(tmp_path / "rel.xml"))
    assert V.read_type_file(tmp_path / "rel.xml").relative_limits == (27.5,)
    tree, _ = vtypes_tree(d, "d.csv", speed="absolute")
    tree.write(str(tmp_path / "abs.xml"))
    assert V.read_type_file(tmp_path / "abs.xml").relative_limits == ()


def test_cli_downstream_default_is_the_apis():
    import inspect

    from sumo_pf.cli import validate as cmd
    from sumo_pf.evaluation import validation

    assert inspect.signature(validation.validate).parameters["downstream"].default == \
        validation.DOWNSTREAM_DEFAULT == cmd.DOWNSTREAM_DEFAULT
