"""The calibration check's generators, scoring, and the check itself on a seed never used
for tuning (777; tuning used 100-104 on development leaders, the reported table 1000-1004).
"""
from __future__ import annotations

import glob
import math
from pathlib import Path

import numpy as np
import pytest

from sumo_pf.data.pairs import load_pairs
from sumo_pf.estimation.config import chosen_params_config, default_config
from sumo_pf.estimation.pf.estimate import estimate_observations
from sumo_pf.evaluation import calibration_check as cc

DT = 0.1
TEST_SEED = 777  # never used for tuning (nor is 778, the independence sweeps' test)


def _leader(T: int = 30, v: float = 12.0, gap0: float = 20.0) -> cc.LeaderWindow:
    s = 100.0 + v * DT * np.arange(T)
    return cc.LeaderWindow(name="const", s=s, v=np.full(T, v), length=5.0,
                           s0=float(s[0] - 5.0 - gap0), v0=10.0)


def _truth(**kw: float) -> dict[str, np.ndarray]:
    base = {"v_des": 30.0, "tau": 1.0, "d_min": 2.0, "a_max": 1.0, "b_pref": 1.5, "sigma": 0.0}
    base.update(kw)
    return {k: np.array([v]) for k, v in base.items()}


def test_euler_step_by_hand() -> None:
    """One Euler step at sigma 0, computed from the IDM's formula by hand."""
    L = _leader()
    x = cc.simulate_euler([L], _truth(), DT, np.zeros((1, 29)))
    v0, gap, vl = 10.0, 20.0, 12.0
    s_star = 2.0 + v0 * 1.0 + v0 * (v0 - vl) / (2.0 * math.sqrt(1.0 * 1.5))
    a = 1.0 * (1.0 - (v0 / 30.0) ** 4 - (s_star / gap) ** 2)
    v1 = v0 + a * DT
    assert x[0, 1] == pytest.approx(L.s0 + v1 * DT, abs=1e-12)  # Euler: x' = x + v' dt
    # ballistic: x' = x + (v + v') dt / 2, same acceleration (no clamp binds here)
    xb = cc.simulate_ballistic([L], _truth(), DT, np.zeros((1, 29)))
    assert xb[0, 1] == pytest.approx(L.s0 + 0.5 * (v0 + v1) * DT, abs=1e-12)


def test_noise_is_clamped_only_by_the_ballistic_generator() -> None:
    """A large positive noise: the ballistic generator caps the acceleration at a_max, the
    Euler one does not; neither reverses on a large negative one."""
    L = _leader(T=3, gap0=200.0)
    z = np.array([[3.0, -40.0]])
    tr = _truth(sigma=1.0)
    xe = cc.simulate_euler([L], tr, DT, z)
    xb = cc.simulate_ballistic([L], tr, DT, z)
    ve1, vb1 = (xe[0, 1] - xe[0, 0]) / DT, 2 * (xb[0, 1] - xb[0, 0]) / DT - 10.0
    assert ve1 > 10.0 + 1.0 * DT * 1.5  # a ~ 1 + 3 > a_max
    assert vb1 == pytest.approx(10.0 + 1.0 * DT, abs=1e-9)  # clamped at a_max = 1
    assert xe[0, 2] >= xe[0, 1] and xb[0, 2] >= xb[0, 1]  # no reversing


def test_same_seed_same_drivers_and_generators_share_the_noise() -> None:
    L = [_leader(T=20)] * 4
    a = cc.draw_drivers("prior", L, np.random.default_rng(1))
    b = cc.draw_drivers("prior", L, np.random.default_rng(1))
    assert all(np.array_equal(a[k], b[k]) for k in a)
    xa = cc.simulate("euler", L, a, DT, np.random.default_rng(5))
    xb = cc.simulate("euler", L, a, DT, np.random.default_rng(5))
    assert np.array_equal(xa, xb)
    r = cc.draw_drivers("realistic", L, np.random.default_rng(2))
    assert (r["a_max"] >= 0.6).all() and (r["a_max"] <= 2.5).all()
    assert (r["v_des"] >= L[0].v.max() + 1.0).all()


def test_wilson_and_rank_statistic() -> None:
    lo, hi = cc.wilson(9, 10)
    assert (round(lo, 4), round(hi, 4)) == (0.5958, 0.9821)  # the textbook example
    rng = np.random.default_rng(0)
    assert cc.rank_chi2(rng.integers(0, 100, 2000))[1] > 0.001
    assert cc.rank_chi2(np.r_[np.zeros(300, int), rng.integers(0, 100, 700)])[1] < 1e-6
    assert cc.clearly_off(np.r_[np.ones(60), np.zeros(40)].astype(bool))
    assert not cc.clearly_off(np.r_[np.ones(90), np.zeros(10)].astype(bool))


def test_sumo_generator_without_noise_is_the_ballistic_idm(sumo, tmp_path) -> None:
    """SUMO's own IDM behind a replayed leader, sigma 0: the ballistic generator's
    trajectory (SUMO's IDM = models.idm to round-off under the project's options)."""
    L = [_leader(T=40, v=12.0, gap0=g) for g in (8.0, 20.0, 60.0)]
    tr = {k: np.repeat(v, 3) for k, v in _truth().items()}
    z = np.zeros((3, 39))
    xs = cc.simulate_sumo(L, tr, DT, z, tmp_path)
    xb = cc.simulate_ballistic(L, tr, DT, z)
    assert np.abs(xs - xb).max() < 1e-6


