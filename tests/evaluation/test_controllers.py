"""Driver models: registry, plug-ins by dotted path, keyword adapters, IDM semantics."""
from __future__ import annotations

import numpy as np
import pytest

from sumo_pf.evaluation import controllers
from sumo_pf.models import controllers as base
from sumo_pf.models import idm
from sumo_pf.errors import InputError


def _obs(n: int = 4, step: int = 0) -> base.ControlInput:
    rng = np.random.default_rng(0)
    gap = rng.uniform(2.0, 60.0, n)
    gap[0] = np.inf  # no leader
    vl = rng.uniform(0.0, 25.0, n)
    vl[0] = np.nan
    return base.ControlInput(ids=np.arange(n), v=rng.uniform(0.0, 30.0, n), gap=gap,
                             v_lead=vl, a=rng.normal(0, 1, n), s=np.zeros(n),
                             d=np.zeros(n), lane=np.zeros(n, dtype=np.int64),
                             length=np.full(n, 4.5), dt=0.1, step=step)


class HalfBrake:
    """A plug-in in the obs protocol, loaded by dotted path in the tests below."""

    name = "half-brake"

    def __init__(self, factor: float = 0.5) -> None:
        self.factor = factor

    def prepare(self, history_tracks, target_ids, rng) -> None:
        self.n = len(target_ids)

    def accelerations(self, obs):
        return -self.factor * obs.v


class KeywordPolicy:
    """A plug-in that takes named arrays (like sumo_pf.models.blackbox.BlackBoxPolicy)."""

    def prepare(self, history_tracks=None, target_ids=None, rng=None) -> None:
        pass

    def accelerations(self, v, gap, v_lead, a_prev, dt=None):
        return np.where(np.isfinite(gap), -1.0, 1.0) + 0.0 * v + 0.0 * a_prev


def test_every_registered_model_builds_and_unknown_names_are_input_errors():
    for name in ("idm-default", "idm-nlfit", "const-speed", "const-accel", "replay", "idm-pf",
                 "idm-pf-paper"):
        c = controllers.make(name)
        assert callable(c.accelerations) and callable(c.prepare)
    with pytest.raises(InputError, match="unknown model"):
        controllers.make("idm-nope")
    with pytest.raises(InputError, match="cannot load"):
        controllers.make("tests.evaluation.test_controllers:Missing")
    with pytest.raises(InputError, match="cannot load"):
        controllers.make("no_such_module_xyz:Thing")


def test_dotted_path_plugin_and_register():
    c = controllers.make("tests.evaluation.test_controllers:HalfBrake", factor=0.25, unrelated=1)
    c.prepare(None, [1, 2, 3, 4], np.random.default_rng(0))
    o = _obs()
    assert np.allclose(c.accelerations(o), -0.25 * o.v)
    controllers.register("half-brake-test", lambda **kw: HalfBrake())
    try:
        assert controllers.make("half-brake-test").factor == 0.5
    finally:
        controllers.MODELS.pop("half-brake-test")


def test_keyword_policies_are_adapted_to_the_obs_protocol():
    c = controllers.make("tests.evaluation.test_controllers:KeywordPolicy")
    c.prepare(None, [1, 2, 3, 4], np.random.default_rng(0))
    a = c.accelerations(_obs())
    assert a.tolist() == [1.0, -1.0, -1.0, -1.0]


def test_baselines():
    o = _obs()
    assert np.all(controllers.make("const-speed").accelerations(o) == 0.0)
    assert np.all(controllers.make("const-accel").accelerations(o) == base.CONST_ACCEL)
    assert controllers.make("replay").follows_recording


@pytest.mark.parametrize("name,preset", [("idm-default", "default"), ("idm-nlfit", "nlfit")])
def test_idm_models_are_sumos_idm_with_its_clamps(name, preset):
    c = controllers.make(name)
    o = _obs(6)
    c.prepare(None, list(o.ids), np.random.default_rng(0))
    p = idm.PRESETS[preset]
    want = idm.clamp_accel(idm.idm_accel(o.v, o.gap, o.v_lead, p), o.v, o.dt, p)
    np.testing.assert_array_equal(c.accelerations(o), want)


def test_particle_filter_model_uses_the_history_only(shared_data):
    from sumo_pf.data.readers import read

    tracks = read(shared_data / "commonroad" / "us101" / "USA_US101-13_1_T-1.xml")
    hist = tracks.window(37, 67)
    ids = [131, 132, 135]
    c = controllers.make("idm-pf", n_particles=100)
    c.prepare(hist, ids, np.random.default_rng(1))
    assert c.estimates.drivers["vehicle_id"].tolist() == ids
    assert int(c.estimates.drivers["n_obs"].max()) <= 31  # 31 history frames, nothing more
    for k, v in c.info["params"].items():
        assert all(np.isfinite(list(v.values())))
    o = _obs(3)
    a1 = c.accelerations(o)
    assert a1.shape == (3,) and np.isfinite(a1).all()
    # sampling: one particle per driver + noise; the same generator state gives the same draw
    s1 = controllers.make("idm-pf", n_particles=100, sample=True)
    s2 = controllers.make("idm-pf", n_particles=100, sample=True)
    s1.prepare(hist, ids, np.random.default_rng(5))
    s2.prepare(hist, ids, np.random.default_rng(5))
    np.testing.assert_array_equal(s1.accelerations(o), s2.accelerations(o))
    assert s1.sigma is not None and s1.sigma.shape == (3,)


def test_particle_filter_configuration_is_the_recommended_one_unless_the_user_chooses():
    from sumo_pf.estimation.config import PREDICTION_NOISE, default_config
    from sumo_pf.estimation.pf.model import FIXED_DEFAULTS

    rec = controllers.make("idm-pf", n_particles=64)
    # the recommended configuration, with the prediction model's noise (PREDICTION_NOISE)
    assert rec.config == default_config(n_particles=64, noise=PREDICTION_NOISE)
    # the user's own parameters stand alone: flat v_des prior, the model's fixed values
    own = controllers.make("idm-pf", params=["v_des", "tau"], pf_options={"meas_std": 0.3})
    assert own.config.params == ("v_des", "tau") and own.config.v_des_prior is None
    assert dict(own.config.fixed_values) == FIXED_DEFAULTS
    assert own.config.meas_std == 0.3
    assert controllers.make("idm-pf-paper").config == default_config("paper")
    with pytest.raises(InputError, match="paper mode"):
        controllers.make("idm-pf-paper", params=["tau"])
