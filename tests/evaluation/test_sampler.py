"""How idm-pf draws a posterior sample (ParticleFilterIDM.redraw / _draw, IDMController's
noise): the sample's own sigma, where the noise meets SUMO's clamps, the t0 deviation,
determinism per seed, and calibration on a posterior whose law is known.

The calibration case needs no filter: a hand-made AR(1) posterior (particles of v_des,
tau, d_min, sigma, rho with equal weights, and each particle's deviation at t0 ~ N(0,
sigma^2)) is the law the truth is drawn from, with the filter's own generator
(:func:`sumo_pf.estimation.pf.model.simulate_ar1`). A sampler that reproduces that law
covers the truth 90 % of the time; one whose spread is wrong does not."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sumo_pf.errors import InputError
from sumo_pf.estimation.pf.estimate import DriverEstimates
from sumo_pf.estimation.pf.model import simulate_ar1
from sumo_pf.evaluation import samples as S
from sumo_pf.evaluation.controllers import ParticleFilterIDM
from sumo_pf.models import idm
from sumo_pf.models.controllers import ControlInput, IDMController, stack_params

NAMES = ("v_des", "tau", "d_min", "sigma", "rho")
FIXED = {"a_max": 1.0, "b_pref": 1.5}
DT = 0.1


def fake_posterior(V: int, N: int, rng: np.random.Generator) -> DriverEstimates:
    """V drivers, N equally weighted particles each; two clusters of sigma (0.15 and
    1.2 m/s^2) so that the posterior-mean sigma is no particle's; e at t0 ~ N(0, sigma^2)."""
    theta = np.empty((V, N, len(NAMES)))
    theta[..., 0] = rng.uniform(24.0, 32.0, (V, N))
    theta[..., 1] = rng.uniform(0.8, 2.0, (V, N))
    theta[..., 2] = rng.uniform(1.0, 4.0, (V, N))
    theta[..., 3] = np.where(rng.random((V, N)) < 0.5, 0.15, 1.2)
    theta[..., 4] = rng.uniform(0.3, 0.95, (V, N))
    w = np.full((V, N), 1.0 / N)
    ids = np.arange(V, dtype=np.int64)
    drivers = pd.DataFrame({"vehicle_id": ids, "n_steps": 30, "estimable": True,
                            **{f"{p}_mean": theta[..., k].mean(axis=1) for k, p in enumerate(NAMES)}})
    return DriverEstimates(drivers=drivers, param_names=NAMES, fixed=dict(FIXED), theta=theta,
                           weights=w, vehicle_ids=ids, has_posterior=np.ones(V, bool),
                           resid_mean=np.zeros((V, N)), resid_var=theta[..., 3] ** 2)


def sampler(est: DriverEstimates, **opts) -> ParticleFilterIDM:
    c = ParticleFilterIDM(sample=True, lateral="none", **opts)
    c.ids, c.estimates = est.vehicle_ids, est
    return c


def drive_free(ctrl: IDMController, v0: np.ndarray, steps: int) -> np.ndarray:
    """(steps + 1, V) positions on a free road from s = 0, speed ``v0``."""
    V = v0.size
    s, v = np.zeros(V), v0.copy()
    out = [s]
    z = np.zeros(V)
    for k in range(steps):
        inp = ControlInput(ids=np.arange(V), v=v, gap=np.full(V, np.inf), v_lead=np.full(V, np.nan),
                           a=z, s=s, d=z, lane=z.astype(np.int64), length=z + 5.0, dt=DT, step=k)
        s, v = idm.step(s, v, ctrl.accelerations(inp), DT)
        out.append(s)
    return np.stack(out)


def physical_ar1(s0: np.ndarray, v0: np.ndarray, params: idm.IDMParams, sigma: np.ndarray,
                 rho: np.ndarray, steps: int, rng: np.random.Generator) -> np.ndarray:
    """The law of ``noise_clip="physical"`` on a free road, written out: SUMO's clamps on
    the IDM, the AR(1) deviation (e_0 ~ N(0, sigma^2)) added after them, then only the
    physical limits. (steps + 1, V) positions."""
    r = rho ** DT
    s, v, e = s0.copy(), v0.copy(), sigma * rng.standard_normal(s0.size)
    out = [s]
    for _ in range(steps):
        a = idm.clamp_accel(idm.idm_accel(v, np.full(v.size, np.inf), np.full(v.size, np.nan), params),
                            v, DT, params) + e
        a = np.maximum(np.maximum(a, -idm.EMERGENCY_DECEL), -v / DT)
        s, v = idm.step(s, v, a, DT)
        e = r * e + np.sqrt(1.0 - r * r) * sigma * rng.standard_normal(s.size)
        out.append(s)
    return np.stack(out)


def truth_and_samples(clip: str, V: int = 200, K: int = 19, steps: int = 40,
                      **opts) -> tuple[np.ndarray, np.ndarray]:
    """The truth drawn from the posterior's law (one particle per driver, the generator of
    ``clip``) and K samples of the sampler with ``opts``: (steps + 1, V), (K, steps + 1, V)."""
    rng = np.random.default_rng(7)
    est = fake_posterior(V, 40, rng)
    v0 = rng.uniform(18.0, 24.0, V)
    j = rng.integers(0, 40, V)  # the truth's particle
    th = est.theta[np.arange(V), j]
    params = idm.IDMParams(v_des=th[:, 0], tau=th[:, 1], d_min=th[:, 2], **FIXED)
    if clip == "sumo":  # the filter's own generator
        far = np.full((V, steps + 1), 1e7)  # a leader out of reach: free road
        truth = simulate_ar1(far, np.full_like(far, 40.0), np.zeros(V), v0, params, th[:, 3],
                             th[:, 4], DT, rng)[0].T
    else:
        truth = physical_ar1(np.zeros(V), v0, params, th[:, 3], th[:, 4], steps, rng)
    base = sampler(est, sample_sigma="particle", noise_clip=clip, **opts)
    xs = np.stack([drive_free(base.redraw(S.sample_rng(3, k)), v0, steps) for k in range(1, K + 1)])
    return truth, xs


