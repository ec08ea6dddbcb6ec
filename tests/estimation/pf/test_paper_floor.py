"""Paper mode never proposes a negative desired speed (the published code did, for slow
vehicles: its grid is +-2 m/s around the first observed speed)."""
from __future__ import annotations

import numpy as np

from sumo_pf.estimation.config import default_config
from sumo_pf.estimation.pf.estimate import estimate_observations
from sumo_pf.estimation.pf.observations import from_arrays


def test_paper_mode_keeps_v_des_positive_for_a_crawling_vehicle():
    dt, T = 0.1, 40
    t = np.arange(T) * dt
    v = np.full(T, 0.3)  # crawling in a queue
    s = 10.0 + 0.3 * t
    res = estimate_observations(from_arrays(s, v, dt, lead_s=s + 12.0, lead_v=v, lead_length=4.5),
                                default_config("paper", n_particles=300), seed=1,
                                keep_particles=True)
    assert res.theta[..., 0].min() >= 0.5
    assert np.isfinite(res.drivers["v_des_mean"]).all()
