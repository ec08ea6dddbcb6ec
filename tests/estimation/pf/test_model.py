"""The paper's dithering hits the top 20%; the default model's noise estimate and its
clipped-Gaussian moments (in the numpy oracle the kernel is tested against)."""
from __future__ import annotations

import numpy as np
import pytest

from sumo_pf.estimation.pf import model
from sumo_pf.estimation.pf.model import State
from sumo_pf.estimation.pf.paper_model import PaperModel
from tests.reference.pf_numpy import clipped_normal_moments, top_k_indices


def test_paper_dithering_moves_exactly_the_top_20_percent() -> None:
    m = PaperModel()
    n = 50
    theta = np.zeros((2, n, 2))
    theta[..., 0] = 20.0
    theta[..., 1] = 2.0
    st = State(theta=theta.copy())
    logw = np.random.default_rng(0).normal(size=(2, n))
    m.rejuvenate(st, np.array([0, 1]), logw, np.random.default_rng(1))
    moved = np.any(st.theta != theta, axis=2)
    top = top_k_indices(logw, 10)
    outside = np.ones((2, n), dtype=bool)
    np.put_along_axis(outside, top, False, axis=1)
    assert not moved[outside].any()  # nothing outside the top 20% moves
    assert moved.sum() > 10  # offsets of 0 in both sets leave 1/9 in place
    dv = st.theta[..., 0] - 20.0
    ds = st.theta[..., 1] - 2.0
    assert set(np.round(np.unique(dv), 6)) <= {-0.5, 0.0, 0.5}
    assert set(np.round(np.unique(ds), 6)) <= {-0.1, 0.0, 0.1}


def test_measurement_std_recovers_white_noise() -> None:
    rng = np.random.default_rng(5)
    t = np.arange(400) * 0.1
    x = 10 * t + 0.3 * np.sin(0.5 * t)
    s = x[None, :] + np.array([[0.1], [0.3]]) * rng.standard_normal((2, t.size))
    r = model.measurement_std(s, np.ones_like(s, dtype=bool))
    assert np.allclose(r, [0.1, 0.3], rtol=0.15)
    assert model.measurement_std(x[None, :], np.ones((1, t.size), bool))[0] == 0.03  # floor


@pytest.mark.slow  # a million draws per case
def test_clipped_normal_moments_match_sampling() -> None:
    """Mean and variance of clip(N(mu, s^2), lo, hi) equal a 4e6-draw sample's (within 5
    standard errors), from mass mostly inside to mass almost all on one clamp; the
    probabilities sum to 1; far outside the interval the variance is 0, not round-off."""
    rng = np.random.default_rng(7)
    mu = np.array([0.0, 0.8, 1.5, -8.0, -12.0, 3.0, 0.2])
    s = np.array([1.0, 2.0, 0.3, 2.0, 0.5, 3.0, 0.05])
    lo = np.array([-9.0, -9.0, -9.0, -9.0, -9.0, -2.0, 0.1])
    hi = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 0.5, 0.25])
    m, var, p_lo, p_in, p_hi = clipped_normal_moments(mu, s, lo, hi)
    assert np.allclose(p_lo + p_in + p_hi, 1.0, atol=1e-12)
    x = np.clip(mu + s * rng.standard_normal((4_000_000, mu.size)), lo, hi)
    se = x.std(axis=0) / 2000.0 + 1e-9  # + the 1e-9 chance mass the sample cannot see
    assert (np.abs(x.mean(axis=0) - m) < 5 * se).all(), (x.mean(axis=0), m)
    assert np.allclose(x.var(axis=0), var, rtol=0.01, atol=1e-6), (x.var(axis=0), var)
    far_m, far_v, *_ = clipped_normal_moments(np.array([1e6, -1e6]), 0.5,
                                              np.array([-9.0, -9.0]), np.array([1.0, 1.0]))
    assert np.array_equal(far_m, [1.0, -9.0]) and np.array_equal(far_v, [0.0, 0.0])