def coverage(truth: np.ndarray, xs: np.ndarray) -> list[float]:
    return [float(S.covered(xs[:, step], truth[step]).mean()) for step in (10, 20, 40)]


@pytest.mark.slow
@pytest.mark.parametrize("clip", ["sumo", "physical"])
def test_the_sampler_reproduces_a_known_posterior_law(clip):
    """400 drivers: the coverage's standard error is 0.015 (measured with 1,000: 0.92 /
    0.90 / 0.90 for sumo, 0.89 / 0.89 / 0.90 for physical)."""
    cov = coverage(*truth_and_samples(clip, V=400, sample_start="draw"))
    assert all(0.85 <= c <= 0.95 for c in cov), cov


@pytest.mark.slow
def test_a_sampler_with_the_wrong_spread_is_not_calibrated():
    """Without the t0 deviation's draw the spread is too narrow early; without the noise
    over the horizon too narrow late; with three times the noise too wide late: the
    calibration check above would catch each."""
    early = coverage(*truth_and_samples("physical", V=400, sample_start="mean"))
    late = coverage(*truth_and_samples("physical", V=400, sample_start="draw", noise_scale=0.0))
    wide = coverage(*truth_and_samples("physical", V=400, sample_start="draw", noise_scale=3.0))
    assert early[0] < 0.80, early
    assert late[2] < 0.85, late
    assert wide[2] > 0.95, wide


def test_a_sample_carries_its_own_particles_sigma_not_the_posterior_mean():
    est = fake_posterior(5, 40, np.random.default_rng(1))
    own = sampler(est, sample_sigma="particle").redraw(np.random.default_rng(2))
    mean = sampler(est, sample_sigma="mean").redraw(np.random.default_rng(2))
    assert set(np.round(own.sigma, 6)) <= {0.15, 1.2}
    assert np.allclose(mean.sigma, est.drivers["sigma_mean"].to_numpy())
    scaled = sampler(est, sample_sigma="particle", noise_scale=0.5).redraw(np.random.default_rng(2))
    assert np.array_equal(scaled.sigma, 0.5 * own.sigma)
    # the same particle: the parameters agree whatever the noise option
    assert np.array_equal(own.params.v_des, mean.params.v_des)


def test_the_t0_deviation_is_drawn_or_its_kalman_mean_without_shifting_the_stream():
    est = fake_posterior(200, 40, np.random.default_rng(3))
    est.resid_mean[:] = 0.4
    drawn = sampler(est, sample_start="draw").redraw(np.random.default_rng(4))
    mean = sampler(est, sample_start="mean").redraw(np.random.default_rng(4))
    assert np.all(mean.resid == 0.4)
    assert drawn.resid.std() > 0.3 and abs(drawn.resid.mean() - 0.4) < 0.15
    assert np.array_equal(drawn.params.tau, mean.params.tau) and np.array_equal(drawn.rho, mean.rho)


def test_same_seed_same_sample_bit_for_bit():
    est = fake_posterior(30, 40, np.random.default_rng(5))
    v0 = np.full(30, 20.0)
    for opts in ({}, {"sample_sigma": "particle", "noise_clip": "physical", "sample_start": "mean"}):
        a = drive_free(sampler(est, **opts).redraw(S.sample_rng(0, 4)), v0, 30)
        b = drive_free(sampler(est, **opts).redraw(S.sample_rng(0, 4)), v0, 30)
        c = drive_free(sampler(est, **opts).redraw(S.sample_rng(0, 5)), v0, 30)
        assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_the_physical_clip_keeps_the_noise_centred_where_sumos_cuts_it():
    """Near a_max the SUMO clamp of the noisy acceleration cuts the noise on one side: its
    mean is below the IDM's; the physical clip adds the noise after the clamp (mean = the
    clamped IDM); the mean path (no sigma) is the same for both."""
    n = 20_000
    p = stack_params([idm.IDMParams(v_des=30.0, tau=1.2, d_min=2.0, a_max=1.0, b_pref=1.5)] * n)
    z = np.zeros(n)
    inp = ControlInput(ids=np.arange(n), v=z + 10.0, gap=z + np.inf, v_lead=z + np.nan, a=z, s=z,
                       d=z, lane=z.astype(np.int64), length=z + 5.0, dt=DT, step=0)
    a_idm = float(idm.clamp_accel(idm.idm_accel(inp.v, inp.gap, inp.v_lead, p), inp.v, DT, p)[0])
    means = {}
    for clip in ("sumo", "physical"):
        c = IDMController()
        c.params, c.sigma, c.rng, c.noise_clip = p, np.full(n, 1.0), np.random.default_rng(0), clip
        means[clip] = float(c.accelerations(inp).mean())
        c.sigma = None
        assert np.allclose(c.accelerations(inp), a_idm)
    assert means["sumo"] < a_idm - 0.3
    assert abs(means["physical"] - a_idm) < 0.03


def test_unknown_sampler_options_are_refused():
    for opts in ({"sample_sigma": "median"}, {"noise_clip": "none"}, {"sample_start": "zero"},
                 {"noise_scale": -1.0}, {"noise_scale": float("nan")}):
        with pytest.raises(InputError):
            ParticleFilterIDM(sample=True, **opts)
