"""The paper model's whole-window kernel (PaperModel.run_window) is filter.run's step loop
in one call: the same particles, weights, evidence and resampling counts, bit for bit, and
the same generator state after, in every branch the kernel takes."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sumo_pf.estimation.pf import filter as pf_filter
from sumo_pf.estimation.pf.observations import from_arrays
from sumo_pf.estimation.pf.paper_model import PaperModel


def _scene(V: int, T: int, seed: int, holes: bool):
    rng = np.random.default_rng(seed)
    dt = 0.1
    t = np.arange(T) * dt
    lv = 12.0 + 3.0 * np.sin(0.4 * t + rng.uniform(0, 6, (V, 1)))
    ls = 30.0 + np.cumsum(lv, axis=1) * dt
    v = np.roll(lv, 10, axis=1) + 0.3 * rng.standard_normal((V, T))
    s = ls - 6.0 - 1.2 * v + 0.1 * rng.standard_normal((V, T))
    if holes:  # absent frames, a vehicle without a leader part of the time, one never present
        s[rng.random((V, T)) < 0.1] = np.nan
        ls[0, T // 2:] = np.nan
        s[-1] = np.nan
    v[np.isnan(s)] = np.nan
    return from_arrays(s, v, dt, lead_s=ls, lead_v=lv, lead_length=4.5)


def _pair(model: PaperModel, obs, seed: int, **kw):
    step_only = dataclasses.replace(model)
    step_only.run_window = None  # filter.run falls back to its Python step loop
    out = []
    for m in (model, step_only):
        rng = np.random.default_rng(seed)
        res = pf_filter.run(m, obs, 200, rng, scheme="multinomial", **kw)
        out.append((res, rng.random()))
    return out


@pytest.mark.parametrize("holes", [False, True])
@pytest.mark.parametrize("every_step", [True, False])
@pytest.mark.parametrize("free_road", ["idm", "linear"])
def test_window_kernel_equals_the_step_loop(holes: bool, every_step: bool, free_road: str) -> None:
    obs = _scene(7, 40, seed=3, holes=holes)
    (a, ra), (b, rb) = _pair(PaperModel(free_road=free_road), obs, seed=11,
                             resample_every_step=every_step)
    assert np.array_equal(a.state.theta, b.state.theta)
    assert np.array_equal(a.weights.logw, b.weights.logw)
    assert np.array_equal(a.weights.W, b.weights.W) and np.array_equal(a.weights.ess, b.weights.ess)
    assert np.array_equal(a.log_evidence, b.log_evidence)
    assert np.array_equal(a.n_resampled, b.n_resampled) and a.n_resampled.sum() > 0
    assert ra == rb  # the generator advanced by the same draws


def test_window_kernel_in_blocks_and_when_it_does_not_apply() -> None:
    obs = _scene(70, 12, seed=5, holes=True)  # more vehicles than one block (64)
    (a, ra), (b, rb) = _pair(PaperModel(), obs, seed=2, resample_every_step=True)
    assert np.array_equal(a.state.theta, b.state.theta) and ra == rb
    # systematic resampling or a kept history take the step loop: still a valid result
    res = pf_filter.run(PaperModel(), obs, 50, np.random.default_rng(0), keep_history=True)
    assert res.hist_mean is not None and np.isfinite(res.hist_mean[-1, :-1]).all()
