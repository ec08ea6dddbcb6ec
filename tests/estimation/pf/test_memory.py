"""Driver memory: the AR(1) acceleration-noise mode (``FilterConfig.noise="ar1"``), in the
filter (rho recovered, rho = 0 is the iid model, iid untouched) and in the closed-loop
controller (the t0 deviation carried forward), and the settings it refuses."""
from __future__ import annotations

import numpy as np
import pytest

from sumo_pf.errors import InputError
from sumo_pf.estimation import config as cfg_mod
from sumo_pf.estimation.config import default_config
from sumo_pf.estimation.pf import model as pf_model
from sumo_pf.estimation.pf.estimate import estimate_observations
from sumo_pf.estimation.pf.observations import from_arrays
from sumo_pf.evaluation.controllers import driver_memory
from sumo_pf.models import idm
from sumo_pf.models.controllers import ControlInput, IDMController, stack_params

DT = 0.1
TRUE = idm.IDMParams(v_des=24.0, tau=1.2, d_min=2.0, a_max=1.0, b_pref=1.5)


def _leader(K: int, T: int, v0: float = 15.0) -> tuple[np.ndarray, np.ndarray]:
    """(K, T) rear bumper and speed of a leader oscillating around v0 (a car length 5 m)."""
    t = np.arange(T) * DT
    lv = np.broadcast_to(v0 + 2.0 * np.sin(2 * np.pi * t / 15.0), (K, T)).copy()
    back = 30.0 + np.cumsum(lv * DT, axis=1)
    return back, lv


def _observed(rho: np.ndarray, T: int, seed: int, sigma: float = 0.4):
    K = rho.size
    back, lv = _leader(K, T)
    rng = np.random.default_rng(seed)
    s, v, e = pf_model.simulate_ar1(back, lv, np.zeros(K), np.full(K, 15.0), TRUE, sigma, rho, DT, rng)
    s_obs = s + 0.03 * rng.standard_normal(s.shape)
    obs = from_arrays(s_obs, np.gradient(s_obs, DT, axis=1), DT, lead_s=back + 5.0, lead_v=lv,
                      lead_length=5.0)
    return obs, e


def test_rho_recovered_on_synthetic_ar1_drivers() -> None:
    """60 s of a persistent (rho 0.9 per second) and of a nearly memoryless (0.1) driver: the
    90 % interval of rho holds each truth and the two posteriors are apart."""
    rho = np.array([0.9, 0.1])
    obs, _ = _observed(rho, 601, seed=3)
    d = estimate_observations(obs, config=default_config(noise="ar1", n_particles=300), seed=0).drivers
    assert list(d.columns[d.columns.str.startswith("rho_")]) == [
        "rho_mean", "rho_std", "rho_q05", "rho_q95", "rho_identified"]
    lo, hi, m = d["rho_q05"].to_numpy(), d["rho_q95"].to_numpy(), d["rho_mean"].to_numpy()
    assert np.all((lo <= rho) & (rho <= hi)), (lo, hi)
    assert m[0] > 0.6 and m[1] < 0.4, m
    assert np.isfinite(d["e_mean"]).all() and (d["e_std"] > 0).all()


def test_rho_zero_is_the_iid_model() -> None:
    """With rho held at 0 and no clamp within reach (plain likelihood, highway speed) the
    AR(1) EKF is the iid EKF: the same log-likelihood per particle, step by step (to the
    iid row's float32 round-off). (Within
    reach of a clamp the two differ by design: the iid kernel uses the clipped Gaussian's
    variance, the AR(1) kernel its gain squared; the priors here keep every particle's
    acceleration > 7.5 sigma from the emergency clamp.)"""
    obs, _ = _observed(np.array([0.0, 0.0, 0.0]), 41, seed=1)
    kw = dict(params=("v_des", "tau", "d_min", "sigma"), likelihood="plain", meas_std=0.05,
              bounds={"sigma": (0.05, 0.8), "v_des": (20.0, 45.0), "tau": (0.3, 1.2), "d_min": (0.5, 2.0)},
              fixed_values=dict(pf_model.FIXED_DEFAULTS, a_max=1.0, b_pref=1.5))
    iid = pf_model.KalmanIDMModel(**kw)
    ar = pf_model.KalmanIDMModel(noise="ar1", **{**kw, "bounds": {**kw["bounds"], "rho": (0.0, 1e-300)}})
    rng = np.random.default_rng(0)
    theta = iid.initial(obs, 64, rng).theta
    s_iid = iid.init_state(theta, obs)
    s_ar = ar.init_state(np.concatenate([theta, np.zeros(theta.shape[:2] + (1,))], axis=2), obs)
    total = 0.0
    for t in range(obs.n_frames - 1):
        a = iid.loglik(s_iid, obs, t, rng)
        b = ar.loglik(s_ar, obs, t, rng)
        # the iid row computes in float32 (kernels.ekf.KF), the AR(1) row in float64
        np.testing.assert_allclose(b, a, rtol=1e-4, atol=1e-4)
        total += float(np.abs(a).sum())
    assert total > 0
    # and the whole-window re-run (score) is the step loop's sum
    ll, _ = ar.score(s_ar.theta, s_ar.const, obs, np.arange(obs.n_vehicles), obs.n_frames - 2)
    ref = ar.init_state(s_ar.theta.copy(), obs)
    acc = sum(ar.loglik(ref, obs, t, rng) for t in range(obs.n_frames - 1))
    np.testing.assert_allclose(ll, acc, rtol=1e-12)


