"""Recovery of drivers GENERATED IN SUMO with known parameters, behind real I-80 leaders.

tests/pf/test_estimate.py generates its synthetic drivers with the numpy twin; here SUMO
itself drives them (the issue's wording: "generated with known parameters in SUMO and then
given NGSIM-like measurement noise"). One libsumo run, one lane per driver: each follower
is an XML IDM vType written by :func:`sumo_pf.vtypes.vtype_element` with its true
parameters, behind a leader replayed exactly (moveToXY + setSpeed) from a recorded I-80
leader. SUMO's IDM has no noise term, so the stochastic IDM's acceleration noise is
injected around SUMO's own IDM: every step the follower's planned speed comes from SUMO's
car-following model (``vehicle.getFollowSpeed`` with SUMO's own leader gap), the noise
``sigma z`` is added, SUMO's clamps are applied (:func:`sumo_pf.idm.clamp_accel`, the
mirror of MSCFModel::finalizeSpeed) and SUMO integrates the step (ballistic, speed mode 0).
(Only where SUMO's IDM plans a stop inside the step, ~1% of steps in I-80 stop-and-go, the
API hides the unclipped acceleration and the numpy twin supplies it.)
The trajectories are then read back from SUMO, observed with 0.1-0.3 m position noise
(:func:`synthetic.observe`) and estimated with the shipped defaults.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from lxml import etree

from sumo_pf.data.pairs import load_pairs
from sumo_pf.models import follower as carfollowing
from sumo_pf.models import idm
from sumo_pf.sumo.network import write_network
from sumo_pf.estimation.config import default_config
from sumo_pf.estimation.pf import estimate as est
from sumo_pf.estimation.pf.model import PARAM_BOUNDS
from sumo_pf.data.tracks import lane_road
from sumo_pf.sumo.vtypes import vtype_element

from tests import helpers as syn

pytestmark = pytest.mark.usefixtures("sumo")


DT = 0.1
T = 250  # 25 s per driver, as in test_estimate.py
#: every manifest pair has >= 505 frames: two disjoint 25 s windows each (97 pairs -> 194
#: drivers). With 194 drivers a true coverage of 0.90 has a binomial SE of 0.022, so the
#: 0.85 bar sits 2.3 SE below it (97 drivers would leave only 1.6 SE).
WINDOWS = 2
LANE_W = 3.2
SEED = 11


def _leaders(shared_data: Path) -> list[dict]:
    """Leader windows in synthetic.py's format (s, v, length, s0, v0 of the recorded
    follower at the window start); duplicated recordings skipped."""
    pairs = load_pairs(shared_data / "cf_pairs" / "i80_teryzh")
    out, seen = [], set()
    for p in pairs:
        key = (round(float(p.s_l[0]), 3), round(float(p.t[0]), 1))
        if key in seen or p.n < WINDOWS * T or abs(p.dt - DT) > 1e-9:
            continue
        seen.add(key)
        for w in range(WINDOWS):
            sl = slice(w * T, (w + 1) * T)
            out.append({"s": p.s_l[sl], "v": p.v_l[sl], "length": float(p.leader_length[w * T]),
                        "s0": float(p.s_f[w * T]), "v0": float(p.v_f[w * T]),
                        "name": f"{p.name}#{w}"})
    return out


def _twin(leaders: list[dict], truth: dict[str, np.ndarray], sim_seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Follower positions and speeds (V, T) from the numpy twin, noise stream ``sim_seed``."""
    s, v, _ = carfollowing.simulate_follower(
        np.stack([l["s"] for l in leaders]), np.stack([l["v"] for l in leaders]),
        np.array([l["length"] for l in leaders])[:, None],
        np.array([l["s0"] for l in leaders]), np.array([l["v0"] for l in leaders]),
        idm.IDMParams(**{k: truth[k] for k in idm.PARAM_NAMES}), DT,
        noise=truth["sigma"], rng=np.random.default_rng(sim_seed))
    return s, v


def draw_recommended(leaders: list[dict], seed: int) -> tuple[dict[str, np.ndarray], np.ndarray, int, int]:
    """True parameters drawn as synthetic.recommended_drivers draws them (the recommended
    configuration's own prior: tau, d_min, sigma uniform on their bounds, a_max and b_pref
    at the fixed values, v_des uniform on [v_ref-2, v_ref+8] clipped to its bounds, v_ref =
    mean OBSERVED speed over the first second, iterated to a fixed point with the same
    random numbers). Returns (truth, position noise std per driver, sim seed, obs seed)."""
    cfg = default_config()
    fixed, (lo, hi), bounds = cfg.fixed_values, cfg.v_des_prior, PARAM_BOUNDS
    g = np.random.default_rng(seed)
    u, truth, r = syn.draw_recommended_truth(g, len(leaders), fixed, bounds, (0.1, 0.3))
    sim_seed, obs_seed = (int(x) for x in g.integers(2**31, size=2))
    syn.solve_v_des(leaders, truth, u, (lo, hi), bounds["v_des"], DT,
                    lambda tr: syn.observe(leaders, _twin(leaders, tr, sim_seed)[0], r, DT,
                                           np.random.default_rng(obs_seed)))
    return truth, r, sim_seed, obs_seed


