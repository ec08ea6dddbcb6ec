"""The closed loop in libsumo: replay is exact, crashes and departures are counted, the
IDM target equals the numpy IDM, runs are deterministic, targets are chosen fairly."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from sumo_pf.models import idm
from sumo_pf.evaluation.prediction import predict
from sumo_pf.evaluation import targets
from sumo_pf.errors import InputError
from sumo_pf.scenario.folder import Scenario, convert
from sumo_pf.data.tracks import Lane, Road, lane_road

from tests.helpers import scenario_from_rows, vehicle_rows

pytestmark = pytest.mark.usefixtures("sumo")

US101_SCENE = "USA_US101-13_1_T-1.xml"  # 43 vehicles, 12.5 s: many feasible t0


@pytest.fixture(scope="session")
def us101(shared_data, tmp_path_factory) -> Scenario:
    src = shared_data / "commonroad" / "us101" / US101_SCENE
    if not src.exists():
        pytest.skip(f"{src} absent")
    return convert([src], tmp_path_factory.mktemp("sc") / "us101")


@pytest.fixture(scope="session")
def ngsim(fixtures, tmp_path_factory) -> Scenario:
    return convert([fixtures / "ngsim" / "i80_coifman-li_frames1000-1299.csv"],
                   tmp_path_factory.mktemp("sc") / "ngsim")


# --------------------------------------------------------------------------- targets
def test_targets_are_eligible_seeded_and_model_independent(us101):
    tr = us101.tracks
    a = targets.choose(tr, 3.0, 5.0, 10, seed=4)
    b = targets.choose(tr, 3.0, 5.0, 10, seed=4)
    assert a == b
    seen = {targets.choose(tr, 3.0, 5.0, 10, seed=s).t0_frame for s in range(8)}
    assert len(seen) > 1  # t0 really is drawn
    h0, h1 = a.history_frames[0], a.horizon_frames[1]
    for v in a.targets:  # present at every frame of history + horizon
        f = tr.vehicle(v)["frame"].to_numpy()
        assert set(range(h0, h1 + 1)) <= set(f.tolist())
    assert len(set(a.targets)) == 10


def test_target_choice_refuses_impossible_requests(us101):
    tr = us101.tracks
    with pytest.raises(InputError, match="--targets all"):
        targets.choose(tr, 3.0, 5.0, 500, seed=0, t0=5.0)
    with pytest.raises(InputError, match="no t0"):
        targets.choose(tr, 3.0, 5.0, 500, seed=0)
    with pytest.raises(InputError, match="outside the data"):
        targets.choose(tr, 3.0, 5.0, 5, seed=0, t0=11.0)
    with pytest.raises(InputError, match="multiple"):
        targets.choose(tr, 3.05, 5.0, 5, seed=0)
    allv = targets.choose(tr, 3.0, 5.0, "all", seed=0, t0=5.0)
    assert len(allv.targets) == allv.eligible == len(targets.eligible_at(tr, allv.t0_frame, 30, 50))


# --------------------------------------------------------------------------- replay = 0
@pytest.mark.parametrize("scene", ["us101", "ngsim"])
def test_replay_model_has_zero_error_and_no_events(scene, request):
    sc = request.getfixturevalue(scene)
    r = predict(sc, "replay", targets=8, history=3, horizon=5, seed=2, progress=False)
    m = r.metrics
    assert len(m["rmse_position_m"]) == 50
    assert max(m["rmse_position_m"]) < 1e-6
    assert max(m["rmse_speed_mps"]) < 1e-6
    assert m["collisions"] == 0 and m["collision_vehicle_steps"] == 0
    assert m["emergency_braking"] == 0
    # off-road and hard braking are whatever the recording itself shows, nothing more
    assert m["offroad"] == m["recorded"]["offroad"]
    assert m["hard_brakes"] == m["recorded"]["hard_brakes"]


def test_replay_with_sumo_driven_others_keeps_targets_exact(us101):
    m = predict(us101, "replay", targets=5, history=3, horizon=5, seed=3, others="idm",
                progress=False).metrics
    assert max(m["rmse_position_m"]) < 1e-6


# --------------------------------------------------------------------------- constructed
@pytest.fixture
def stopped_ahead(tmp_path) -> Scenario:
    """Lane 0: a vehicle stopped at s = 200 for 8 s; a follower 60 m behind it at 15 m/s
    whose recording brakes smoothly to a halt (only the start state matters here)."""
    road = lane_road([(0, -7.0, -3.5), (1, -3.5, 0.0)], 0.0, 400.0)
    frames = np.arange(0, 81)
    lead = vehicle_rows(1, frames, np.full(81, 200.0), np.zeros(81), 0, road)
    t = frames * 0.1
    v = np.maximum(0.0, 15.0 - 2.0 * t)
    s = 140.0 + np.cumsum(np.r_[0.0, 0.5 * (v[1:] + v[:-1]) * 0.1])
    follower = vehicle_rows(2, frames, s, v, 0, road)
    return scenario_from_rows(tmp_path, pd.concat([lead, follower]), road)


def test_const_speed_into_a_stopped_vehicle_is_one_collision_and_idm_is_none(stopped_ahead):
    crash = predict(stopped_ahead, "const-speed", target_ids=[2], t0=1.0, history=1,
                    horizon=5, seed=0, progress=False).metrics
    # 60 m - 4.5 m at 15 m/s: contact after ~3.7 s, and the overlap then persists
    assert crash["collisions"] == 1
    assert crash["collisions_target"] == 1
    assert crash["collision_pairs"] == [["1", "2"]]
    steps_in_contact = crash["collision_vehicle_steps"] // 2
    assert 5 <= steps_in_contact <= 15
    assert crash["collision_vehicle_steps"] == crash["collision_vehicle_steps_target"] * 2
    assert crash["events_per_step"]["collisions"][-1] == 1
    safe = predict(stopped_ahead, "idm-default", target_ids=[2], t0=1.0, history=1,
                   horizon=5, seed=0, progress=False).metrics
    assert safe["collisions"] == 0 and safe["collision_vehicle_steps"] == 0


def test_driving_past_the_end_of_an_auxiliary_lane_is_off_road(tmp_path):
    lanes = (Lane(0, 3.5, -7.0, -3.5, 0.0, 250.0, "aux"), Lane(1, 3.5, -3.5, 0.0, 0.0, 400.0))
    road = Road(lanes=lanes, s_min=0.0, s_max=400.0)
    frames = np.arange(0, 81)
    v = np.full(81, 20.0)
    # the target is on the auxiliary lane at t0 = 1 s (s = 190 m) and cannot change lanes
    aux = vehicle_rows(1, frames, 170.0 + 2.0 * frames, v, 0, road)
    other = vehicle_rows(2, frames, 100.0 + 2.0 * frames, v, 1, road)
    sc = scenario_from_rows(tmp_path, pd.concat([aux, other]), road)
    r = predict(sc, "const-speed", target_ids=[1], t0=1.0, history=1, horizon=5, seed=0,
                progress=False)
    tr = r.trajectories[r.trajectories["step"] > 0]
    beyond = int(((tr["s_sim"] - 4.5 / 2) > 250.0).sum())
    assert beyond > 10
    assert r.metrics["offroad"] == beyond
    assert r.metrics["offroad_vehicles"] == 1
    assert r.metrics["events_per_step"]["offroad"][-1] == beyond
    # the other vehicle, on a full lane, never counts (targets only)
    ok = predict(sc, "const-speed", target_ids=[2], t0=1.0, history=1, horizon=5, seed=0,
                 progress=False)
    assert ok.metrics["offroad"] == 0


# --------------------------------------------------------------------------- IDM twin
def test_idm_target_equals_numpy_idm_fed_the_same_leader_states(us101):
    """Closed loop (SUMO) vs sumo_pf.models.idm: same start, leader states from the recording (or
    from the simulation when the leader is itself a target), SUMO's leader choice."""
    r = predict(us101, "idm-default", targets=10, history=3, horizon=5, seed=5,
                progress=False)
    tr = r.trajectories.sort_values(["step", "vehicle_id"])
    df = us101.tracks.df.set_index(["vehicle_id", "frame"])
    length = us101.tracks.df.groupby("vehicle_id")["length"].first()
    p = idm.PRESETS["default"]
    dt = us101.dt
    ids = np.asarray(r.selection.targets)
    sim = {k: tr[k].to_numpy().reshape(-1, len(ids)) for k in ("s_sim", "v_sim", "leader_sim", "frame")}
    s, v = sim["s_sim"][0].copy(), sim["v_sim"][0].copy()
    worst = 0.0
    n_led = 0
    for k in range(sim["s_sim"].shape[0] - 1):
        lead = sim["leader_sim"][k]
        gap = np.full(len(ids), np.inf)
        vl = np.full(len(ids), np.nan)
        for i, lid in enumerate(lead):
            if lid < 0:
                continue
            n_led += 1
            if lid in ids:
                j = int(np.flatnonzero(ids == lid)[0])
                ls_, lv = s[j], v[j]
            else:
                row = df.loc[(lid, sim["frame"][k][i])]
                ls_, lv = row["s"], max(row["v"], 0.0)
            gap[i] = ls_ - length[lid] - s[i]
            vl[i] = lv
        a = idm.clamp_accel(idm.idm_accel(v, gap, vl, p), v, dt, p)
        s, v = idm.step(s, v, a, dt)
        worst = max(worst, np.abs(s - sim["s_sim"][k + 1]).max(), np.abs(v - sim["v_sim"][k + 1]).max())
    assert n_led > 100  # the comparison really exercised car following
    assert worst < 1e-9


