"""The behaviour-cloned black-box policy: model file, real held-out accuracy, closed loop."""
from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

from sumo_pf.data.pairs import load_pairs
from sumo_pf.models import blackbox as bb
from sumo_pf.models import follower as cf
from sumo_pf.errors import InputError
from sumo_pf.models.idm import PRESETS

PAIRS = Path("cf_pairs") / "i80_teryzh" / "train"


@pytest.fixture(scope="module")
def model() -> bb.MLPModel:
    return bb.load_model()


@pytest.fixture(scope="module")
def heldout(model: bb.MLPModel, shared_data: Path) -> list[cf.Pair]:
    """A few of the pairs whose DRIVERS the committed model never saw in training."""
    names = model.meta["training_data"]["heldout_files"][:8]
    return [load_pairs(shared_data / PAIRS / n)[0] for n in names]


def test_committed_model_loads_and_is_small(model: bb.MLPModel) -> None:
    assert bb.DEFAULT_MODEL.stat().st_size < 200_000
    assert model.feature_names == bb.FEATURES
    assert 0 < model.n_parameters < 20_000
    assert set(model.meta["training_data"]["heldout_drivers"])  # the split is recorded
    assert model.meta["seed"] == 0 and "train_blackbox.py" in model.meta["command"]


def test_predictions_deterministic_and_physically_clipped(model: bb.MLPModel) -> None:
    rng = np.random.default_rng(3)
    n = 500
    v = rng.uniform(0, 40, n)
    gap = np.where(rng.random(n) < 0.2, np.inf, rng.uniform(-5, 150, n))
    v_lead = np.where(np.isfinite(gap), rng.uniform(0, 40, n), np.nan)
    a_prev = rng.uniform(-9, 4, n)
    a1 = bb.BlackBoxPolicy().accelerations(v, gap, v_lead, a_prev, 0.1)
    a2 = bb.BlackBoxPolicy(bb.load_model()).accelerations(v, gap, v_lead, a_prev, 0.1)
    assert np.array_equal(a1, a2)
    assert np.isfinite(a1).all() and (a1 >= bb.A_MIN).all() and (a1 <= bb.A_MAX).all()
    # it learned the sign of car following: closing in on a stopped leader 3 m ahead gives
    # a lower acceleration than a leader at the own speed 30 m ahead (how MUCH lower is
    # left to the net: there is no safety layer, and one step barely moves from a_prev)
    one = np.zeros(1)
    assert model.accel(one + 15, one + 3, one, one)[0] < model.accel(one + 15, one + 30, one + 15, one)[0] - 0.2


def test_no_leader_is_a_far_leader_at_own_speed() -> None:
    v = np.array([5.0, 20.0])
    free = bb.features(v, np.array([np.inf, np.nan]), np.array([np.nan, 3.0]), np.zeros(2))
    far = bb.features(v, np.full(2, bb.GAP_MAX), v, np.zeros(2))
    assert np.array_equal(free, far)
    clipped = bb.features(v, np.array([-2.0, 1e4]), v, np.zeros(2))
    assert clipped[0, 1] == 0.0 and clipped[1, 1] == bb.GAP_MAX


def test_standardisation_round_trips(model: bb.MLPModel) -> None:
    x = np.random.default_rng(0).normal(size=(50, len(bb.FEATURES))) * 10
    z = bb.standardise(x, model.x_mean, model.x_std)
    assert np.allclose(bb.unstandardise(z, model.x_mean, model.x_std), x, atol=1e-12)
    assert not np.allclose(z, x)


def test_save_load_round_trip_and_same_bytes(model: bb.MLPModel, tmp_path: Path) -> None:
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    bb.save_model(model, a)
    bb.save_model(bb.load_model(a), b)
    assert a.read_bytes() == b.read_bytes()
    again = bb.load_model(b)
    x = bb.features(np.array([10.0, 25.0]), np.array([12.0, np.inf]), np.array([8.0, np.nan]),
                    np.array([0.3, -0.1]))
    assert np.array_equal(again.predict_features(x), model.predict_features(x))


def test_heldout_one_step_error_beats_zero(model: bb.MLPModel, heldout: list[cf.Pair]) -> None:
    xs, ys = zip(*(bb.pair_samples(p.s_f, p.s_l, p.leader_length, p.dt) for p in heldout))
    x, y = np.vstack(xs), np.concatenate(ys)
    err = np.sqrt(np.mean((model.accel(x[:, 0], x[:, 1], x[:, 0] + x[:, 2], x[:, 4]) - y) ** 2))
    zero = np.sqrt(np.mean(y ** 2))
    assert err < 0.5 * zero, (err, zero)