def test_iid_mode_is_untouched() -> None:
    """noise="iid" runs the model as it was before the option existed (the model built
    without the argument, the filter run by hand: the same bits); its table has no memory
    columns and its estimate no memory. The recommended configuration has memory; naming
    the parameters leaves it behind (the model's own iid noise)."""
    from sumo_pf.estimation.config import RECOMMENDED_FIXED, RECOMMENDED_PARAMS, RECOMMENDED_V_DES_PRIOR
    from sumo_pf.estimation.config import chosen_params_config
    from sumo_pf.estimation.pf import filter as pf_filter

    obs, _ = _observed(np.array([0.5, 0.5]), 31, seed=2)
    a = estimate_observations(obs, config=default_config(noise="iid", n_particles=100), seed=4)
    mdl = pf_model.KalmanIDMModel(params=RECOMMENDED_PARAMS, v_des_prior=RECOMMENDED_V_DES_PRIOR,
                                  fixed_values=dict(RECOMMENDED_FIXED))
    res = pf_filter.run(mdl, obs, 100, np.random.default_rng(4).spawn(1)[0], scheme="systematic",
                        ess_threshold=0.5, move="model", n_moves=3, final_moves=3)
    assert np.array_equal(res.state.theta, a.theta) and np.array_equal(res.weights.W, a.weights)
    assert not a.has_memory and "rho_mean" not in a.drivers and "e_mean" not in a.drivers
    with pytest.raises(InputError, match="no driver memory"):
        a.memory_for(int(a.vehicle_ids[0]))
    assert cfg_mod.NOISES == pf_model.NOISES
    # estimates (for SUMO types) keep iid; the prediction model idm-pf drives with gated
    # memory since tools/tune_prediction.py (ar1, an i.i.d. estimate beside it as the gate)
    assert default_config().noise == "iid" and default_config("paper").noise == "iid"
    assert cfg_mod.PREDICTION_NOISE == "ar1" and cfg_mod.PREDICTION_MEMORY_GATE == 1.5
    from sumo_pf.evaluation.controllers import make
    assert make("idm-pf").config.noise == cfg_mod.PREDICTION_NOISE
    assert make("idm-pf").memory_gate == cfg_mod.PREDICTION_MEMORY_GATE
    assert make("idm-pf", noise="ar1").config.noise == "ar1"
    assert make("idm-pf", noise="ar1").memory_gate is None  # named noise: no gate
    assert make("idm-pf", params=["v_des", "sigma"]).config.noise == "iid"
    assert make("idm-pf", noise="iid").config.noise == "iid"
    assert chosen_params_config(("v_des", "tau")).noise == "iid"


def _drive(ctrl: IDMController, s0: float, v0: float, back: np.ndarray, lv: np.ndarray, n: int) -> np.ndarray:
    """Commanded accelerations of one target over ``n`` steps behind a recorded leader."""
    s, v = np.array([s0]), np.array([v0])
    out = []
    for k in range(n):
        inp = ControlInput(ids=np.array([0]), v=v, gap=back[k:k + 1] - s, v_lead=lv[k:k + 1],
                           a=np.zeros(1), s=s, d=np.zeros(1), lane=np.zeros(1, dtype=np.int64),
                           length=np.full(1, 5.0), dt=DT, step=k)
        a = ctrl.accelerations(inp)
        out.append(float(a[0]))
        s, v = idm.step(s, v, a, DT)
    return np.array(out)


def _controller(obs, noise: str) -> IDMController:
    est = estimate_observations(obs, config=default_config(noise=noise, n_particles=300), seed=0)
    ctrl = IDMController()
    ctrl.params = stack_params([est.params_for(0)])
    if est.has_memory:
        ctrl.set_memory(*driver_memory(est, [0], [], {}, np.random.default_rng(0)))
    return ctrl


def test_controller_keeps_a_steady_driver_steady() -> None:
    """A driver who held 20 m/s for 3 s behind a leader at 20 m/s, 45 m ahead (an IDM
    with a 1 m/s^2 a_max would close up): with memory the first second's commanded
    accelerations stay near 0."""
    T = 31
    back = 45.0 + 20.0 * DT * np.arange(T + 20)
    lv = np.full(T + 20, 20.0)
    rng = np.random.default_rng(7)
    s = 20.0 * DT * np.arange(T) + 0.03 * rng.standard_normal(T)
    obs = from_arrays(s, np.full(T, 20.0), DT, lead_s=back[:T] + 5.0, lead_v=lv[:T], lead_length=5.0)
    a = _drive(_controller(obs, "ar1"), s[-1], 20.0, back[T - 1:], lv[T - 1:], 10)
    assert np.abs(a).max() < 0.15, a


