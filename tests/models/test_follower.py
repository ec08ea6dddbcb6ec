"""models/follower.py and data/pairs.py on real I-80 pairs: reading, simulation (the kernel
against the numpy oracle), errors, halves, the table."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sumo_pf.data.pairs import Pair, load_pairs, pair_files
from sumo_pf.data.readers.cfpairs import FT
from sumo_pf.errors import InputError
from sumo_pf.models import follower as cf
from sumo_pf.models import idm
from tests.reference.follower_numpy import numpy_path


@pytest.fixture(scope="module")
def pairs(shared_data: Path) -> list[Pair]:
    root = shared_data / "cf_pairs" / "i80_teryzh"
    return load_pairs(pair_files(root)[:4])


def test_pairs_are_metric_and_gap_is_the_recorded_spacing(shared_data, pairs):
    root = shared_data / "cf_pairs" / "i80_teryzh"
    raw = pd.read_csv(pair_files(root)[0])
    p = pairs[0]
    assert p.dt == pytest.approx(0.1) and p.n == len(raw)
    assert np.allclose(p.gap, raw["spacing"].to_numpy() * FT, atol=1e-9)
    assert 0 < p.v_f.mean() < 40  # m/s, not ft/s


def test_vectorised_simulation_equals_one_by_one(pairs):
    p = pairs[0]
    params = idm.IDMParams(v_des=np.array([20.0, 30.0, 35.0]), tau=np.array([0.8, 1.2, 1.6]),
                           d_min=2.0, a_max=np.array([0.8, 1.5, 2.5]), b_pref=2.0)
    s, v, a = cf.simulate_pair(p, params)
    assert s.shape == v.shape == a.shape == (3, p.n)
    for k in range(3):
        one = idm.IDMParams(**{n: (np.asarray(x).reshape(-1)[k] if np.size(x) > 1 else x)
                               for n, x in params.to_dict().items()})
        s1, v1, _ = cf.simulate_pair(p, one)
        assert np.array_equal(s1[0], s[k]) and np.array_equal(v1[0], v[k])
    # kinematics: the positions are the ballistic integral of the realised accelerations
    assert np.allclose(np.diff(s[1]), v[1, :-1] * p.dt + 0.5 * a[1, :-1] * p.dt ** 2)


def test_noise_is_reproducible_and_needs_an_rng(pairs):
    p = pairs[1]
    a1 = cf.simulate_pair(p, idm.PRESETS["default"], noise=0.5, rng=np.random.default_rng(3))
    a2 = cf.simulate_pair(p, idm.PRESETS["default"], noise=0.5, rng=np.random.default_rng(3))
    a0 = cf.simulate_pair(p, idm.PRESETS["default"])
    assert np.array_equal(a1[0], a2[0]) and not np.array_equal(a1[0], a0[0])
    with pytest.raises(ValueError):
        cf.simulate_pair(p, idm.PRESETS["default"], noise=0.5)


def test_spacing_error_and_halves(pairs):
    p = pairs[2]
    first, second = cf.split_halves(p)
    assert first.n + second.n == p.n and second.s_f[0] == p.s_f[first.n]
    rmse, rel = cf.spacing_error(p.gap + 2.0, p.gap)
    assert rmse == pytest.approx(2.0) and rel == pytest.approx(2.0 / p.gap.mean())


def test_calibration_table_ranks_estimators(pairs):
    est = {"default": lambda h: idm.PRESETS["default"], "nlfit": lambda h: idm.PRESETS["nlfit"]}
    long = cf.calibration_table(pairs, est, per_driver=True)
    assert len(long) == 2 * len(pairs) and (long["rmse_m"] > 0).all()
    table = cf.calibration_table(pairs, est)
    assert list(table["estimator"]) == ["default", "nlfit"]
    assert table["rmse_median_m"].to_numpy() == pytest.approx(
        long.groupby("estimator", sort=False)["rmse_m"].median().to_numpy())


def test_bad_pair_file_is_an_input_error(tmp_path):
    f = tmp_path / "bad.csv"
    f.write_text("t,x_follower,v_follower,a_follower,x_leader,v_leader,a_leader,leader_length,spacing,dv\n"
                 "0.0,1,2,0,30,2,0,14,15,0\n0.1,1.2,2,0,30.2,2,0,14,15,0\n"
                 "0.2,1.4,x,0,30.4,2,0,14,15,0\n0.3,1.6,2,0,30.6,2,0,14,15,0\n")
    with pytest.raises(InputError) as e:
        load_pairs(f)
    assert e.value.row == 4 and e.value.column == "v_follower" and e.value.file == str(f)
    with pytest.raises(InputError):
        load_pairs(tmp_path / "absent")


def _both_paths(*args, **kw):
    """simulate_follower through the numpy oracle, then through the kernel."""
    def run():
        rng = np.random.default_rng(11) if "noise" in kw else None
        return cf.simulate_follower(*args, **kw, **({"rng": rng} if rng else {}))

    with numpy_path():
        ref = run()
    return ref, run()


def test_numba_kernel_equals_numpy_path_on_real_leaders(pairs):
    """The fused kernel reproduces idm_accel + clamp_accel + step (1e-12) over a random
    grid of parameter sets: congested and free-flowing drivers, v_des below the start
    speed (SUMO's capped branch), noise drawn from the same rng stream."""
    rng = np.random.default_rng(1)
    K = 64
    P = idm.IDMParams(v_des=rng.uniform(1.0, 45.0, K), tau=rng.uniform(0.1, 4.0, K),
                      d_min=rng.uniform(0.1, 10.0, K), a_max=rng.uniform(0.1, 6.0, K),
                      b_pref=rng.uniform(0.1, 8.0, K))
    for p in pairs:
        assert (P.v_des < p.v_f[0]).any()  # the capped branch is exercised
        for kw in ({}, {"noise": rng.uniform(0.0, 1.0, K)}):
            ref, got = _both_paths(p.s_l, p.v_l, p.leader_length, p.s_f[0], p.v_f[0], P, p.dt, **kw)
            for a, b in zip(ref, got):
                assert a.shape == b.shape == (K, p.n)
                np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
        # (K, T) leaders (one per follower) take the same path as one shared leader
        ref, got = _both_paths(np.tile(p.s_l, (K, 1)), np.tile(p.v_l, (K, 1)), p.leader_length,
                               p.s_f[0], p.v_f[0], P, p.dt)
        np.testing.assert_allclose(got[0], ref[0], rtol=0, atol=1e-12)


def test_numba_kernel_equals_numpy_on_free_road_and_hard_stop(pairs):
    T, dt = 300, 0.1
    P = idm.IDMParams(v_des=np.array([10.0, 25.0, 33.0]), tau=1.2, d_min=2.0, a_max=1.5,
                      b_pref=np.array([0.5, 2.0, 4.0]))
    # free road (no leader = infinite gap), from above and below v_des
    ref, got = _both_paths(np.full(T, np.inf), np.zeros(T), 0.0, 0.0, 20.0, P, dt)
    for a, b in zip(ref, got):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
    assert got[1][0, -1] == pytest.approx(10.0, abs=1e-6)  # settled at v_des
    # a standing obstacle 30 m ahead of a 20 m/s follower: the emergency clamp binds
    ref, got = _both_paths(np.full(T, 30.0), np.zeros(T), 0.0, 0.0, 20.0, P, dt)
    for a, b in zip(ref, got):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
    assert got[2].min() == pytest.approx(-idm.EMERGENCY_DECEL) and (got[1] >= 0).all()