def test_closed_loop_behind_real_leader_stays_finite(model: bb.MLPModel,
                                                     heldout: list[cf.Pair]) -> None:
    policy = bb.BlackBoxPolicy(model)
    for p in heldout[:4]:
        xs, vs, acc = bb.follow_recorded_leader(
            lambda v, g, vl, ap: policy.accelerations(v, g, vl, ap, p.dt),
            p.s_l, p.v_l, p.leader_length, p.s_f[0], p.v_f[0], 0.0, p.dt)
        assert np.isfinite(xs).all() and np.isfinite(vs).all()
        assert (vs >= 0).all() and (acc >= bb.A_MIN).all() and (acc <= bb.A_MAX).all()
        gap = p.s_l - p.leader_length - xs[:, 0]
        # it follows: the spacing stays within the range a human leaves, not 1 km behind
        assert np.median(np.abs(gap - p.gap)) < 30.0


def test_follow_recorded_leader_matches_carfollowing_for_idm(heldout: list[cf.Pair]) -> None:
    """The helper uses the project's timing and kinematics: with IDM it is cf's simulation."""
    from sumo_pf.models.idm import clamp_accel, idm_accel

    p = heldout[0]
    par = PRESETS["default"]
    xs, _, _ = bb.follow_recorded_leader(
        lambda v, g, vl, ap: clamp_accel(idm_accel(v, g, vl, par), v, p.dt, par),
        p.s_l, p.v_l, p.leader_length, p.s_f[0], p.v_f[0], 0.0, p.dt)
    s_ref, _, _ = cf.simulate_pair(p, par)
    assert np.allclose(xs[:, 0], s_ref[0], atol=1e-9)


def test_registered_as_controller() -> None:
    from sumo_pf.evaluation import controllers
    from sumo_pf.models.controllers import ControlInput

    ctl = controllers.make("blackbox")
    ctl.prepare(None, [1, 2, 3], np.random.default_rng(0))
    n = 3
    obs = ControlInput(
        ids=np.arange(1, 4), v=np.array([10.0, 20.0, 0.0]), gap=np.array([15.0, np.inf, 2.0]),
        v_lead=np.array([9.0, np.nan, 0.0]), a=np.zeros(n), s=np.zeros(n), d=np.zeros(n),
        lane=np.zeros(n, dtype=np.int64), length=np.full(n, 4.5), dt=0.1, step=0)
    a = ctl.accelerations(obs)
    direct = bb.BlackBoxPolicy().accelerations(obs.v, obs.gap, obs.v_lead, obs.a, 0.1)
    assert a.shape == (n,) and np.array_equal(a, direct)


def _corrupt(src: Path, dst: Path, drop: str | None = None,
             replace: dict[str, np.ndarray] | None = None) -> Path:
    with np.load(src) as z:
        arrays = {k: z[k] for k in z.files if k != drop}
    arrays.update(replace or {})
    np.savez(dst, **arrays)
    return dst


@pytest.mark.parametrize("case", ["garbage", "empty-zip", "missing", "nan", "shape", "activation",
                                  "features", "absent"])
def test_bad_model_file_is_input_error(case: str, tmp_path: Path) -> None:
    src = bb.DEFAULT_MODEL
    bad = tmp_path / "bad.npz"
    if case == "garbage":
        bad.write_bytes(b"this is not a model\n")
    elif case == "empty-zip":
        zipfile.ZipFile(bad, "w").close()
    elif case == "missing":
        _corrupt(src, bad, drop="W1")
    elif case == "nan":
        with np.load(src) as z:
            w = z["W0"].copy()
        w[0, 0] = np.nan
        _corrupt(src, bad, replace={"W0": w})
    elif case == "shape":
        with np.load(src) as z:
            w = z["W1"][:-1]
        _corrupt(src, bad, replace={"W1": w})
    elif case == "activation":
        _corrupt(src, bad, replace={"activation": np.array("softsign")})
    elif case == "features":
        _corrupt(src, bad, replace={"feature_names": np.array(["v", "gap", "dv", "thw", "jerk"])})
    else:
        bad = tmp_path / "nope.npz"
    with pytest.raises(InputError) as info:
        bb.load_model(bad)
    assert str(bad) in info.value.one_line()
