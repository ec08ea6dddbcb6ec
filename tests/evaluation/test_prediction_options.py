"""idm-pf's prediction options (``rho_scale``, ``v_des_cap``, ``sigma_max``): parsed from a
benchmark label's text, defaulted from the ``PREDICTION_*`` values for the recommended
configuration only, and applied to what the closed loop drives."""
from __future__ import annotations

import numpy as np
import pytest

from sumo_pf.errors import InputError
from sumo_pf.estimation import config as C
from sumo_pf.evaluation import controllers
from sumo_pf.evaluation.benchmark import parse_variant
from sumo_pf.models.idm import IDMParams


def test_option_float_reads_text_and_refuses_bad_values():
    assert controllers.option_float("x", "0.5", 0.0, 1.0) == 0.5
    assert controllers.option_float("x", "None") is None and controllers.option_float("x", None) is None
    with pytest.raises(InputError, match="x must be a number"):
        controllers.option_float("x", "fast")
    with pytest.raises(InputError, match=r"x must lie in \[0, 1\]"):
        controllers.option_float("x", "1.5", 0.0, 1.0)
    with pytest.raises(InputError, match="x must lie"):
        controllers.option_float("x", float("nan"))
    with pytest.raises(InputError, match="needs a number"):
        controllers.option_float("x", "none", allow_none=False)


def test_cap_v_des_caps_relative_to_the_history_and_skips_fallbacks():
    ps = [IDMParams(v_des=30.0), IDMParams(v_des=12.0), IDMParams(v_des=40.0), IDMParams(v_des=35.0)]
    out = controllers.cap_v_des(ps, np.array([10.0, 20.0, np.nan, 5.0]), 2.0, skip=[3])
    assert [p.v_des for p in out] == [12.0, 12.0, 40.0, 35.0]
    assert controllers.cap_v_des(ps, np.zeros(4), None) == ps


def test_defaults_come_from_the_prediction_configuration_and_labels_override():
    rec = controllers.make("idm-pf", n_particles=64)
    assert (rec.rho_scale, rec.v_des_cap, rec.sigma_max) == (
        C.PREDICTION_RHO_SCALE, C.PREDICTION_V_DES_CAP, C.PREDICTION_SIGMA_MAX)
    name, opts = parse_variant("idm-pf[noise=ar1,rho_scale=0.5,v_des_cap=2,sigma_max=1]")
    c = controllers.make(name, n_particles=64, **opts)
    assert (c.rho_scale, c.v_des_cap, c.sigma_max, c.config.noise) == (0.5, 2.0, 1.0, "ar1")
    assert dict(c.config.bounds)["sigma"] == (0.05, 1.0)
    # "none" switches a cap off even if a default were set
    assert controllers.make("idm-pf", v_des_cap="none").v_des_cap is None
    # a user's own configuration keeps "as estimated"
    own = controllers.make("idm-pf", params=["v_des", "tau"])
    assert (own.rho_scale, own.v_des_cap) == (1.0, None)
    with pytest.raises(InputError, match="default mode only"):
        controllers.make("idm-pf-paper", sigma_max=1.0)
    with pytest.raises(InputError, match="rho_scale must lie"):
        controllers.make("idm-pf", rho_scale="2")


def test_rho_scale_and_v_des_cap_reach_the_closed_loop(shared_data):
    from sumo_pf.data.readers import read

    tracks = read(shared_data / "commonroad" / "us101" / "USA_US101-13_1_T-1.xml")
    hist = tracks.window(37, 67)
    ids = [131, 132, 135]
    c = controllers.make("idm-pf", n_particles=64, noise="ar1", rho_scale="0.5", v_des_cap="0")
    c.prepare(hist, ids, np.random.default_rng(1))
    d = c.estimates.drivers.set_index("vehicle_id")
    np.testing.assert_allclose(c.rho, 0.5 * d.loc[ids, "rho_mean"].to_numpy())
    v_max = controllers.history_max_speed(hist, ids)
    assert np.all(np.isfinite(v_max))
    np.testing.assert_allclose(c.params.v_des, np.minimum(d.loc[ids, "v_des_mean"].to_numpy(), v_max))
    assert [c.info["params"][str(v)]["v_des"] for v in ids] == pytest.approx(list(c.params.v_des))


def test_memory_gate_keeps_memory_only_below_the_iid_sigma(shared_data):
    from sumo_pf.data.readers import read

    tracks = read(shared_data / "commonroad" / "us101" / "USA_US101-13_1_T-1.xml")
    hist = tracks.window(37, 67)
    ids = [131, 132, 135]
    with pytest.raises(InputError, match="needs noise 'ar1'"):
        controllers.make("idm-pf", noise="iid", memory_gate=1.0)
    plain = controllers.make("idm-pf", n_particles=64, noise="ar1")
    plain.prepare(hist, ids, np.random.default_rng(3))
    # a gate no sigma exceeds: the memory estimate as without a gate (same first seed)
    wide = controllers.make("idm-pf", n_particles=64, noise="ar1", memory_gate="10")
    wide.prepare(hist, ids, np.random.default_rng(3))
    np.testing.assert_array_equal(wide.params.v_des, plain.params.v_des)
    np.testing.assert_array_equal(wide.resid, plain.resid)
    assert wide.info["memory_kept"] == {str(v): True for v in ids}
    # a gate every sigma exceeds: the i.i.d. estimate's means, no memory
    shut = controllers.make("idm-pf", n_particles=64, noise="ar1", memory_gate="0")
    shut.prepare(hist, ids, np.random.default_rng(3))
    g = shut.gate_estimates.drivers.set_index("vehicle_id")
    np.testing.assert_allclose(shut.params.v_des, g.loc[ids, "v_des_mean"].to_numpy())
    assert np.all(shut.resid == 0.0) and np.all(shut.rho == 0.0)
    assert not any(shut.info["memory_kept"].values()) and not shut.gate_estimates.has_memory


def test_the_default_gates_memory_and_a_named_noise_does_not():
    rec = controllers.make("idm-pf")
    assert rec.config.noise == C.PREDICTION_NOISE and rec.memory_gate == C.PREDICTION_MEMORY_GATE
    assert controllers.make("idm-pf", noise="iid").memory_gate is None
    assert controllers.make("idm-pf", noise="ar1").memory_gate is None
    assert controllers.make("idm-pf", memory_gate="none").memory_gate is None
    assert controllers.make("idm-pf", params=["v_des", "tau"]).memory_gate is None


def test_the_gated_default_samples_reproducibly(shared_data):
    from sumo_pf.data.readers import read

    tracks = read(shared_data / "commonroad" / "us101" / "USA_US101-13_1_T-1.xml")
    hist = tracks.window(37, 67)
    c = controllers.make("idm-pf", n_particles=64, sample=True)
    c.prepare(hist, [131, 132, 135], np.random.default_rng(2))
    a, b = c.redraw(np.random.default_rng(9)), c.redraw(np.random.default_rng(9))
    np.testing.assert_array_equal(a.params.v_des, b.params.v_des)
    np.testing.assert_array_equal(a.resid, b.resid)
    assert a.sigma is not None and np.all(np.isfinite(a.sigma)) and set(a.info_gate) == {"131", "132", "135"}
