"""The learned predictor (a GRU policy): its numpy inference is the trainer's torch forward,
it reads the history window only, and a bad weights file is refused in one line."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sumo_pf.data.tracks import Tracks, TracksMeta, lane_road, normalise
from sumo_pf.errors import InputError
from sumo_pf.models import blackbox as bb
from sumo_pf.models import learned as lm
from sumo_pf.models.controllers import ControlInput

ROOT = Path(__file__).resolve().parents[2]

#: tools/train_learned.py's fixed reference input (reference_io): 2 drivers, 4 history steps
#: read into the memory, then 3 closed-loop steps (the second driver loses its leader)
REF_V = [[10.0, 10.2, 10.3, 10.1, 10.0, 9.8, 9.5], [3.0, 2.5, 2.0, 1.0, 0.5, 0.2, 0.0]]
REF_GAP = [[20.0, 19.5, 19.0, 18.0, 17.0, 16.5, 16.0], [5.0, 4.0, 3.5, 3.0, 2.5, 2.4, np.inf]]
REF_V_LEAD = [[9.0, 9.0, 8.5, 8.0, 8.0, 8.0, 7.5], [2.0, 1.5, 1.0, 0.5, 0.5, 0.5, np.nan]]
REF_A_PREV = [[0.0, 2.0, 1.0, -2.0, -1.0, -2.0, -3.0], [0.0, -5.0, -5.0, -10.0, -5.0, -3.0, -2.0]]
#: the accelerations of the committed net's torch forward (float64) on that input, as the
#: training script printed them into the model's meta_json["reference"]
REF_ACCEL = [[-0.17355531726287776, -0.7990997973781083, -1.4561320053385136],
             [-1.3856273126324026, -1.7711783675137078, -1.7069957185655753]]


@pytest.fixture(scope="module")
def model() -> lm.GRUModel:
    return lm.load_model()


def _ref_features() -> np.ndarray:
    return np.stack([bb.features(np.array(REF_V)[:, k], np.array(REF_GAP)[:, k],
                                 np.array(REF_V_LEAD)[:, k], np.array(REF_A_PREV)[:, k])
                     for k in range(7)])


def test_committed_model_is_small_and_records_its_training(model: lm.GRUModel) -> None:
    assert lm.DEFAULT_MODEL.stat().st_size < 1_000_000
    assert 0 < model.n_parameters < 50_000 and model.dt == pytest.approx(0.1)
    meta = model.meta
    assert meta["seed"] == 0 and "tools/train_learned.py" in meta["command"]
    assert meta["training_data"]["data"] == "development" and meta["training_data"]["files_used"]
    # the literal reference below is the one the training script wrote beside the weights
    ref = meta["reference"]
    assert ref["v"] == REF_V and ref["a_prev"] == REF_A_PREV and ref["warm_steps"] == 4
    assert np.array_equal(np.array(ref["gap"]), np.array(REF_GAP))
    np.testing.assert_array_equal(np.array(ref["accelerations"]), np.array(REF_ACCEL))


def test_numpy_inference_matches_the_torch_forward(model: lm.GRUModel) -> None:
    x = _ref_features()
    h = model.warm(x[:4])
    got = []
    for k in range(4, 7):
        h, a = model.step(h, x[k])
        got.append(a)
    np.testing.assert_allclose(np.array(got).T, np.array(REF_ACCEL), rtol=0, atol=1e-10)
    # and the numbers say something: the two drivers are told different things
    assert np.ptp(np.array(REF_ACCEL)) > 0.05


def _scene(n: int = 41, brake_from: int = 35) -> Tracks:
    """Vehicle 1 follows vehicle 2 on one lane at 0.1 s; the leader brakes from a frame on."""
    rows = []
    s1, s2, v2 = 0.0, 30.0, 12.0
    for f in range(n):
        if f >= brake_from:
            v2 = max(v2 - 0.3, 0.0)
        rows.append(dict(vehicle_id=1, frame=f, s=s1, v=11.0, leader_id=2, length=4.5))
        rows.append(dict(vehicle_id=2, frame=f, s=s2, v=v2, leader_id=-1, length=4.5))
        s1 += 11.0 * 0.1
        s2 += v2 * 0.1
    df = pd.DataFrame(rows)
    df = df.assign(time=df.frame * 0.1, d=-1.8, lane=0, a=0.0, width=1.8, vclass="passenger",
                   source_id=df.vehicle_id, source_lane=1)
    road = lane_road([(0, -3.6, 0.0)], 0.0, 500.0)
    return Tracks(df=normalise(df), meta=TracksMeta(dt=0.1, dataset="test"), road=road)


def _input(p: lm.LearnedPolicy, tracks: Tracks, frame: int, step: int, a: float) -> ControlInput:
    r = tracks.df.set_index(["vehicle_id", "frame"])
    me, lead = r.loc[(1, frame)], r.loc[(2, frame)]
    one = lambda x: np.array([float(x)])  # noqa: E731
    return ControlInput(ids=np.array([1]), v=one(me.v), gap=one(lead.s - lead.length - me.s),
                        v_lead=one(lead.v), a=one(a), s=one(me.s), d=one(me.d),
                        lane=np.array([0]), length=one(me.length), dt=0.1, step=step)


def test_the_memory_reads_the_history_only(model: lm.GRUModel) -> None:
    t0 = 30
    rng = np.random.default_rng(0)
    a = lm.LearnedPolicy(model)
    a.prepare(_scene().window(0, t0), [1], rng)
    # the leader braking after t0 cannot be in the memory (the window ends at t0) ...
    b = lm.LearnedPolicy(model)
    b.prepare(_scene(brake_from=t0 + 1).window(0, t0), [1], rng)
    assert np.array_equal(a.h, b.h) and np.array_equal(a.a_last, b.a_last)
    # ... while braking inside the history changes it (the check can fail)
    c = lm.LearnedPolicy(model)
    c.prepare(_scene(brake_from=20).window(0, t0), [1], rng)
    assert not np.allclose(a.h, c.h)
    # the t0 row is the first closed-loop input, not part of the memory
    d = lm.LearnedPolicy(model)
    d.prepare(_scene(brake_from=t0).window(0, t0), [1], rng)
    assert np.array_equal(a.h, d.h)
    # first step: SUMO reports a = 0 for a just-inserted vehicle; the policy uses the last
    # history step's acceleration instead, from step 1 on what SUMO realised
    tracks = _scene()
    h0 = a.h.copy()
    got = a.accelerations(_input(a, tracks, t0, 0, a=0.0))
    x = bb.features(np.array([11.0]), _input(a, tracks, t0, 0, 0.0).gap, np.array([12.0]), a.a_last)
    assert np.array_equal(got, model.step(h0, x)[1])
    h1 = a.h.copy()
    got = a.accelerations(_input(a, tracks, t0 + 1, 1, a=-0.7))
    x = bb.features(np.array([11.0]), _input(a, tracks, t0 + 1, 1, 0.0).gap, np.array([12.0]),
                    np.array([-0.7]))
    assert np.array_equal(got, model.step(h1, x)[1])


def test_a_scenario_at_another_step_is_refused(model: lm.GRUModel) -> None:
    tracks = _scene()
    from dataclasses import replace

    other = replace(tracks, meta=TracksMeta(dt=0.04, dataset="test"))
    with pytest.raises(InputError, match="trained at a step of 0.1 s"):
        lm.LearnedPolicy(model).prepare(other.window(0, 30), [1], np.random.default_rng(0))


def test_registered_and_run_in_the_closed_loop_with_the_history_window(sumo, tmp_path) -> None:
    """``--model learned`` end to end on the bundled sample: prepare gets frames up to t0
    only, and the run gives finite errors."""
    from sumo_pf.evaluation.controllers import make
    from sumo_pf.evaluation.prediction import predict
    from sumo_pf.scenario.folder import Scenario

    assert isinstance(make("learned"), lm.LearnedPolicy)
    seen = {}

    class Probe(lm.LearnedPolicy):
        def prepare(self, history_tracks, target_ids, rng):
            seen["frames"] = history_tracks.frames
            super().prepare(history_tracks, target_ids, rng)

    sc = Scenario.load(ROOT / "scenarios" / "i80-sample")
    res = predict(sc, Probe(), targets=4, seed=0, horizon=2.0, progress=False, fcd_output=False)
    assert seen["frames"][1] == res.metrics["t0_frame"]
    assert seen["frames"][0] == res.metrics["t0_frame"] - 30
    assert np.isfinite(res.metrics["rmse_position_m"]).all()


def _rewrite(src: Path, dst: Path, **change: np.ndarray | None) -> None:
    with np.load(src) as z:
        arrays = {k: z[k] for k in z.files}
    for k, v in change.items():
        if v is None:
            del arrays[k]
        else:
            arrays[k] = v
    bb.write_npz(arrays, dst)


@pytest.mark.parametrize("case", ["no-file", "not-npz", "missing", "nan", "shape", "version",
                                  "features", "dt"])
def test_bad_weights_file_refused_in_one_line(case: str, tmp_path: Path, model: lm.GRUModel) -> None:
    src, bad = lm.DEFAULT_MODEL, tmp_path / "bad.npz"
    if case == "not-npz":
        bad.write_text("w_ih,w_hh\n1,2\n")
    elif case == "missing":
        _rewrite(src, bad, w_hh=None)
    elif case == "nan":
        w = model.w_ih.copy()
        w[0, 0] = np.nan
        _rewrite(src, bad, w_ih=w)
    elif case == "shape":
        _rewrite(src, bad, w_out=model.w_out[:-1])
    elif case == "version":
        _rewrite(src, bad, format_version=np.array(99))
    elif case == "features":
        _rewrite(src, bad, feature_names=np.array(["v", "gap", "dv", "thw", "jerk"]))
    elif case == "dt":
        _rewrite(src, bad, dt=np.array(0.0))
    else:
        bad = tmp_path / "nope.npz"
    with pytest.raises(InputError) as info:
        lm.LearnedPolicy(model=bad)
    line = info.value.one_line()
    assert str(bad) in line and "\n" not in line


def test_history_arrays_gap_and_leader_speed_from_the_leaders_rows() -> None:
    tracks = _scene().window(0, 30)
    hist = lm.history_arrays(tracks, [1])
    r = tracks.df.set_index(["vehicle_id", "frame"])
    assert hist["gap"][5, 0] == pytest.approx(r.loc[(2, 5)].s - 4.5 - r.loc[(1, 5)].s)
    assert hist["v_lead"][5, 0] == r.loc[(2, 5)].v and hist["mask"].all()
    assert (hist["a"] == 0).all()  # constant speed 11 m/s


def test_prepare_reads_what_the_trainer_reads(model: lm.GRUModel) -> None:
    """The memory at t0 is the GRU over bb.features of the recorded rows before t0 (own
    speed, gap to the leader, its speed, v_t - v_{t-1} over dt; 0 at the first row), as
    tools/train_learned.py builds them from a pair."""
    tracks = _scene(brake_from=10)
    t0 = 30
    r = tracks.df.set_index(["vehicle_id", "frame"])
    f = np.arange(0, t0)
    v = r.loc[1].loc[f, "v"].to_numpy()
    gap = r.loc[2].loc[f, "s"].to_numpy() - 4.5 - r.loc[1].loc[f, "s"].to_numpy()
    a = np.concatenate([[0.0], np.diff(v) / 0.1])
    x = bb.features(v, gap, r.loc[2].loc[f, "v"].to_numpy(), a)[:, None, :]
    p = lm.LearnedPolicy(model)
    p.prepare(tracks.window(0, t0), [1], np.random.default_rng(0))
    np.testing.assert_allclose(p.h, model.warm(x), rtol=0, atol=1e-12)
