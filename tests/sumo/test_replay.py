"""Replaying a converted real scene reproduces every recorded position (< 0.05 m)."""
from __future__ import annotations

import subprocess

import numpy as np
import pytest

from sumo_pf.sumo.network import sumo_binary
from sumo_pf.sumo.replay import ReplayEngine, replay
from sumo_pf.scenario.folder import convert
from sumo_pf.sumo.session import SumoSession

pytestmark = [pytest.mark.usefixtures("sumo"), pytest.mark.slow]  # whole replays in SUMO, one per case


TOL = 0.05
US101 = ["USA_US101-10_1_T-1.xml",  # auxiliary lane, a 5 m gap between lanes, a recorded overlap
         "USA_US101-22_1_T-1.xml"]  # the largest scene (54 vehicles)


def _check_exact(sc, res, frames=None):
    df = sc.tracks.df
    if frames is not None:
        df = df[df["frame"].between(*frames)]
    # every recorded (vehicle, frame) is in the replay, at its recorded place
    assert len(res) == len(df)
    assert res["s"].notna().all()
    assert res.attrs["max_error"] < TOL
    assert res["error"].max() < TOL
    assert np.abs(res["v_sumo"] - np.maximum(res["v"], 0)).max() < 1e-6
    assert res.attrs["teleports"] == 0
    assert res.attrs["pending"] == 0
    assert res.attrs["collisions_not_in_data"] == 0


@pytest.mark.parametrize("name", ["i80_18col_40-46s.txt", "i80_coifman-li_frames1000-1299.csv"])
def test_replay_ngsim_fixture_is_exact(fixtures, tmp_path, name):
    path = fixtures / "ngsim" / name
    assert path.exists(), f"committed fixture {path} is missing"
    sc = convert([path], tmp_path / "sc")
    res = replay(sc)
    _check_exact(sc, res)
    print(f"{name}: max replay error {res.attrs['max_error']:.3g} m")


@pytest.mark.shared
@pytest.mark.parametrize("name", US101)
def test_replay_commonroad_us101_is_exact(shared_data, tmp_path, name):
    sc = convert([shared_data / "commonroad" / "us101" / name], tmp_path / "sc")
    res = replay(sc)
    _check_exact(sc, res)


@pytest.mark.parametrize("direction", [1, 2])
def test_replay_highd_fixture_is_exact(tmp_path, direction):
    from tests.helpers import write_highd_recording
    tracks = write_highd_recording(tmp_path / "raw")
    sc = convert([tracks], tmp_path / "sc", direction=direction)
    assert sc.dt == pytest.approx(0.04)
    res = replay(sc)
    _check_exact(sc, res)
    assert res.attrs["collisions"] == 0  # the generator never overlaps vehicles


@pytest.fixture(scope="module")
def ngsim_scenario(fixtures, tmp_path_factory):
    path = fixtures / "ngsim" / "i80_18col_40-46s.txt"
    assert path.exists(), f"committed fixture {path} is missing"
    return convert([path], tmp_path_factory.mktemp("ng") / "sc")


def test_replay_from_t0_inserts_vehicles_present_there(ngsim_scenario):
    sc = ngsim_scenario
    f0, f1 = sc.tracks.frames
    mid = (f0 + f1) // 2
    res = replay(sc, t0=(mid - f0) * sc.dt)  # seconds from the scenario start
    assert res["frame"].min() == mid
    _check_exact(sc, res, frames=(mid, f1))
    # the vehicles already on the road at t0 were all inserted at once, at their state
    at_mid = sc.tracks.df[sc.tracks.df["frame"] == mid]
    assert set(res.loc[res["frame"] == mid, "vehicle_id"]) == set(at_mid["vehicle_id"])


def test_targets_are_left_to_the_caller(ngsim_scenario):
    sc = ngsim_scenario
    tr = sc.tracks
    f0, _ = tr.frames
    counts = tr.df.groupby("vehicle_id")["frame"].agg(["min", "size"])
    target = int(counts[(counts["min"] == f0)]["size"].idxmax())
    with SumoSession() as s:
        s.start(sc.net_file, tr.dt)
        eng = ReplayEngine(s, tr, sc.network, targets=[target])
        eng.start()
        tid = str(target)
        x0, v0 = s.positions([tid])[0, 0], s.speeds([tid])[0]
        rec0 = tr.df[(tr.df["vehicle_id"] == target) & (tr.df["frame"] == f0)].iloc[0]
        assert x0 == pytest.approx(rec0["s"], abs=1e-9)
        for k in range(1, 4):
            s.set_accelerations([tid], np.array([0.0]))
            eng.step()
            # constant speed from the recorded entry state, not the recording
            assert s.positions([tid])[0, 0] == pytest.approx(x0 + k * v0 * tr.dt, abs=1e-9)
            others = [v for v in eng.present if v != tid]
            st = eng.sumo_state()
            st = st[st["vehicle_id"] != target].merge(eng.recorded(eng.frame), on=["vehicle_id", "frame"])
            assert len(st) == len(others)
            assert np.abs(st["s_sumo"] - st["s"]).max() < 1e-9


@pytest.mark.shared
def test_plain_sumo_replays_the_sumocfg(shared_data, tmp_path):
    sc = convert([shared_data / "commonroad" / "us101" / "USA_US101-22_1_T-1.xml"], tmp_path / "sc")
    res = subprocess.run([sumo_binary("sumo"), "-c", str(sc.cfg_file), "--fcd-output",
                          str(tmp_path / "out.fcd.xml")], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    out = (tmp_path / "out.fcd.xml").read_text()
    # every recorded vehicle appears in plain SUMO's replay
    ids = {int(x.split('"')[0]) for x in out.split('<vehicle id="')[1:]}
    assert ids == set(sc.tracks.vehicle_ids.tolist())
