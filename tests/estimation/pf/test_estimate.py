"""Recovery of KNOWN drivers behind REAL leaders, shrinkage, paper mode, determinism,
not-estimable rows."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sumo_pf.errors import InputError
from sumo_pf.estimation.config import default_config
from sumo_pf.estimation.pf import estimate as est
from sumo_pf.estimation.pf.model import PARAM_BOUNDS
from sumo_pf.estimation.pf.observations import from_arrays

from tests import helpers as syn

DT = 0.1
#: all six parameters with flat priors (``sumo-pf estimate --params all``: the model's own
#: iid noise, the law of these synthetic drivers)
ALL_SIX = default_config(params=None, v_des_prior=None, noise="iid")


N_DRIVERS = 120  # 40 would leave a binomial SE of 0.05 on each coverage: too coarse a bar


@pytest.fixture(scope="module")
def leaders(shared_data: Path):
    out = syn.load_leaders(shared_data, N_DRIVERS, 250)
    assert len(out) == N_DRIVERS
    return out


@pytest.fixture(scope="module")
def drivers(leaders):
    """120 synthetic drivers, 25 s behind 120 distinct recorded I-80 leaders, 0.1-0.3 m noise."""
    rng = np.random.default_rng(2024)
    truth = syn.draw_truth(len(leaders), rng)
    x, _ = syn.simulate(leaders, truth, DT, rng)
    noise = rng.uniform(0.1, 0.3, len(leaders))
    return leaders, truth, x, syn.observe(leaders, x, noise, DT, rng)


@pytest.fixture(scope="module")
def recommended(leaders):
    """120 drivers drawn from the recommended configuration's own prior, and its fit, with
    the iid noise of these generated drivers (the recommended noise, ar1, is checked on its
    own law in tests/estimation/pf/test_memory.py and tools/tune_memory.txt)."""
    cfg = default_config(noise="iid")
    truth, obs = syn.recommended_drivers(leaders, 7, DT, cfg.v_des_prior, cfg.fixed_values,
                                         PARAM_BOUNDS)
    return truth, obs, est.estimate_observations(obs, cfg, seed=1)


@pytest.fixture(scope="module")
def default_fit(drivers):
    return est.estimate_observations(drivers[3], ALL_SIX, seed=1)


@pytest.fixture(scope="module")
def mh_fit(drivers):
    # 40 drivers: the per-resampling MH move is ~10x slower
    return est.estimate_observations(drivers[3].subset(np.arange(40)), ALL_SIX.with_(move="mh"),
                                     seed=1)


def _coverage(truth, fit) -> dict[str, float]:
    d = fit.drivers
    n = len(d)
    return {p: float(((truth[p][:n] >= d[f"{p}_q05"]) & (truth[p][:n] <= d[f"{p}_q95"])).mean())
            for p in fit.param_names}


def test_coverage_of_90_percent_intervals_all_six(drivers, default_fit) -> None:
    """The shipped default for all six (Liu-West with discount 0.8, then
    ``final_moves="auto"`` = 10 MH sweeps over the whole window): for EVERY parameter the
    90% interval's coverage is not clearly below 0.85 (its 95 % Wilson interval reaches
    0.85: the calibration check's verdict, ``calibration_check.clearly_off``; n = 120
    gives a binomial SE of 0.03, so a point bar of 0.85 failed a calibrated 0.88 one time
    in six). Measured with 10 sweeps: v_des 1.00, tau 0.975, d_min 0.975, a_max 0.95,
    sigma 0.82; with 3 sweeps it was v_des 0.91, tau 0.93, d_min 0.93, a_max 0.95, b_pref
    0.98, sigma 0.88; before (Liu-West 0.98, no final move, no clamps): 0.63, 0.87, 0.82,
    0.73, 0.77, 0.57 (each clearly below)."""
    from sumo_pf.evaluation.calibration_check import wilson

    cover = _coverage(drivers[1], default_fit)
    n = len(default_fit.drivers)
    for p, c in cover.items():
        assert wilson(int(round(c * n)), n)[1] >= 0.85, (p, cover)
    d = default_fit.drivers
    assert d["tau_identified"].mean() >= 0.9  # the headway: what following data identifies
    # 2 of these 120 keep a tau std of ~0.43 s (> half the prior's 0.78): honestly weak
    assert d["estimable"].mean() >= 0.95


def test_coverage_of_90_percent_intervals_recommended(recommended) -> None:
    """The recommended configuration (default_config(), with iid noise) on drivers from its own prior (tau,
    d_min, sigma over their whole bounds, sigma up to 3 m/s^2). Measured (120 drivers, SUMO's
    clamps in generator and filter, which bind often at sigma ~ 2-3): v_des 0.92, tau 0.92,
    d_min 0.91, sigma 0.88; without the clamps in either 0.92, 0.88, 0.91, 0.87."""
    truth, _, fit = recommended
    cover = _coverage(truth, fit)
    assert set(cover) == set(default_config(noise="iid").params)
    for p, c in cover.items():
        assert c >= 0.85, (p, cover)


def test_coverage_of_90_percent_intervals_mh_move(drivers, mh_fit) -> None:
    """move="mh" (resample-move after every resampling, ~10x slower) stays an option, but
    it is NOT the calibrated default: its sigma interval is too narrow (measured 0.65 on
    these 40; 0.95 with 8,000 particles): its proposals use the collapsed cloud's own
    covariance and are not helped by the wider Liu-West kernel."""
    cover = _coverage(drivers[1], mh_fit)
    for p, c in cover.items():
        if p != "sigma":
            assert c >= 0.85, (p, cover)
    assert cover["sigma"] >= 0.5, cover
    assert mh_fit.drivers["estimable"].all()


def test_final_move_is_what_calibrates(drivers) -> None:
    """Without the final MH move (and with the old discount) the same filter under-covers:
    the bar above is not met by construction."""
    obs = drivers[3].subset(np.arange(40))
    old = est.estimate_observations(obs, ALL_SIX.with_(final_moves=0, shrink=0.98), seed=1)
    cover = _coverage(drivers[1], old)
    assert min(cover.values()) < 0.85, cover


def test_posterior_std_shrinks_with_more_data(drivers, default_fit) -> None:
    obs = drivers[3]
    cut = from_arrays(obs.s[:, :60], obs.v[:, :60], DT, lead_s=obs.lead_s[:, :60],
                      lead_v=obs.lead_v[:, :60], lead_length=obs.lead_length[:, :60])
    short = est.estimate_observations(cut, ALL_SIX, seed=1)
    for p in ("tau", "sigma"):
        ratio = default_fit.drivers[f"{p}_std"] / short.drivers[f"{p}_std"]
        assert np.median(ratio) < 0.8, (p, np.median(ratio))


def test_paper_mode_runs_and_means_are_plain_particle_means(drivers) -> None:
    obs = drivers[3].subset(np.arange(8))
    out = est.estimate_observations(obs, default_config("paper"), seed=3, keep_particles=True,
                                    keep_history=True)
    d = out.drivers
    assert list(out.param_names) == ["v_des", "sigma"]
    parts = out.particles
    assert np.allclose(parts.groupby("vehicle_id")["v_des"].mean().to_numpy(), d["v_des_mean"])
    assert (parts["sigma"] >= 0.1 - 1e-12).all()
    # v_des stays near the first observed speed (+-2 grid, dithering +-0.5 per step)
    assert np.isfinite(d["log_evidence"]).all()
    h = out.history
    assert set(h.columns) >= {"step", "vehicle_id", "v_des_rms", "sigma_rms"}
    last = h[h["step"] == h["step"].max()]
    assert np.allclose(last["v_des_rms"], d["v_des_std"], rtol=1e-9)  # RMS from the final mean


def test_same_seed_same_bytes(tmp_path: Path, drivers) -> None:
    obs = drivers[3].subset(np.arange(4))
    a, b, c = (est.estimate_observations(obs, ALL_SIX.with_(n_particles=100), seed=s)
               for s in (5, 5, 6))
    for e, name in ((a, "a"), (b, "b"), (c, "c")):
        e.write_csv(tmp_path / f"{name}.csv")
    ba, bb, bc = ((tmp_path / f"{n}.csv").read_bytes() for n in "abc")
    assert ba == bb and ba != bc


def test_not_estimable_rows() -> None:
    T = 30
    s = np.vstack([np.arange(T) * 1.0, np.full(T, np.nan), np.arange(T) * 1.0])
    s[1, 5] = 3.0  # one frame only
    v = np.where(np.isfinite(s), 10.0, np.nan)
    v[2, ::2] = np.nan  # never two consecutive frames: no valid step
    out = est.estimate_observations(from_arrays(s, v, DT), ALL_SIX.with_(n_particles=50))
    d = out.drivers.set_index("vehicle_id")
    assert d.loc[1, "reason"] == "fewer than 2 frames" and d.loc[2, "reason"] == "no valid step"
    assert not d.loc[[1, 2], "estimable"].any()
    assert d.loc[[1, 2], "tau_mean"].isna().all()  # no number pretending to be a result
    with pytest.raises(InputError, match="no posterior"):
        out.params_for(1)
    p0 = out.params_for(0)
    assert 5.0 <= p0.v_des <= 45.0 and out.sigma_for(0) > 0
    draws = out.sample_params(np.random.default_rng(0))
    assert set(draws) == {0}


def test_bad_arguments() -> None:
    obs = from_arrays(np.arange(10.0), np.ones(10), DT)
    with pytest.raises(InputError, match="params"):
        est.estimate_observations(obs, default_config(params=["v_des", "speed"]))
    with pytest.raises(InputError, match="paper mode"):
        est.estimate_observations(obs, default_config("paper", params=["tau"]))
    with pytest.raises(InputError, match="mode"):
        est.estimate_observations(obs, default_config("fancy"))
    # a setting the mode does not read is refused, not silently ignored
    with pytest.raises(InputError, match="paper mode does not use meas_std"):
        est.estimate_observations(obs, default_config("paper", meas_std=0.2))
    with pytest.raises(InputError, match="default mode does not use free_road"):
        est.estimate_observations(obs, default_config(free_road="linear"))
    with pytest.raises(InputError, match="unknown filter setting"):
        default_config(particles=100)
    with pytest.raises(InputError, match="at least 2"):
        est.estimate_observations(obs, default_config(n_particles=1))


def test_estimate_on_real_ngsim_tracks(fixtures: Path) -> None:
    from sumo_pf.data import readers

    tr = readers.read(fixtures / "ngsim" / "i80_coifman-li_frames1000-1299.csv")
    out = est.estimate(tr, window=(0, 5), config=ALL_SIX.with_(n_particles=100), seed=0)
    d = out.drivers
    assert len(d) == len(set(d["vehicle_id"])) > 10
    ok = d["n_steps"] > 0
    assert d.loc[ok, "tau_mean"].between(0.3, 3.0).all()
    assert d.loc[~ok, "tau_mean"].isna().all() and not d.loc[~ok, "estimable"].any()
    with pytest.raises(InputError, match="outside the data"):
        est.estimate(tr, window=(100, 110))


def test_window_end_past_the_data_is_refused(fixtures: Path) -> None:
    """``--window 0:1e12`` was silently clipped to the data (fuzz corpus, issue 12)."""
    from sumo_pf.data import readers

    tr = readers.read(fixtures / "ngsim" / "i80_coifman-li_frames1000-1299.csv")
    span = (tr.frames[1] - tr.frames[0]) * tr.dt
    assert est.window_frames(tr, (0, span)) == tr.frames  # the last frame itself is fine
    with pytest.raises(InputError, match="after the data's end"):
        est.window_frames(tr, (0, 1e12))
