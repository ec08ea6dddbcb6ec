"""The final resample-move's kinds (filter.final_sweeps): the independence sweeps of
kernels/final.py target the same posterior as the random-walk ones, keep a flat one flat
(the Hastings ratio is right), and every kind gives the same bits for the same seed."""
from __future__ import annotations

import numpy as np
import pytest

from sumo_pf.errors import InputError
from sumo_pf.estimation import config as config_mod
from sumo_pf.estimation.config import chosen_params_config, default_config
from sumo_pf.estimation.pf import filter as pf_filter
from sumo_pf.estimation.pf.estimate import estimate_observations, make_model
from sumo_pf.estimation.pf.observations import from_arrays

DT = 0.1


def _obs(V: int, T: int, seed: int = 0, noise: float = 0.1):
    """Followers at a ~1.5 s headway behind leaders with a speed wave (tools/perf_filter.py's
    workload, smaller)."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) * DT
    lv = 15.0 + 3.0 * np.sin(0.3 * t + rng.uniform(0, 2 * np.pi, (V, 1)))
    ls = 40.0 + np.cumsum(lv, axis=1) * DT
    v = np.roll(lv, 15, axis=1)
    s = ls - 5.0 - 2.0 - 1.5 * v + noise * rng.standard_normal((V, T))
    return from_arrays(s, v, DT, lead_s=ls, lead_v=lv, lead_length=5.0)


def _moments(mdl, obs, n: int, kind: str, moves: int, seed: int = 0):
    res = pf_filter.run(mdl, obs, n, np.random.default_rng(seed), scheme="systematic",
                        ess_threshold=0.5, final_moves=moves, final_move=kind)
    m, v = pf_filter.weighted_moments(res.state.theta, res.weights.W)
    return m, np.sqrt(v)


def test_the_kinds_are_declared_once() -> None:
    assert config_mod.FINAL_MOVES == pf_filter.FINAL_MOVES


@pytest.mark.parametrize("kind", ["independent", "mixed", "delayed"])
def test_a_flat_posterior_stays_flat(kind) -> None:
    """Two steps of 5 m position noise say almost nothing: the posterior is the uniform
    prior, logistic in the logit space the Gaussian mixture is fitted in. An independence
    sampler without the q(z)/q(z') term would pull the particles towards the fit (its
    target would be prior x q: ~0.7 of the prior's std); with it they stay uniform."""
    obs = _obs(8, 3)
    mdl = make_model(chosen_params_config(None, meas_std=5.0))
    m, s = _moments(mdl, obs, 1500, kind, 12, seed=3)
    lo, hi = mdl.prior_box(obs)
    rel_m = (m - lo) / (hi - lo)
    rel_s = s / ((hi - lo) / np.sqrt(12.0))
    assert np.abs(rel_m.mean(axis=0) - 0.5).max() < 0.03, rel_m.mean(axis=0)
    assert np.abs(rel_s.mean(axis=0) - 1.0).max() < 0.05, rel_s.mean(axis=0)


def test_independent_sweeps_agree_with_a_long_random_walk() -> None:
    """On informative windows (3 s; tau, d_min, sigma) four independence sweeps give the
    posterior moments of a long random-walk run (40 sweeps, the reference: two of its
    seeds agree to ~0.1 posterior std) within Monte Carlo error: median over 6 drivers of
    |mean - reference| < 0.3 posterior std, stds within 15 %. Three random-walk sweeps
    (the old default) are not there yet (0.6-1.6 std off), so the test can tell."""
    obs = _obs(6, 31, seed=4)
    mdl = make_model(chosen_params_config(("tau", "d_min", "sigma")))
    ref_m, ref_s = _moments(mdl, obs, 400, "rw", 40, seed=1)

    def off(kind: str, moves: int) -> tuple[np.ndarray, np.ndarray]:
        m, s = _moments(mdl, obs, 400, kind, moves, seed=2)
        return np.median(np.abs(m - ref_m) / ref_s, axis=0), np.median(s / ref_s, axis=0)

    err, ratio = off("independent", 4)
    assert (err < 0.3).all() and (np.abs(ratio - 1.0) < 0.15).all(), (err, ratio)
    err_rw, _ = off("rw", 3)
    assert err_rw.max() > 0.5, err_rw


@pytest.mark.parametrize("kind", ["rw", "independent", "mixed", "delayed"])
def test_same_seed_same_bits(kind) -> None:
    obs = _obs(5, 21, seed=7)
    cfg = default_config(n_particles=120, final_move=kind, final_moves=3)
    a = estimate_observations(obs, cfg, seed=11)
    b = estimate_observations(obs, cfg, seed=11)
    assert a.drivers.equals(b.drivers)
    assert np.array_equal(a.theta, b.theta) and np.array_equal(a.weights, b.weights)
    c = estimate_observations(obs, cfg, seed=12)
    assert not np.array_equal(a.theta, c.theta)


def test_a_bad_kind_is_an_input_error_and_paper_mode_refuses_it() -> None:
    with pytest.raises(InputError, match="final_move"):
        default_config(final_move="gibbs")
    with pytest.raises(InputError, match="final_move"):
        make_model(default_config("paper", final_move="independent"))
