"""Simulation-based calibration of the particle filter's intervals (Talts et al. 2018).

Why: the filter's 90 % intervals were only ever checked on drivers made by the generator
(and seed) its Liu-West discount and final moves were tuned on. Here drivers with KNOWN
parameters are simulated behind REAL recorded leaders by generators written
independently of the filter's kernels (they share only the one IDM formula,
:mod:`sumo_pf.models.idm`), observed with position noise, estimated, and scored: does the
central 50 % / 90 % interval contain the truth, and where does the truth rank among the
posterior's particles (uniform if the posterior is calibrated)?

Generators (``GENERATORS``):

* ``euler``: the paper's stochastic IDM without clamps, ``a = IDM + N(0, sigma^2)``,
  SUMO's default Euler update ``v' = v + a dt``, ``x' = x + v' dt``. Only ``v' >= 0`` is
  kept (a car does not reverse); the acceleration is never clamped.
* ``ballistic``: the filter's own assumptions: the noisy acceleration clamped the way SUMO
  clamps it (:func:`sumo_pf.models.idm.clamp_accel`: a_max, the v_des cap, emergency
  braking, no reversing), ballistic update (:func:`sumo_pf.models.idm.step`).
* ``sumo``: SUMO itself (libsumo, ballistic update, the project's options): each follower is
  an IDM vType of its drawn parameters (:func:`sumo_pf.sumo.vtypes.vtype_element`) on its
  own lane behind a leader replayed exactly from the recording (moveToXY + setSpeed). Every
  step SUMO's own car-following model plans the follower's speed
  (``vehicle.getFollowSpeed`` with SUMO's own leader gap), the noise ``sigma z`` is added to
  that acceleration and commanded with ``setAcceleration`` in speed mode 0; the only clamp
  applied to the noise is no reversing (``a >= -v / dt``). So SUMO's IDM clamps its own
  plan (a planned stop, the v_des cap) but not the noise: neither the filter's model nor
  ``euler``.

Populations (``POPULATIONS``): ``prior`` = the filter's own prior (uniform on
:data:`sumo_pf.estimation.pf.model.PARAM_BOUNDS`, all six): where Bayes promises exact
coverage if the model were right; ``realistic`` = the reviewer's box (v_des from the
leader's top speed + 1 to 35 m/s, tau 0.6-2 s, d_min 1-4 m, a_max 0.6-2.5, b_pref 1-3.5,
sigma 0.05-0.4 m/s^2): a_max and b_pref NOT at the recommended configuration's fixed values.

Everything that draws takes a numpy Generator; same seed, same drivers.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from sumo_pf.data.pairs import Pair
from sumo_pf.estimation.pf.estimate import DriverEstimates, weighted_quantiles
from sumo_pf.estimation.pf.model import CLAMP, PARAM_BOUNDS
from sumo_pf.estimation.pf.observations import Observations, from_arrays
from sumo_pf.models import idm

GENERATORS: tuple[str, ...] = ("euler", "ballistic", "sumo")
POPULATIONS: tuple[str, ...] = ("prior", "realistic")
#: the reviewer's "realistic" box (issue 10); v_des's lower end is the leader's top speed + 1
REALISTIC_BOX: Mapping[str, tuple[float, float]] = {
    "v_des": (float("nan"), 35.0), "tau": (0.6, 2.0), "d_min": (1.0, 4.0),
    "a_max": (0.6, 2.5), "b_pref": (1.0, 3.5), "sigma": (0.05, 0.4)}
PARAMS: tuple[str, ...] = ("v_des", "tau", "d_min", "a_max", "b_pref", "sigma")
LEVELS: tuple[float, ...] = (0.5, 0.9)
LANE_W = 3.2


@dataclass(frozen=True)
class LeaderWindow:
    """A recorded leader over one window, with the recorded follower's initial state."""

    name: str
    s: np.ndarray  # (T,) leader front (m)
    v: np.ndarray  # (T,)
    length: float
    s0: float  # the recorded follower's front and speed at the window start
    v0: float


def leader_windows(pairs: Sequence[Pair], n_frames: int, n: int,
                   rng: np.random.Generator) -> list[LeaderWindow]:
    """``n`` windows of ``n_frames`` frames from the pairs long enough for them: pair i
    (cycled over a shuffled order, so every long-enough pair is used before any repeats)
    at a random offset."""
    ok = [p for p in pairs if p.n >= n_frames]
    if not ok:
        raise ValueError(f"no pair has {n_frames} frames")
    order = rng.permutation(len(ok))
    out = []
    for i in range(n):
        p = ok[int(order[i % len(ok)])]
        a = int(rng.integers(0, p.n - n_frames + 1))
        sl = slice(a, a + n_frames)
        out.append(LeaderWindow(name=f"{p.name}@{a}", s=p.s_l[sl].copy(), v=p.v_l[sl].copy(),
                                length=float(p.leader_length[a]), s0=float(p.s_f[a]),
                                v0=float(p.v_f[a])))
    return out