def test_controller_keeps_an_accelerating_driver_accelerating() -> None:
    """A driver accelerating at 0.8 m/s^2 for 3 s with a far leader: the first
    commanded acceleration carries it on (the posterior's deviation at t0)."""
    T = 31
    t = DT * np.arange(T + 20)
    v = 12.0 + 0.8 * t
    sp = 12.0 * t + 0.4 * t * t
    back = sp + 80.0
    lv = np.full(T + 20, 20.0)
    rng = np.random.default_rng(8)
    obs = from_arrays(sp[:T] + 0.03 * rng.standard_normal(T), v[:T], DT, lead_s=back[:T] + 5.0,
                      lead_v=lv[:T], lead_length=5.0)
    a = _drive(_controller(obs, "ar1"), sp[T - 1], v[T - 1], back[T - 1:], lv[T - 1:], 5)
    assert abs(a[0] - 0.8) < 0.25, a


def test_controller_memory_decays_with_rho() -> None:
    """The mean path adds resid * rho^(k dt) to the IDM; sampling runs the AR(1) process
    from the same start, reproducibly, in step order only."""
    back = 200.0 + 15.0 * DT * np.arange(30)
    lv = np.full(30, 15.0)
    TRUE = idm.PRESETS["default"]  # a_max 3: the IDM's 2.8 m/s^2 here stays below the clamp
    base = IDMController(TRUE)
    base.prepare(_tracks_stub(), [0], np.random.default_rng(0))
    ref = _drive(base, 0.0, 15.0, back, lv, 20)
    mem = IDMController(TRUE)
    mem.prepare(_tracks_stub(), [0], np.random.default_rng(0))
    mem.set_memory([-0.6], [0.5])
    s, v, dev = np.zeros(1), np.full(1, 15.0), []
    for k in range(20):  # the deviation from the IDM in the state the target is in
        gap = back[k:k + 1] - s
        inp = ControlInput(ids=np.array([0]), v=v, gap=gap, v_lead=lv[k:k + 1], a=np.zeros(1),
                           s=s, d=np.zeros(1), lane=np.zeros(1, dtype=np.int64),
                           length=np.full(1, 5.0), dt=DT, step=k)
        a = mem.accelerations(inp)
        dev.append(float(a[0] - idm.idm_accel(v, gap, lv[k:k + 1], TRUE)[0]))
        s, v = idm.step(s, v, a, DT)
    k = np.arange(20)
    np.testing.assert_allclose(dev, -0.6 * 0.5 ** (k * DT), rtol=1e-9)
    runs = []
    for _ in range(2):
        c = IDMController(TRUE)
        c.prepare(_tracks_stub(), [0], np.random.default_rng(5))
        c.sigma = np.array([0.5])
        c.set_memory([-0.6], [0.9])
        runs.append(_drive(c, 0.0, 15.0, back, lv, 20))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert runs[0][0] == pytest.approx(ref[0] - 0.6)
    assert not np.allclose(runs[0][1:] - ref[1:], -0.6 * (0.9 ** DT) ** k[1:], atol=1e-3)
    with pytest.raises(RuntimeError, match="in order"):
        c.accelerations(ControlInput(ids=np.array([0]), v=np.array([15.0]), gap=np.array([50.0]),
                                     v_lead=np.array([15.0]), a=np.zeros(1), s=np.zeros(1),
                                     d=np.zeros(1), lane=np.zeros(1, dtype=np.int64),
                                     length=np.full(1, 5.0), dt=DT, step=3))
    with pytest.raises(InputError, match="rho in"):
        mem.set_memory([0.1], [1.0])


def _tracks_stub():
    """IDMController.prepare reads nothing of the history: any object will do."""
    return object()


@pytest.mark.parametrize("changes, message", [
    ({"noise": "ar2"}, "noise must be one of iid, ar1"),
    ({"params": ("v_des", "rho"), "noise": "iid"}, "needs noise='ar1'"),
    ({"noise": "ar1", "bounds": {"rho": (0.2, 1.5)}}, r"rho's bounds must lie in \[0, 1\)"),
])
def test_bad_memory_settings_are_refused(changes, message) -> None:
    obs, _ = _observed(np.array([0.5]), 11, seed=0)
    with pytest.raises(InputError, match=message):
        estimate_observations(obs, config=default_config(n_particles=10, **changes), seed=0)


def test_paper_mode_refuses_ar1() -> None:
    obs, _ = _observed(np.array([0.5]), 11, seed=0)
    with pytest.raises(InputError, match="paper mode does not use noise"):
        estimate_observations(obs, config=default_config("paper", noise="ar1"), seed=0)
