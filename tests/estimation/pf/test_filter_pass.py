"""The default model's fused filter pass (KalmanIDMModel.run_window) is filter.run's step
loop in one call, bit for bit; the final sweeps' early stop (ekf.window_row's bound) and
the rescore's shared copies change no number."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sumo_pf.estimation.config import default_config
from sumo_pf.estimation.pf import filter as pf_filter
from sumo_pf.estimation.pf.kernels import ekf
from sumo_pf.estimation.pf.model import KalmanIDMModel
from sumo_pf.estimation.pf.observations import from_arrays


def _scene(V: int, T: int, seed: int, holes: bool):
    rng = np.random.default_rng(seed)
    dt = 0.1
    t = np.arange(T) * dt
    lv = 12.0 + 3.0 * np.sin(0.4 * t + rng.uniform(0, 6, (V, 1)))
    lv[1] = np.maximum(0.0, 2.0 - 2.0 * t)  # a leader that stops: the lower clamp binds
    ls = 30.0 + np.cumsum(lv, axis=1) * dt
    v = np.roll(lv, 10, axis=1) + 0.3 * rng.standard_normal((V, T))
    v[1] = np.maximum(0.0, lv[1] + 0.05 * rng.standard_normal(T))
    s = ls - 6.0 - 1.2 * np.abs(v) + 0.1 * rng.standard_normal((V, T))
    if holes:  # absent frames, a free vehicle part of the time, one never present
        s[rng.random((V, T)) < 0.1] = np.nan
        ls[0, T // 2:] = np.nan
        s[-1] = np.nan
    v[np.isnan(s)] = np.nan
    return from_arrays(s, v, dt, lead_s=ls, lead_v=lv, lead_length=4.5)


def _shipped(**kw) -> KalmanIDMModel:
    cfg = default_config()
    return KalmanIDMModel(params=cfg.params, v_des_prior=cfg.v_des_prior,
                          fixed_values=dict(cfg.fixed_values), **kw)


def _pair(model: KalmanIDMModel, obs, seed: int, **kw):
    step_only = dataclasses.replace(model)
    step_only.run_window = None  # filter.run falls back to its Python step loop
    out = []
    for m in (model, step_only):
        rng = np.random.default_rng(seed)
        res = pf_filter.run(m, obs, 120, rng, **kw)
        out.append((res, rng.random()))
    return out


@pytest.mark.parametrize("holes", [False, True])
@pytest.mark.parametrize("every_step", [True, False])
@pytest.mark.parametrize("likelihood", ["clamped", "plain"])
def test_fused_pass_equals_the_step_loop(holes: bool, every_step: bool, likelihood: str) -> None:
    obs = _scene(7, 40, seed=3, holes=holes)
    (a, ra), (b, rb) = _pair(_shipped(likelihood=likelihood), obs, seed=11,
                             resample_every_step=every_step, final_moves=1)
    assert np.array_equal(a.state.theta, b.state.theta)
    for k in a.state.extra:
        assert np.array_equal(a.state.extra[k], b.state.extra[k], equal_nan=True), k
    assert np.array_equal(a.weights.logw, b.weights.logw)
    assert np.array_equal(a.log_evidence, b.log_evidence)
    assert np.array_equal(a.n_resampled, b.n_resampled) and a.n_resampled.sum() > 0
    assert ra == rb  # the generator advanced by the same draws


def test_fused_pass_in_blocks_all_parameters_and_where_it_does_not_apply() -> None:
    obs = _scene(70, 12, seed=5, holes=True)  # more vehicles than one block (64)
    (a, ra), (b, rb) = _pair(KalmanIDMModel(), obs, seed=2)
    assert np.array_equal(a.state.theta, b.state.theta) and ra == rb
    assert np.array_equal(a.weights.W, b.weights.W) and np.array_equal(a.weights.ess, b.weights.ess)
    # the AR(1) noise has no fused pass: the step loop, a valid result
    assert _shipped(noise="ar1").window_scheme is None
    res = pf_filter.run(_shipped(noise="ar1"), obs, 40, np.random.default_rng(0))
    assert np.isfinite(res.state.theta).all()


def _proposals(seed: int):
    """A vehicle's particles after the filter, their exact window scores, and random-walk
    proposals with Metropolis thresholds log u + current - prior ratio (prior ratio 0)."""
    obs = _scene(4, 60, seed=seed, holes=True)
    mdl = _shipped()
    st = pf_filter.run(mdl, obs, 200, np.random.default_rng(seed)).state
    rng = np.random.default_rng(seed + 100)
    i = int(np.argmax(obs.step_valid.sum(axis=1)))  # the longest-observed vehicle
    rows = np.array([i])
    const = {k: v[rows] for k, v in st.const.items()}
    cur, _ = mdl.score(st.theta[rows], const, obs, rows, obs.n_frames - 2)
    z = mdl.to_z(st.theta[rows], const)
    prop = mdl.from_z(z + 3.0 * z.std(axis=1, keepdims=True) * rng.standard_normal(z.shape), const)
    thresh = np.log(rng.random(200)) + cur[0]
    return mdl, obs, st, i, prop, thresh


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bounded_window_drops_only_what_it_rejects(seed: int) -> None:
    mdl, obs, st, i, prop, thresh = _proposals(seed)
    N = prop.shape[1]
    pk = np.empty((ekf.PK_ROWS, N), dtype=ekf.KF)
    ekf.ekf_params(np.ascontiguousarray(prop[0]), mdl._cols, mdl._fixed_arr, pk)
    args = (pk, i, float(st.const["r2"][i, 0]), float(st.const["pvv0"][i, 0]), obs.s, obs.v,
            obs.present, obs.step_valid, obs.free, obs.lead_back, obs.lead_v, obs.dt, obs.n_frames - 2)
    full = [np.empty(N) for _ in range(6)]
    ekf.window_row(*args, *full, np.empty(N), np.empty((ekf.EKF_BUF, N), dtype=ekf.KF))
    part = [np.empty(N) for _ in range(6)]
    ekf.window_row(*args, *part, np.empty(N), np.empty((ekf.EKF_BUF, N), dtype=ekf.KF), thresh)
    dropped = np.isneginf(part[0])
    assert 0 < dropped.sum() < N  # the bound stops some proposals, not all
    assert (full[0][dropped] < thresh[dropped]).all()  # each of them was rejected anyway
    for x, y in zip(full, part):  # the others: the same numbers
        assert np.array_equal(x[~dropped], y[~dropped])
    assert (full[0] > thresh).any()  # and some would be accepted


def test_rescore_of_copies_is_the_rescore_of_each() -> None:
    obs = _scene(3, 30, seed=4, holes=True)
    mdl = _shipped()
    st = mdl.initial(obs, 40, np.random.default_rng(0))
    rows = np.arange(3)
    const = st.const
    idx = np.sort(np.random.default_rng(1).integers(0, 40, (3, 40)), axis=1)  # resampled copies
    theta = np.take_along_axis(st.theta, idx[:, :, None], axis=1)
    ll, extra = mdl.score(theta, const, obs, rows, obs.n_frames - 2)
    one, one_x = mdl.score(st.theta, const, obs, rows, obs.n_frames - 2)  # no copies
    assert np.array_equal(ll, np.take_along_axis(one, idx, axis=1))
    for k in extra:
        assert np.array_equal(extra[k], np.take_along_axis(one_x[k], idx, axis=1))