@pytest.fixture(scope="module")
def eval_pairs(shared_data: Path):
    files = sorted(glob.glob(str(shared_data / "cf_pairs/i80_teryzh/train/*0400pm*.csv")))
    return load_pairs(files[:40])


def _coverage_run(pairs, generator: str, config, population: str, n: int, window: float,
                  noise: float, seed: int = TEST_SEED) -> dict[str, np.ndarray]:
    rng = np.random.default_rng([seed, int(window * 10)])
    L = cc.leader_windows(pairs, int(round(window / DT)) + 1, n, rng)
    truth = cc.draw_drivers(population, L, rng)
    x = cc.simulate(generator, L, truth, DT, np.random.default_rng([seed, 1]))
    obs = cc.observe(L, x, noise, DT, np.random.default_rng([seed, 2]))
    fit = estimate_observations(obs, config, seed=seed)
    sc = cc.score(truth, fit, np.random.default_rng([seed, 3]))
    return {p: d["cover90"] for p, d in sc.items()}


def test_intervals_not_clearly_off_all_six_ballistic(eval_pairs) -> None:
    """``--params all`` on 150 prior drivers (the filter's own model), 5 s windows behind
    evaluation leaders, 0.1 m noise: no parameter's 90 % coverage is clearly off (its 95 %
    Wilson interval misses [0.85, 0.95])."""
    cover = _coverage_run(eval_pairs, "ballistic", chosen_params_config(None), "prior", 150, 5.0, 0.1)
    bad = {p: round(float(c.mean()), 2) for p, c in cover.items() if cc.clearly_off(c)}
    assert not bad, bad


def test_independent_final_moves_not_clearly_off(eval_pairs) -> None:
    """The independence final sweeps (kernels/final.py) on 100 prior drivers, 8 s windows
    behind evaluation leaders, 0.1 m noise, seed 778 (never used for tuning, nor by the
    test above): no parameter's 90 % coverage is clearly off."""
    cfg = chosen_params_config(None, final_move="independent", final_moves=4)
    cover = _coverage_run(eval_pairs, "ballistic", cfg, "prior", 100, 8.0, 0.1, seed=TEST_SEED + 1)
    bad = {p: round(float(c.mean()), 2) for p, c in cover.items() if cc.clearly_off(c)}
    assert not bad, bad


@pytest.mark.slow
def test_check_catches_a_miscalibrated_configuration(eval_pairs) -> None:
    """The same check flags what it must: the recommended configuration (a_max, b_pref
    fixed at 1.0, 1.5) on realistic drivers whose a_max and b_pref are elsewhere."""
    cover = _coverage_run(eval_pairs, "euler", default_config(noise="iid"), "realistic", 150, 20.0, 0.05)
    assert any(cc.clearly_off(c) for c in cover.values()), {p: c.mean() for p, c in cover.items()}


def test_score_skips_what_the_truth_lacks(eval_pairs) -> None:
    """An AR(1) fit estimates rho, which no generator draws: score the parameters the
    truth has (it raised KeyError 'rho') and name rho as absent; likewise the clamp
    indicator of likelihood "auto"."""
    rng = np.random.default_rng([TEST_SEED, 5])
    L = cc.leader_windows(eval_pairs, 31, 4, rng)
    truth = cc.draw_drivers("prior", L, rng)
    x = cc.simulate("ballistic", L, truth, DT, np.random.default_rng([TEST_SEED, 6]))
    obs = cc.observe(L, x, 0.1, DT, np.random.default_rng([TEST_SEED, 7]))
    for changes, extra in (({"noise": "ar1"}, "rho"), ({"likelihood": "auto"}, "clamp")):
        fit = estimate_observations(obs, chosen_params_config(("tau", "sigma"), n_particles=60,
                                                              **changes), seed=1)
        sc = cc.score(truth, fit, np.random.default_rng(1))
        assert set(sc) == {"tau", "sigma"} and len(sc["tau"]["cover90"]) == 4
        assert cc.absent_truth(truth, fit) == [extra]
        assert set(cc.prior_coverage_floor(fit)) == {"tau", "sigma"}
    pc = cc.clamp_posterior(fit)
    ok = fit.has_posterior
    assert pc is not None and ok.any() and np.all((pc[ok] >= 0) & (pc[ok] <= 1 + 1e-12))
    assert np.isnan(pc[~ok]).all()


@pytest.mark.slow
def test_latent_clamp_keeps_a_max_in_the_band_on_both_truths(eval_pairs) -> None:
    """``--params all --likelihood auto`` on 100 prior drivers, 8 s windows behind
    evaluation leaders, 0.1 m noise, seed 777 (never tuned on): a_max's 90 % coverage is
    not clearly below [0.85, 0.95] (its 95 % Wilson interval reaches 0.85) on the unclamped
    generator (euler) AND the clamped one (ballistic). The control shows the check can
    fail: the clamped likelihood on euler is clearly below (0.69 here)."""
    cfg = chosen_params_config(None, likelihood="auto")
    for gen in ("euler", "ballistic"):
        c = _coverage_run(eval_pairs, gen, cfg, "prior", 100, 8.0, 0.1)["a_max"]
        assert cc.wilson(int(c.sum()), c.size)[1] >= 0.85, (gen, c.mean())
    c = _coverage_run(eval_pairs, "euler", chosen_params_config(None), "prior", 100, 8.0, 0.1)["a_max"]
    assert cc.clearly_off(c) and c.mean() < 0.85, c.mean()