# --------------------------------------------------------------------------- determinism
def test_same_seed_same_outputs_except_runtime(us101, tmp_path):
    outs = []
    for name in ("a", "b"):
        predict(us101, "idm-pf", targets=4, history=3, horizon=2, seed=7, sample=True,
                model_options={"n_particles": 64}, out=tmp_path / name, progress=False)
        m = json.loads((tmp_path / name / "metrics.json").read_text())
        m.pop("runtime_s", None)  # in timings.json since issue 12
        outs.append(m)
        assert {p.name for p in (tmp_path / name).iterdir()} >= {
            "metrics.json", "trajectories.parquet", "fcd.xml", "run.log", "rmse.png", "events.png"}
    assert outs[0] == outs[1]
    ta = pd.read_parquet(tmp_path / "a" / "trajectories.parquet")
    tb = pd.read_parquet(tmp_path / "b" / "trajectories.parquet")
    pd.testing.assert_frame_equal(ta, tb)
    assert (tmp_path / "a" / "fcd.xml").read_bytes() == (tmp_path / "b" / "fcd.xml").read_bytes()
    other = predict(us101, "idm-pf", targets=4, history=3, horizon=2, seed=8, sample=True,
                    model_options={"n_particles": 64}, progress=False).metrics
    assert other["targets"] != outs[0]["targets"] or other["t0"] != outs[0]["t0"]


@pytest.mark.parametrize("kw, option", [
    ({"history": 1e308}, "--history"), ({"horizon": 9.3e18}, "--horizon"),
    ({"horizon": 1522.0}, "--horizon"), ({"t0": -1e308}, "--t0")])
def test_windows_no_recording_can_give_are_refused(fixtures, kw, option):
    """An OverflowError ("internal error") or an unclear "no t0 has ..." before (fuzz corpus)."""
    from sumo_pf.data import readers

    tracks = readers.read(fixtures / "ngsim" / "i80_coifman-li_frames1000-1299.csv")
    args = {"history": 1.0, "horizon": 1.0, "n_targets": 1, "seed": 0, **kw}
    with pytest.raises(InputError, match=option):
        targets.choose(tracks, **args)
