"""What the drivers table says about its intervals: the fixed values they are conditional
on, and an unidentified v_des never narrower than its prior."""
from __future__ import annotations

import numpy as np

from sumo_pf.estimation.config import chosen_params_config, default_config
from sumo_pf.estimation.pf.estimate import estimate_observations
from sumo_pf.estimation.pf.observations import from_arrays

DT = 0.1


def _following(V: int = 3, T: int = 60):
    """Drivers at 12 m/s, 25 m behind a leader at 12 m/s: car following, never free."""
    rng = np.random.default_rng(3)
    t = np.arange(T) * DT
    s = 12.0 * t[None, :] + rng.normal(0.0, 0.05, (V, T))
    v = np.full((V, T), 12.0)
    return from_arrays(s, v, DT, lead_s=12.0 * t + 30.0,
                       lead_v=np.full(T, 12.0), lead_length=5.0)


def test_conditional_on_names_the_fixed_values() -> None:
    obs = _following()
    rec = estimate_observations(obs, default_config(n_particles=64), seed=1)
    assert set(rec.drivers["conditional_on"]) == {"a_max=1;b_pref=1.5"}
    assert rec.meta["conditional_on"] == {"a_max": 1.0, "b_pref": 1.5}
    some = estimate_observations(obs, chosen_params_config(["tau", "sigma"], n_particles=64), seed=1)
    assert set(some.drivers["conditional_on"]) == {"v_des=30;d_min=2;a_max=3;b_pref=2"}
    every = estimate_observations(obs, chosen_params_config(None, n_particles=64), seed=1)
    assert set(every.drivers["conditional_on"]) == {""}
    assert every.meta["conditional_on"] == {}


def test_unidentified_v_des_interval_covers_its_prior() -> None:
    obs = _following()
    fit = estimate_observations(obs, chosen_params_config(None, n_particles=64), seed=1)
    d = fit.drivers
    assert not d["v_des_identified"].any()  # never free: v_des is not identified
    lo, hi = 5.0, 45.0  # the flat prior's bounds
    assert (d["v_des_q05"] <= lo + 0.05 * (hi - lo) + 1e-9).all()
    assert (d["v_des_q95"] >= hi - 0.05 * (hi - lo) - 1e-9).all()
    # the other parameters keep the particles' own quantiles
    q = np.quantile(fit.theta[0, :, fit.param_names.index("tau")], 0.05)
    assert abs(d["tau_q05"].iloc[0] - q) < 0.2
