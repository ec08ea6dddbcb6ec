"""The latent clamp indicator (``likelihood="auto"``): each particle's own clamp assumption
in the EKF, an exact Metropolis move of the discrete indicator (its posterior against a
grid), P(clamped) in the drivers table, and the ``final_moves="auto"`` rule."""
from __future__ import annotations

import numpy as np
import pytest

from sumo_pf.errors import InputError
from sumo_pf.estimation import config as config_mod
from sumo_pf.estimation.config import chosen_params_config, default_config
from sumo_pf.estimation.pf import filter as pf_filter
from sumo_pf.estimation.pf import model as pf_model
from sumo_pf.estimation.pf.estimate import estimate_observations, make_model
from sumo_pf.estimation.pf.kernels.ekf import PK_ROWS, ekf_params
from sumo_pf.estimation.pf.observations import from_arrays
from sumo_pf.models import idm

DT = 0.1
FIXED = {"v_des": 30.0, "tau": 1.0, "d_min": 2.0, "b_pref": 2.0, "sigma": 0.4}


def _free_driver(T: int, a_max: float, sigma: float, clamped: bool, seed: int, noise: float = 0.05):
    """One driver accelerating on a free road from 15 m/s (v_des 30): a_max binds often,
    so whether the noisy acceleration is clipped there is visible in the data."""
    rng = np.random.default_rng(seed)
    p = idm.IDMParams(v_des=30.0, tau=1.0, d_min=2.0, a_max=a_max, b_pref=2.0)
    s, v = np.zeros((1, T)), np.zeros((1, T))
    v[:, 0] = 15.0
    for k in range(T - 1):
        a = idm.idm_accel(v[:, k], np.full(1, 1e6), v[:, k], p) + sigma * rng.standard_normal(1)
        if clamped:
            a = idm.clamp_accel(a, v[:, k], DT, p)
        s[:, k + 1], v[:, k + 1] = idm.step(s[:, k], v[:, k], a, DT)
    so = s + noise * rng.standard_normal(s.shape)
    vo = np.diff(so, axis=1, prepend=so[:, :1]) / DT
    vo[:, 0] = v[:, 0]
    return from_arrays(so, np.maximum(vo, 0.0), DT)


def _model(likelihood: str = "auto"):
    return make_model(chosen_params_config(("a_max",), likelihood=likelihood, meas_std=0.05,
                                           fixed_values=FIXED))


def test_declared_once_and_refused_where_meaningless() -> None:
    assert config_mod.LIKELIHOODS == pf_model.LIKELIHOODS
    with pytest.raises(InputError, match="likelihood"):
        default_config(likelihood="censored")
    with pytest.raises(ValueError, match="clamp"):
        pf_model.KalmanIDMModel(params=("a_max", "clamp"), likelihood="clamped")
    mdl = _model()
    assert mdl.params == ("a_max", pf_model.CLAMP)  # always carried, last


def test_each_particle_uses_its_own_clamp() -> None:
    """ekf_params takes row 8 from the particle's indicator; a whole-window score of a
    particle with u above the threshold equals the clamped model's, below it the plain
    model's, bit for bit."""
    mdl = _model()
    th = np.array([[1.0, 0.2], [1.0, 0.9], [0.7, 0.51], [0.7, 0.49]])
    pk = np.empty((PK_ROWS, 4))
    ekf_params(th, mdl._cols, mdl._fixed_arr, pk)
    assert pk[8].tolist() == [0.0, 1.0, 1.0, 0.0]
    obs = _free_driver(40, 1.0, 0.4, True, seed=1)
    st = mdl.init_state(th[None], obs)
    ll, _ = mdl.score(th[None], st.const, obs, np.array([0]), obs.n_frames - 2)
    for lik, js in (("clamped", [1, 2]), ("plain", [0, 3])):
        other = _model(lik)
        ref, _ = other.score(th[None, :, :1], st.const, obs, np.array([0]), obs.n_frames - 2)
        assert np.array_equal(ll[0, js], ref[0, js]), lik
    assert not np.array_equal(ll[0, [0, 1]], ll[0, [3, 2]])  # the clamp matters here