def run_in_sumo(tmp: Path, leaders: list[dict], truth: dict[str, np.ndarray],
                z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drive every follower in SUMO (lane i = driver i); ``z`` (T, V) is the standard
    normal acceleration noise of step k -> k+1. Returns SUMO's positions, speeds (V, T)."""
    from sumo_pf.sumo.session import SumoSession

    V = len(leaders)
    ls = np.stack([l["s"] for l in leaders])
    lv = np.stack([l["v"] for l in leaders])
    s0 = np.array([l["s0"] for l in leaders])
    v0 = np.array([l["v0"] for l in leaders])
    road = lane_road([(i, -(V - i) * LANE_W, -(V - i - 1) * LANE_W) for i in range(V)],
                     float(min(s0.min(), ls.min())), float(ls.max()))
    net = tmp / "lanes.net.xml"
    info = write_network(road, net)
    y = -(V - np.arange(V) - 0.5) * LANE_W
    root = etree.Element("additional")
    for i in range(V):
        vtype_element(root, f"idm{i}", {k: float(truth[k][i]) for k in idm.PARAM_NAMES}, DT, 4.5, 1.8)
    add = tmp / "truth.add.xml"
    etree.ElementTree(root).write(str(add), xml_declaration=True, encoding="UTF-8")
    p = idm.IDMParams(**{k: truth[k] for k in idm.PARAM_NAMES})
    fol, lead = [f"F{i}" for i in range(V)], [f"L{i}" for i in range(V)]
    s = np.empty((V, T))
    v = np.empty((V, T))
    n_stop = 0
    crashed: set[tuple[str, str]] = set()
    with SumoSession() as ses:
        # no warnings: drivers whose drawn d_min exceeds the recorded gap brake hard at first
        ses.start(net, DT, additional_files=[add], lateral_resolution=None,
                  extra_options=["--no-warnings", "true"])
        veh = ses.libsumo.vehicle
        for i in range(V):
            lt = ses.ensure_type(f"lead{i}", leaders[i]["length"], 1.8)
            ses.add_vehicle(lead[i], lt, i, float(ls[i, 0] - info.x_start), float(lv[i, 0]))
            # SUMO refuses a departSpeed above desiredMaxSpeed: insert at it, then set v0
            ses.add_vehicle(fol[i], f"idm{i}", i, float(s0[i] - info.x_start),
                            float(min(v0[i], truth["v_des"][i])))
        ses.step()
        for i in np.flatnonzero(v0 > truth["v_des"]):
            veh.setPreviousSpeed(fol[i], float(v0[i]))
        follow, leader_of, speed = veh.getFollowSpeed, veh.getLeader, veh.getSpeed
        for k in range(T):
            s[:, k] = ses.positions(fol)[:, 0]
            v[:, k] = ses.speeds(fol)
            if k == T - 1:
                break
            planned, gap, v_lead = np.empty(V), np.empty(V), np.empty(V)
            for i in range(V):  # SUMO's IDM, with SUMO's own leader and gap (minus minGap)
                lid, gap[i] = leader_of(fol[i], 100.0)
                assert lid == lead[i], (k, fol[i], lid)
                v_lead[i] = speed(lid)
                planned[i] = follow(fol[i], v[i, k], gap[i], v_lead[i], 9.0, lid)
            a_idm = (planned - v[:, k]) / DT
            # SUMO's IDM plans max(0, v + a dt): a planned stop hides how hard it brakes,
            # which matters once noise is added; only there ask the numpy twin (equal to
            # SUMO's IDM to 1e-14, tests/test_idm_sumo.py), fed SUMO's own gap and speeds
            stop = planned <= 0.0
            if stop.any():
                ps = idm.IDMParams(**{n: truth[n][stop] for n in idm.PARAM_NAMES})
                a_np = idm.idm_accel(v[stop, k], gap[stop] + truth["d_min"][stop], v_lead[stop], ps)
                assert (a_np <= a_idm[stop] + 1e-9).all()
                a_idm[stop] = a_np
                n_stop += int(stop.sum())
            a = idm.clamp_accel(a_idm + truth["sigma"] * z[k], v[:, k], DT, p)
            ses.set_accelerations(fol, a)
            ses.move_to(lead, ls[:, k + 1], y, lv[:, k + 1])
            ses.step()
            crashed |= ses.collisions()
        assert not crashed, sorted(crashed)[:5]
    # the fallback is the exception, not the generator
    assert n_stop < 0.05 * V * T, n_stop
    return s, v


@pytest.fixture(scope="module")
def generated(shared_data: Path, tmp_path_factory):
    leaders = _leaders(shared_data)
    truth, r, sim_seed, obs_seed = draw_recommended(leaders, SEED)
    z = np.random.default_rng(sim_seed).standard_normal((T, len(leaders)))
    s, v = run_in_sumo(tmp_path_factory.mktemp("sumo_recovery"), leaders, truth, z)
    obs = syn.observe(leaders, s, r, DT, np.random.default_rng(obs_seed))
    return {"leaders": leaders, "truth": truth, "noise": r, "sim_seed": sim_seed,
            "obs_seed": obs_seed, "s": s, "v": v, "obs": obs}


def test_sumo_generator_equals_simulate_follower(generated) -> None:
    """The SUMO-driven followers are simulate_follower's with the same parameters and
    noise stream, to 1e-6 m: guards the generator (a wrong gap, timing or clamp shows up)."""
    g = generated
    leaders, truth, s, v = g["leaders"], g["truth"], g["s"], g["v"]
    assert len(leaders) >= 190
    s_twin, v_twin = _twin(leaders, truth, g["sim_seed"])
    assert np.abs(s - s_twin).max() < 1e-6
    assert np.abs(v - v_twin).max() < 1e-6
    # a real car-following run: the noise moved the drivers, nobody overlapped its leader
    gap = np.stack([l["s"] - l["length"] for l in leaders]) - s
    assert gap.min() > 0
    assert np.abs(np.diff(v, 2, axis=1)).max() > 0.01


#: filter seeds the coverage is averaged over: one seed's coverage moves by +-0.025 with the
#: seed alone (d_min over seeds 1-8: 0.835-0.887, mean 0.860), as much as the drivers' SE
FILTER_SEEDS = (0, 1, 2)


def _coverage(truth: dict[str, np.ndarray], obs) -> dict[str, float]:
    """90% interval coverage of the shipped defaults (default_config()) with the iid noise
    these SUMO drivers have (their rho is 0, a bound of the ar1 prior: no interval can hold
    it), the mean over :data:`FILTER_SEEDS`."""
    out: dict[str, float] = {}
    cfg = default_config(noise="iid")
    for seed in FILTER_SEEDS:
        fit = est.estimate_observations(obs, cfg, seed=seed)
        d = fit.drivers
        assert set(fit.param_names) == set(cfg.params) and len(d) == len(truth["tau"])
        for p in fit.param_names:
            c = float(((truth[p] >= d[f"{p}_q05"]) & (truth[p] <= d[f"{p}_q95"])).mean())
            out[p] = out.get(p, 0.0) + c / len(FILTER_SEEDS)
    return out


def test_coverage_of_90_percent_intervals_sumo_generated(generated) -> None:
    """The issue's bar: the 90% interval covers the truth for >= 85% of the SUMO-generated
    drivers, for every estimated parameter. SUMO cuts the noisy acceleration at a_max in
    ~25% of steps here (a_max 1, sigma up to 3); the EKF predicts with the moments of that
    clipped Gaussian. Measured (194 drivers, filter seed 1, before the per-block streams):
    v_des 0.90, tau 0.90, d_min 0.88, sigma 0.89; with the uncut Gaussian it was 0.74, 0.82,
    0.87, 0.84 (v_des misses 49/50 too low). With the per-block streams, seeds 1-8: v_des
    0.943-0.964, tau 0.892-0.933, d_min 0.835-0.887, sigma 0.881-0.918 (hence the mean over
    :data:`FILTER_SEEDS`)."""
    cover = _coverage(generated["truth"], generated["obs"])
    for p, c in cover.items():
        assert c >= 0.85, (p, cover)


def test_synthetic_simulate_is_the_sumo_generator(generated) -> None:
    """synthetic.simulate (the numpy generator of tests/pf/test_estimate.py) drives the same
    drivers as SUMO did, to 1e-6 m: both coverage suites use SUMO's clamps of the noisy
    acceleration, the semantics the filter models."""
    g = generated
    x, v = syn.simulate(g["leaders"], g["truth"], DT, np.random.default_rng(g["sim_seed"]))
    assert np.abs(x - g["s"]).max() < 1e-6
    assert np.abs(v - g["v"]).max() < 1e-6
    # and the a_max cap really binds (in >10% of the steps: not a corner case)
    p = idm.IDMParams(**{k: g["truth"][k] for k in idm.PARAM_NAMES})
    a = np.diff(v, axis=1) / DT
    assert (np.abs(a - p.a_max[:, None]) < 1e-9).mean() > 0.1
