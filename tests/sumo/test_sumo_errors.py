"""SUMO's own errors reach the user as one line with the file they name; replay windows
are bounded by the data before anything is allocated; lost vehicles are explained only by
causes that were checked."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sumo_pf.errors import InputError
from sumo_pf.scenario.folder import Scenario
from sumo_pf.sumo.errors import SumoError
from sumo_pf.sumo.replay import replay
from sumo_pf.sumo.session import SumoSession, active
from sumo_pf.sumo.window import check_steps, data_off_network, window_frames

pytestmark = [pytest.mark.usefixtures("sumo"), pytest.mark.slow]  # whole replays in SUMO, one per case

SAMPLE = Path(__file__).resolve().parents[2] / "scenarios" / "i80-sample"


@pytest.fixture(scope="module")
def sample() -> Scenario:
    return Scenario.load(SAMPLE)


@pytest.fixture
def broken_net(tmp_path, sample) -> Path:
    text = sample.net_file.read_text()
    net = tmp_path / "broken.net.xml"
    net.write_text(text[: len(text) // 2])
    return net


def test_broken_network_is_one_line_with_its_file(broken_net, capfd):
    with pytest.raises(SumoError) as info:
        with SumoSession() as s:
            s.start(broken_net, 0.1)
    err = info.value
    assert isinstance(err, InputError) and err.file == str(broken_net)
    line = err.one_line()
    assert line.startswith(f"{broken_net}: SUMO could not start: unexpected end of input")
    assert "Process Error" not in line and "\n" not in line
    assert "unexpected end of input" not in capfd.readouterr().err  # not printed raw
    assert active() is None


def test_a_failed_start_leaves_libsumo_usable(broken_net, sample):
    """The benchmark's workers run many simulations in one process."""
    with pytest.raises(SumoError):
        with SumoSession() as s:
            s.start(broken_net, 0.1)
    with SumoSession() as s:
        s.start(sample.net_file, 0.1)
        s.step()
        assert s.time == pytest.approx(0.1)


def test_a_refused_command_names_sumo_text_and_time(sample):
    with pytest.raises(SumoError) as info:
        with SumoSession() as s:
            s.start(sample.net_file, 0.1)
            s.step()
            s.set_accelerations(["nope"], np.array([1.0]))
    line = info.value.one_line()
    assert "Vehicle 'nope' is not known" in line and "t=0.1 s" in line
    assert active() is None


def test_isolated_replay_equals_in_process_replay(sample):
    a = replay(sample, isolate=True)
    b = replay(sample, isolate=False)
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    assert a.attrs == b.attrs
    assert a.attrs["max_error"] == 0.0


def test_replay_times_are_seconds_from_the_scenario_start(sample):
    f0, f1 = sample.tracks.frames
    dt = sample.tracks.dt
    res = replay(sample, t0=1.0, t1=2.0, isolate=False)
    assert (res["frame"].min(), res["frame"].max()) == (f0 + round(1 / dt), f0 + round(2 / dt))
    assert res["time"].min() == pytest.approx(1.0) and res["time"].max() == pytest.approx(2.0)
    assert res["recording_time"].min() == pytest.approx((f0 + round(1 / dt)) * dt)
    # the whole scenario, named in the one clock: the same frames as no window at all
    assert window_frames(sample.tracks, 0.0, (f1 - f0) * dt) == (f0, f1)
    assert window_frames(sample.tracks, None, None) == (f0, f1)


@pytest.mark.parametrize("t0, t1, match", [(float("nan"), None, "--t0 must be a finite"),
                                           (None, float("inf"), "--t1 must be a finite"),
                                           (1e9, None, "--t0 1e.09 s is outside the scenario"),
                                           (None, -1.0, "--t1 -1 s is outside the scenario"),
                                           (-0.2, None, "--t0 -0.2 s is outside"),
                                           (100.0, None, "--t0 100 s is outside the scenario: the "
                                                         r"scenario spans 0..29.9 s .*recording time "
                                                         r"100..129.9 s"),
                                           (20.0, 10.0, "--t1 10 s is before --t0 20 s")])
def test_replay_window_refusals(sample, t0, t1, match):
    with pytest.raises(InputError, match=match):
        window_frames(sample.tracks, t0, t1, ("--t0", "--t1"))


def test_sparse_frames_are_refused_before_allocating():
    check_steps(0, 1000, 100)  # dense enough
    with pytest.raises(InputError, match="implausible"):
        check_steps(0, 10**12, 5)


def _moved(sample: Scenario, vid: int, d: float) -> Scenario:
    df = sample.tracks.df.copy()
    df.loc[df["vehicle_id"] == vid, "d"] = d
    return replace(sample, tracks=replace(sample.tracks, df=df))


def test_vehicle_off_the_lanes_is_explained(sample):
    vid = int(sample.tracks.df["vehicle_id"].iloc[0])
    sc = _moved(sample, vid, -1000.0)
    with pytest.raises(InputError, match=r"off the network's lanes \(the lanes span d ="):
        replay(sc, isolate=False)
    assert data_off_network(sc.tracks, sc.network) is not None
    assert data_off_network(sample.tracks, sample.network) is None
