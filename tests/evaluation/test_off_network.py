"""A target a lateral model places past the network's end (moveToXY, keepRoute 2) stays in
SUMO silently, beyond every lane: the run counts those vehicle-steps as off the network
(metrics.json and the run's summary) instead of passing over them."""
from __future__ import annotations

import numpy as np
import pytest

from sumo_pf.cli.run import summary
from sumo_pf.evaluation.metrics import off_network_steps
from sumo_pf.evaluation.prediction import predict
from sumo_pf.models.controllers import ConstSpeed
from sumo_pf.scenario.folder import Scenario

from tests.helpers import ROOT

pytestmark = pytest.mark.usefixtures("sumo")


class _Launch(ConstSpeed):
    """Constant speed plus ``accel``, moved with moveToXY (it has a lateral model: zero)."""

    name = "launch"

    def __init__(self, accel: float, **kw) -> None:
        super().__init__(**kw)
        self.accel = accel

    def accelerations(self, inp):
        return np.full_like(inp.v, self.accel)

    def lateral_speeds(self, inp):
        return np.zeros_like(inp.v)


@pytest.fixture(scope="module")
def sample() -> Scenario:
    return Scenario.load(ROOT / "scenarios" / "i80-sample")


def test_targets_past_the_network_end_are_counted(sample):
    kw = dict(targets=2, history=1.0, horizon=3.0, seed=1, progress=False, isolate=False)
    x_end = sample.network.x_end
    fast = predict(sample, _Launch(400.0), **kw)  # ~1800 m in 3 s: far past x_end
    x = fast.trajectories["s_sim"].to_numpy()
    steps = int((x > x_end).sum())
    assert steps > 0  # SUMO kept them there, with no error
    m = fast.metrics
    assert m["off_network"] == steps and m["off_network_vehicles"] == 2
    assert m["events_per_step"]["off_network"][-1] == steps
    assert "off the network: " in summary(m) and f"{steps} target vehicle-step(s)" in summary(m)
    calm = predict(sample, _Launch(0.0), **kw).metrics  # the same targets, on the network
    assert calm["targets"] == m["targets"]
    assert calm["off_network"] == 0 and "off the network" not in summary(calm)


def test_off_network_steps_both_ends_and_nan():
    class Net:
        x_start, x_end = -10.0, 100.0

    x = np.array([[-11.0, 0.0, 100.0, 100.5, np.nan]])
    assert off_network_steps(x, Net()).tolist() == [[True, False, False, True, False]]
    assert not off_network_steps(x, None).any()