def draw_drivers(population: str, leaders: Sequence[LeaderWindow],
                 rng: np.random.Generator) -> dict[str, np.ndarray]:
    """True parameters (V,) per name for ``population`` (see the module doc)."""
    V = len(leaders)
    if population == "prior":
        return {p: rng.uniform(*PARAM_BOUNDS[p], V) for p in PARAMS}
    if population == "realistic":
        top = np.array([float(np.max(l.v)) for l in leaders]) + 1.0
        out = {}
        for p in PARAMS:
            lo, hi = REALISTIC_BOX[p]
            lo_v = np.minimum(top, hi - 1.0) if p == "v_des" else lo
            out[p] = lo_v + rng.random(V) * (hi - lo_v)
        return out
    raise ValueError(f"population must be one of {POPULATIONS}, not {population!r}")


def _stack(leaders: Sequence[LeaderWindow]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return (np.stack([l.s for l in leaders]), np.stack([l.v for l in leaders]),
            np.array([l.length for l in leaders]))


def _params(truth: Mapping[str, np.ndarray]) -> idm.IDMParams:
    return idm.IDMParams(**{k: np.asarray(truth[k], dtype=float) for k in idm.PARAM_NAMES})


def _start(leaders: Sequence[LeaderWindow], truth: Mapping[str, np.ndarray]):  # type: ignore[no-untyped-def]
    """What both numpy generators start from: the leaders' arrays, the drivers' IDM and
    sigma, the follower positions (V, T) with the first column set, the first speeds."""
    ls, lv, ll = _stack(leaders)
    x = np.empty(ls.shape)
    x[:, 0] = [l.s0 for l in leaders]
    v = np.array([l.v0 for l in leaders], dtype=float)
    return ls, lv, ll, _params(truth), np.asarray(truth["sigma"], dtype=float), x, v


def simulate_euler(leaders: Sequence[LeaderWindow], truth: Mapping[str, np.ndarray], dt: float,
                   z: np.ndarray) -> np.ndarray:
    """True follower positions (V, T): unclamped stochastic IDM, Euler update; ``z``
    (V, T-1) the standard normal noise of each step."""
    ls, lv, ll, p, sig, x, v = _start(leaders, truth)
    for t in range(x.shape[1] - 1):
        a = idm.idm_accel(v, ls[:, t] - ll - x[:, t], lv[:, t], p) + sig * z[:, t]
        v = np.maximum(0.0, v + a * dt)
        x[:, t + 1] = x[:, t] + v * dt
    return x


def simulate_ballistic(leaders: Sequence[LeaderWindow], truth: Mapping[str, np.ndarray],
                       dt: float, z: np.ndarray) -> np.ndarray:
    """True follower positions (V, T): SUMO's clamps of the noisy IDM, ballistic update."""
    ls, lv, ll, p, sig, x, v = _start(leaders, truth)
    for t in range(x.shape[1] - 1):
        a = idm.idm_accel(v, ls[:, t] - ll - x[:, t], lv[:, t], p) + sig * z[:, t]
        a = idm.clamp_accel(a, v, dt, p)
        x[:, t + 1], v = idm.step(x[:, t], v, a, dt)
    return x


def simulate_sumo(leaders: Sequence[LeaderWindow], truth: Mapping[str, np.ndarray], dt: float,
                  z: np.ndarray, workdir: str | Path) -> np.ndarray:
    """True follower positions (V, T) driven by SUMO (see the module doc); ``workdir``
    receives the network and the vType file. Runs libsumo in this process."""
    from lxml import etree

    from sumo_pf.data.tracks import lane_road
    from sumo_pf.sumo.network import write_network
    from sumo_pf.sumo.session import SumoSession
    from sumo_pf.sumo.vtypes import vtype_element

    ls, lv, _ = _stack(leaders)
    V, T = ls.shape
    s0 = np.array([l.s0 for l in leaders])
    v0 = np.array([l.v0 for l in leaders])
    v_des = np.asarray(truth["v_des"], dtype=float)
    sig = np.asarray(truth["sigma"], dtype=float)
    work = Path(workdir)
    road = lane_road([(i, -(V - i) * LANE_W, -(V - i - 1) * LANE_W) for i in range(V)],
                     float(min(s0.min(), ls.min())) - 10.0, float(ls.max()) + 50.0)
    net = work / "lanes.net.xml"
    info = write_network(road, net)
    y = -(V - np.arange(V) - 0.5) * LANE_W
    root = etree.Element("additional")
    for i in range(V):
        vtype_element(root, f"idm{i}", {k: float(truth[k][i]) for k in idm.PARAM_NAMES}, dt, 4.5, 1.8)
    add = work / "truth.add.xml"
    etree.ElementTree(root).write(str(add), xml_declaration=True, encoding="UTF-8")
    fol, lead = [f"F{i}" for i in range(V)], [f"L{i}" for i in range(V)]
    x = np.empty((V, T))
    with SumoSession() as ses:
        ses.start(net, dt, additional_files=[add], lateral_resolution=None,
                  extra_options=["--no-warnings", "true"])
        veh = ses.libsumo.vehicle
        for i in range(V):
            lt = ses.ensure_type(f"lead{i}", leaders[i].length, 1.8)
            ses.add_vehicle(lead[i], lt, i, float(ls[i, 0] - info.x_start), float(lv[i, 0]))
            # SUMO refuses a departSpeed above desiredMaxSpeed: insert at it, then set v0
            ses.add_vehicle(fol[i], f"idm{i}", i, float(s0[i] - info.x_start),
                            float(min(v0[i], v_des[i])))
        ses.step()
        for i in np.flatnonzero(v0 > v_des):
            veh.setPreviousSpeed(fol[i], float(v0[i]))
        follow, leader_of, speed = veh.getFollowSpeed, veh.getLeader, veh.getSpeed
        for k in range(T):
            x[:, k] = ses.positions(fol)[:, 0]
            v = ses.speeds(fol)
            if k == T - 1:
                break
            planned = np.empty(V)
            for i in range(V):  # SUMO's IDM with SUMO's own leader gap (minus minGap)
                lid, gap = leader_of(fol[i], 1000.0)
                if lid:
                    planned[i] = follow(fol[i], v[i], gap, speed(lid), 9.0, lid)
                else:  # overtaken the leader's replay (a collision): free road
                    planned[i] = follow(fol[i], v[i], 1e6, v_des[i], 9.0, "")
            a = (planned - v) / dt + sig * z[:, k]
            ses.set_accelerations(fol, np.maximum(a, -v / dt))
            ses.move_to(lead, ls[:, k + 1], y, lv[:, k + 1])
            ses.step()
    return x  # SUMO x = s (DESIGN.md: the frame)


def simulate(generator: str, leaders: Sequence[LeaderWindow], truth: Mapping[str, np.ndarray],
             dt: float, rng: np.random.Generator, workdir: str | Path | None = None) -> np.ndarray:
    """True follower positions (V, T) from ``generator``; the noise is drawn from ``rng``
    the same way for every generator (so they differ only in their dynamics)."""
    V, T = len(leaders), len(leaders[0].s)
    z = rng.standard_normal((V, T - 1))
    if generator == "euler":
        return simulate_euler(leaders, truth, dt, z)
    if generator == "ballistic":
        return simulate_ballistic(leaders, truth, dt, z)
    if generator == "sumo":
        if workdir is None:
            raise ValueError("the sumo generator needs a workdir")
        return simulate_sumo(leaders, truth, dt, z, workdir)
    raise ValueError(f"generator must be one of {GENERATORS}, not {generator!r}")


def observe(leaders: Sequence[LeaderWindow], x: np.ndarray, noise: float, dt: float,
            rng: np.random.Generator) -> Observations:
    """Positions + N(0, noise^2); speed = backward difference of the noisy positions (as
    NGSIM derives it), floored at 0; the leader as recorded."""
    s = x + noise * rng.standard_normal(x.shape)
    v = np.empty_like(s)
    v[:, 1:] = np.diff(s, axis=1) / dt
    v[:, 0] = v[:, 1]
    ls, lv, ll = _stack(leaders)
    return from_arrays(s, np.maximum(v, 0.0), dt, lead_s=ls, lead_v=lv, lead_length=ll[:, None])


# --------------------------------------------------------------------------- scoring
def score(truth: Mapping[str, np.ndarray], fit: DriverEstimates, rng: np.random.Generator,
          levels: Sequence[float] = LEVELS, n_rank: int = 99) -> dict[str, dict[str, np.ndarray]]:
    """Per estimated parameter: ``cover<L>`` (V,) bool, the central L interval the
    drivers table reports (:meth:`DriverEstimates.interval`) contains the truth;
    ``cover<L>_raw`` the same for the particles' own quantiles; ``rank`` (V,) int, the number of ``n_rank``
    posterior draws (by weight) below the truth (uniform on 0..n_rank if calibrated);
    ``width<L>`` (V,) the interval's width. Only the parameters the truth has are scored
    (the generators draw no AR(1) rho; :func:`absent_truth` names the others)."""
    theta, W = fit.theta, fit.weights
    V = theta.shape[0]
    qs = [q for L in levels for q in (0.5 - L / 2, 0.5 + L / 2)]
    quant = weighted_quantiles(theta, W, qs)  # (Q, V, P) the particles' own
    rep = [fit.interval(L) for L in levels]  # what the drivers table reports
    cdf = np.cumsum(W, axis=1)
    cdf /= cdf[:, -1:]
    draws = np.empty((V, n_rank), dtype=np.int64)
    for i in range(V):
        draws[i] = np.minimum(np.searchsorted(cdf[i], rng.random(n_rank)), W.shape[1] - 1)
    out: dict[str, dict[str, np.ndarray]] = {}
    for k, p in enumerate(fit.param_names):
        if p not in truth:  # e.g. rho of an ar1 fit, the clamp indicator: see absent_truth
            continue
        t = np.asarray(truth[p], dtype=float)[:V]
        d: dict[str, np.ndarray] = {}
        for j, L in enumerate(levels):
            lo, hi = rep[j][0][:, k], rep[j][1][:, k]
            d[f"cover{int(round(L * 100))}"] = (t >= lo) & (t <= hi)
            d[f"width{int(round(L * 100))}"] = hi - lo
            lo, hi = quant[2 * j, :, k], quant[2 * j + 1, :, k]
            d[f"cover{int(round(L * 100))}_raw"] = (t >= lo) & (t <= hi)
        samp = np.take_along_axis(theta[:, :, k], draws, axis=1)
        # ties (a resampled cloud repeats values) are broken at random, as Talts et al. do
        below = (samp < t[:, None]).sum(axis=1)
        ties = (samp == t[:, None]).sum(axis=1)
        d["rank"] = below + np.floor(rng.random(V) * (ties + 1)).astype(np.int64)
        d["ok"] = fit.has_posterior.copy()
        out[p] = d
    return out


def absent_truth(truth: Mapping[str, np.ndarray], fit: DriverEstimates) -> list[str]:
    """The estimated parameters the truth does not have (not scored by :func:`score`)."""
    return [p for p in fit.param_names if p not in truth]


#: the truth of the latent clamp indicator (``likelihood="auto"``) per generator: only
#: ``ballistic`` clips the noisy acceleration at a_max and the v_des cap
CLAMPED_TRUTH: Mapping[str, float] = {"euler": 0.0, "ballistic": 1.0, "sumo": 0.0}


def clamp_posterior(fit: DriverEstimates) -> np.ndarray | None:
    """(V,) each driver's posterior P(clamped) (``clamp_mean`` of the drivers table), or
    None when the fit has no clamp indicator."""
    if CLAMP not in fit.param_names:
        return None
    return fit.drivers[f"{CLAMP}_mean"].to_numpy(dtype=float)


def wilson(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval (95 % by default) of a binomial proportion k / n."""
    if n == 0:
        return (float("nan"), float("nan"))
    ph = k / n
    den = 1.0 + z * z / n
    c = (ph + z * z / (2 * n)) / den
    h = z * math.sqrt(ph * (1 - ph) / n + z * z / (4 * n * n)) / den
    return (max(0.0, c - h), min(1.0, c + h))


def rank_chi2(ranks: np.ndarray, n_rank: int = 99, bins: int = 10) -> tuple[float, float]:
    """Chi-square statistic of the rank histogram against uniform (``bins`` equal bins of
    0..n_rank) and its p-value (bins - 1 degrees of freedom)."""
    from scipy.stats import chi2

    r = np.asarray(ranks)
    if r.size == 0:
        return (float("nan"), float("nan"))
    counts = np.bincount(np.minimum(r * bins // (n_rank + 1), bins - 1), minlength=bins)
    e = r.size / bins
    stat = float(((counts - e) ** 2 / e).sum())
    return stat, float(chi2.sf(stat, bins - 1))


def prior_coverage_floor(fit: DriverEstimates, level: float = 0.9) -> dict[str, np.ndarray]:
    """Per parameter, the interval width relative to the prior's central ``level`` width,
    (V,): below 1 means the posterior claims more than the prior (fine when the data
    identify the parameter; the check for an UNIDENTIFIED one)."""
    out = {}
    for k, p in enumerate(fit.param_names):
        if p not in PARAM_BOUNDS:  # rho, the clamp indicator: no IDM prior width
            continue
        lo, hi = PARAM_BOUNDS[p]
        q = weighted_quantiles(fit.theta[:, :, k:k + 1], fit.weights,
                               (0.5 - level / 2, 0.5 + level / 2))[:, :, 0]
        out[p] = (q[1] - q[0]) / (level * (hi - lo))
    return out


def clearly_off(covered: np.ndarray, level: float = 0.9, tol: float = 0.05) -> bool:
    """True when the 95 % Wilson interval of the coverage ``covered`` (bool array) lies
    wholly outside [level - tol, level + tol]: miscalibration that is not sampling noise
    (the calibration test's verdict)."""
    c = np.asarray(covered, dtype=bool)
    lo, hi = wilson(int(c.sum()), int(c.size))
    return bool(hi < level - tol or lo > level + tol)
