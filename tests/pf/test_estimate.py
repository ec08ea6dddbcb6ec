"""Recovery of KNOWN drivers behind REAL leaders, shrinkage, paper mode, determinism,
not-estimable rows."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sumo_pf.errors import InputError
from sumo_pf.pf import estimate as est
from sumo_pf.pf.observations import from_arrays

from . import synthetic as syn

DT = 0.1


@pytest.fixture(scope="module")
def drivers(shared_data: Path):
    """40 synthetic drivers, 25 s behind 40 distinct recorded I-80 leaders, 0.1-0.3 m noise."""
    rng = np.random.default_rng(2024)
    leaders = syn.load_leaders(shared_data, 40, 250)
    assert len(leaders) == 40
    truth = syn.draw_truth(len(leaders), rng)
    x, _ = syn.simulate(leaders, truth, DT, rng)
    noise = rng.uniform(0.1, 0.3, len(leaders))
    return leaders, truth, x, syn.observe(leaders, x, noise, DT, rng)


@pytest.fixture(scope="module")
def default_fit(drivers):
    return est.estimate_observations(drivers[3], mode="default", seed=1)


@pytest.fixture(scope="module")
def mh_fit(drivers):
    return est.estimate_observations(drivers[3], mode="default", seed=1, move="mh")


def _coverage(truth, fit) -> dict[str, float]:
    d = fit.drivers
    return {p: float(((truth[p] >= d[f"{p}_q05"]) & (truth[p] <= d[f"{p}_q95"])).mean())
            for p in fit.param_names}


def test_coverage_of_90_percent_intervals_mh_move(drivers, mh_fit) -> None:
    cover = _coverage(drivers[1], mh_fit)
    # honest finding: sigma's interval is too narrow with 500 particles (Monte Carlo error
    # of the particle approximation: it reaches 0.95 with 8,000); see the report
    for p, c in cover.items():
        if p != "sigma":
            assert c >= 0.85, (p, cover)
    assert cover["sigma"] >= 0.5, cover
    d = mh_fit.drivers
    assert d["tau_identified"].mean() >= 0.9  # the headway: what following data identifies
    assert d["estimable"].all()


def test_coverage_of_90_percent_intervals_liu_west(drivers, default_fit, mh_fit) -> None:
    """The default (Liu-West) move is ~7x cheaper but UNDER-covers: its kernel keeps the
    particles' mean and covariance but collapses onto the survivors of each resampling,
    so intervals are too narrow. Measured here (40 drivers): v_des 0.68, tau 0.85, d_min
    0.88, a_max 0.95, b_pref 0.85, sigma 0.38, against 0.85-0.95 (sigma 0.68) with
    move="mh". Asserted with margin: what is true, not what is wished."""
    lw, mh = _coverage(drivers[1], default_fit), _coverage(drivers[1], mh_fit)
    for p in ("tau", "d_min", "a_max", "b_pref"):
        assert lw[p] >= 0.75, (p, lw)
    assert lw["v_des"] >= 0.55 and lw["sigma"] >= 0.25, lw
    assert np.mean(list(mh.values())) > np.mean(list(lw.values())), (lw, mh)  # MH is better
    d = default_fit.drivers
    assert d["tau_identified"].mean() >= 0.9
    assert d["estimable"].all()


def test_posterior_std_shrinks_with_more_data(drivers, default_fit) -> None:
    obs = drivers[3]
    cut = from_arrays(obs.s[:, :60], obs.v[:, :60], DT, lead_s=obs.lead_s[:, :60],
                      lead_v=obs.lead_v[:, :60], lead_length=obs.lead_length[:, :60])
    short = est.estimate_observations(cut, seed=1)
    for p in ("tau", "sigma"):
        ratio = default_fit.drivers[f"{p}_std"] / short.drivers[f"{p}_std"]
        assert np.median(ratio) < 0.8, (p, np.median(ratio))


def test_paper_mode_runs_and_means_are_plain_particle_means(drivers) -> None:
    obs = drivers[3].subset(np.arange(8))
    out = est.estimate_observations(obs, mode="paper", seed=3, keep_particles=True, keep_history=True)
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
    a, b, c = (est.estimate_observations(obs, seed=s, n_particles=100) for s in (5, 5, 6))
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
    out = est.estimate_observations(from_arrays(s, v, DT), n_particles=50)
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
        est.estimate_observations(obs, params=["v_des", "speed"])
    with pytest.raises(InputError, match="paper mode"):
        est.estimate_observations(obs, mode="paper", params=["tau"])
    with pytest.raises(InputError, match="mode"):
        est.estimate_observations(obs, mode="fancy")


def test_estimate_on_real_ngsim_tracks(fixtures: Path) -> None:
    from sumo_pf import readers

    tr = readers.read(fixtures / "ngsim" / "i80_coifman-li_frames1000-1299.csv")
    out = est.estimate(tr, window=(0, 5), n_particles=100, seed=0)
    d = out.drivers
    assert len(d) == len(set(d["vehicle_id"])) > 10
    ok = d["n_steps"] > 0
    assert d.loc[ok, "tau_mean"].between(0.3, 3.0).all()
    assert d.loc[~ok, "tau_mean"].isna().all() and not d.loc[~ok, "estimable"].any()
    with pytest.raises(InputError, match="outside the data"):
        est.estimate(tr, window=(100, 110))