@pytest.mark.parametrize("kind", ["rw", "independent"])
def test_indicator_move_is_exact(kind) -> None:
    """Long Metropolis chains (one per particle, from the prior) of (a_max, u) give the
    posterior P(clamped) and a_max's moments of a 2,000-point grid over a_max for each
    value of the indicator (the same likelihood, :meth:`KalmanIDMModel.score`). Here the
    grid says P(clamped) ~ 0.61: a move that broke detailed balance for the flip, or an
    indicator the likelihood ignored (0.5), would be off by far more than the tolerance
    (Monte Carlo std ~0.013 at 1,500 chains)."""
    obs = _free_driver(40, 1.0, 0.4, True, seed=1)
    mdl = _model()
    lo, hi = mdl.prior_box(obs)
    G = 2000
    a = np.linspace(lo[0, 0], hi[0, 0], G + 1)
    a = 0.5 * (a[1:] + a[:-1])
    st = mdl.init_state(np.zeros((1, G, 2)), obs)
    ll = np.stack([mdl.score(np.stack([a, np.full(G, u)], -1)[None], st.const, obs,
                             np.array([0]), obs.n_frames - 2)[0][0] for u in (0.25, 0.75)])
    w = np.exp(ll - ll.max())
    p_grid = w[1].sum() / w.sum()
    m_grid = (w * a).sum() / w.sum()
    s_grid = np.sqrt((w * (a - m_grid) ** 2).sum() / w.sum())
    assert 0.55 < p_grid < 0.67  # informative, but not decided: the flip must mix
    rng = np.random.default_rng(5)
    n = 1500
    state = mdl.initial(obs, n, rng)
    rows = np.array([0])
    cum = np.zeros((1, n))
    cum[rows] = pf_filter.rescore(mdl, state, obs, rows, obs.n_frames - 2, rng)
    pf_filter.mh_move(mdl, state, cum, obs, rows, obs.n_frames - 2, rng, n_moves=150, kind=kind)
    p = float((state.theta[0, :, 1] > pf_model.CLAMP_THRESHOLD).mean())
    assert abs(p - p_grid) < 0.045, (p, p_grid)
    assert abs(state.theta[0, :, 0].mean() - m_grid) < 0.15 * s_grid
    assert abs(state.theta[0, :, 0].std() / s_grid - 1.0) < 0.1


def test_drivers_table_reports_p_clamped_and_same_seed_same_bits() -> None:
    """clamp_mean = the weighted share of particles whose indicator is on; its interval is
    0/1; the other columns are there as ever; same seed, same bytes."""
    obs = _free_driver(60, 1.0, 0.3, True, seed=2)
    cfg = chosen_params_config(None, likelihood="auto", n_particles=200)
    a = estimate_observations(obs, cfg, seed=3)
    b = estimate_observations(obs, cfg, seed=3)
    assert a.drivers.equals(b.drivers) and np.array_equal(a.theta, b.theta)
    k = a.param_names.index(pf_model.CLAMP)
    on = (a.theta[:, :, k] > pf_model.CLAMP_THRESHOLD).astype(float)
    assert a.drivers["clamp_mean"].to_numpy() == pytest.approx((a.weights * on).sum(axis=1))
    assert set(a.drivers[["clamp_q05", "clamp_q95"]].to_numpy().ravel()) <= {0.0, 1.0}
    assert {"a_max_mean", "sigma_q95"} <= set(a.drivers.columns)


def test_final_moves_auto_rule() -> None:
    """3 sweeps for the recommended four (their bits stay), 10 for all six; rho and the
    clamp indicator are not counted; an int is taken as it is."""
    assert default_config().final_moves == "auto"
    assert default_config().n_final_moves == 3
    assert default_config(noise="ar1").n_final_moves == 3
    assert chosen_params_config(None).n_final_moves == 10
    assert chosen_params_config(None, likelihood="auto").n_final_moves == 10
    assert chosen_params_config(("tau", "sigma")).n_final_moves == 3
    assert chosen_params_config(None, final_moves=4).n_final_moves == 4
    for bad in (-1, "many", 2.5, True):
        with pytest.raises(InputError, match="final_moves"):
            default_config(final_moves=bad)
