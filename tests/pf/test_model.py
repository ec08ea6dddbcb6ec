"""The filter's IDM kernel equals sumo_pf.idm; the paper's dithering hits the top 20%."""
from __future__ import annotations

import numpy as np

from sumo_pf import idm
from sumo_pf.pf import model
from sumo_pf.pf.model import PaperModel, State, idm_accel_grad


def _scene(rng: np.random.Generator, n: int = 2000):
    v = rng.uniform(0, 35, n)
    gap = rng.uniform(0.5, 120, n)
    gap[::7] = np.inf  # free road
    vl = rng.uniform(0, 35, n)
    p = dict(v_des=rng.uniform(5, 45, n), tau=rng.uniform(0.3, 3, n), d_min=rng.uniform(0.5, 6, n),
             a_max=rng.uniform(0.3, 4, n), b_pref=rng.uniform(0.5, 5, n))
    return v, gap, vl, p


def test_kernel_equals_idm_module() -> None:
    v, gap, vl, p = _scene(np.random.default_rng(3))
    ref = idm.idm_accel(v, gap, vl, idm.IDMParams(**p))
    got, _, _ = idm_accel_grad(v, gap, vl, ~np.isfinite(gap), **p)
    assert np.allclose(got, ref, rtol=1e-12, atol=1e-9)


def test_kernel_gradient_matches_finite_differences() -> None:
    v, gap, vl, p = _scene(np.random.default_rng(4))
    free = ~np.isfinite(gap)
    _, dadv, dadg = idm_accel_grad(v, gap, vl, free, **p, grad=True)
    h = 1e-6
    fd_v = (idm_accel_grad(v + h, gap, vl, free, **p)[0] - idm_accel_grad(v - h, gap, vl, free, **p)[0]) / (2 * h)
    fd_g = (idm_accel_grad(v, gap + h, vl, free, **p)[0] - idm_accel_grad(v, gap - h, vl, free, **p)[0]) / (2 * h)
    fd_g[free] = 0.0
    # away from the kink of max(0, .) in s*
    assert np.allclose(dadv, fd_v, rtol=1e-4, atol=1e-4)
    assert np.allclose(dadg, fd_g, rtol=1e-4, atol=1e-6)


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
    top = model.top_k_indices(logw, 10)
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
