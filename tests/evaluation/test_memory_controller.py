"""The particle-filter controller with driver memory (``noise="ar1"``) on real history:
the recommended configuration with only the noise changed, each target's t0 deviation and
rho carried into the closed loop, the sampled path reproducible."""
from __future__ import annotations

import numpy as np

from sumo_pf.estimation.config import default_config
from sumo_pf.evaluation import controllers
from sumo_pf.models import idm
from sumo_pf.models.controllers import ControlInput


def _inp(c, step: int) -> ControlInput:
    n = len(c.ids)
    return ControlInput(ids=c.ids, v=np.full(n, 10.0), gap=np.full(n, 30.0), v_lead=np.full(n, 10.0),
                        a=np.zeros(n), s=np.zeros(n), d=np.zeros(n), lane=np.zeros(n, dtype=np.int64),
                        length=np.full(n, 5.0), dt=0.1, step=step)


def test_particle_filter_controller_carries_the_drivers_memory(shared_data):
    from sumo_pf.data.readers import read

    tracks = read(shared_data / "commonroad" / "us101" / "USA_US101-13_1_T-1.xml")
    hist = tracks.window(37, 67)
    ids = [131, 132, 135]
    c = controllers.make("idm-pf", n_particles=100, noise="ar1")
    assert c.config == default_config(n_particles=100, noise="ar1") == controllers.make("idm-pf", n_particles=100, noise="ar1").config
    c.prepare(hist, ids, np.random.default_rng(1))
    d = c.estimates.drivers.set_index("vehicle_id")
    np.testing.assert_array_equal(c.resid, d.loc[ids, "e_mean"].to_numpy())
    np.testing.assert_array_equal(c.rho, d.loc[ids, "rho_mean"].to_numpy())
    assert set(c.info["memory"]) == {str(v) for v in ids}
    # the first command is the posterior-mean IDM plus the deviation, then it decays
    a0, a5 = c.accelerations(_inp(c, 0)), c.accelerations(_inp(c, 5))
    plain = idm.idm_accel(np.full(3, 10.0), np.full(3, 30.0), np.full(3, 10.0), c.params)
    want0 = idm.clamp_accel(plain + c.resid, np.full(3, 10.0), 0.1, c.params)
    want5 = idm.clamp_accel(plain + c.resid * c.rho ** 0.5, np.full(3, 10.0), 0.1, c.params)
    np.testing.assert_allclose(a0, want0)
    np.testing.assert_allclose(a5, want5)
    # iid: no memory
    iid = controllers.make("idm-pf", n_particles=100, noise="iid")
    iid.prepare(hist, ids, np.random.default_rng(1))
    assert iid.resid is None and "memory" not in iid.info
    # sampling draws a particle, its deviation and the AR(1) noise: reproducible
    runs = []
    for _ in range(2):
        s = controllers.make("idm-pf", n_particles=100, noise="ar1", sample=True)
        s.prepare(hist, ids, np.random.default_rng(5))
        runs.append(np.stack([s.accelerations(_inp(s, k)) for k in range(5)]))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert np.isfinite(runs[0]).all() and s.sigma is not None


def test_a_target_without_posterior_falls_back_instead_of_failing():
    """A target with no valid step (e.g. no leader near the section's end: an unknown gap)
    has no posterior; the controller gives it the population fit and lists it, where it
    used to stop the whole benchmark with 'has no posterior'."""
    import pandas as pd

    from sumo_pf.estimation.pf.estimate import DriverEstimates

    class _Est:  # the parts of DriverEstimates that _choose reads
        vehicle_ids = np.array([3, 7], dtype=np.int64)
        has_posterior = np.array([True, False])
        drivers = pd.DataFrame({"vehicle_id": [3, 7], "n_steps": [10, 0],
                                "estimable": [True, False]})
        _row = DriverEstimates._row
        has_posterior_for = DriverEstimates.has_posterior_for
        params_for = DriverEstimates.params_for
        _params = DriverEstimates._params
        param_names = ("v_des",)
        fixed = {"tau": 1.0, "d_min": 2.0, "a_max": 1.0, "b_pref": 1.5, "delta": 4.0}

    _Est.drivers["v_des_mean"] = [20.0, np.nan]
    _Est.drivers["reason"] = ["", "no valid step"]
    c = controllers.make("idm-pf", n_particles=10)
    c.ids = np.array([3, 7], dtype=np.int64)
    fallback = controllers._fallback_params()[0]
    chosen, _, fell_back, _ = c._choose(_Est(), fallback, {})
    assert fell_back == [7] and chosen[1] == fallback and chosen[0].v_des == 20.0
