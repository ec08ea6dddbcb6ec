"""Synthetic drivers with KNOWN parameters behind REAL recorded leaders (NGSIM I-80 pairs).

The follower is generated with the stochastic IDM of :mod:`sumo_pf.idm` (SUMO's ballistic
update and SUMO's clamps of the noisy acceleration, :func:`sumo_pf.idm.clamp_accel` with the
driver's parameters: a <= a_max, the v_des cap, emergency braking, no reversing), starting from the recorded follower's initial gap and speed; NGSIM-like
position noise is then added and the speed re-derived from the noisy positions, as NGSIM's
own speeds are.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from sumo_pf.models import idm
from sumo_pf.estimation.pf import observations

FT = 0.3048
PAIRS = Path("cf_pairs") / "i80_teryzh" / "train"

#: the box the true parameters are drawn from (inside the default mode's prior bounds)
TRUTH_BOX: dict[str, tuple[float, float]] = {
    "v_des": (14.0, 30.0), "tau": (0.8, 2.0), "d_min": (1.0, 4.0),
    "a_max": (0.8, 2.5), "b_pref": (1.0, 3.0), "sigma": (0.1, 0.5),
}


def load_leaders(shared_data: Path, n: int, n_frames: int) -> list[dict[str, np.ndarray]]:
    """``n`` distinct real leader trajectories (m, m/s) of ``n_frames`` frames at 10 Hz,
    with the recorded follower's initial state. Duplicated files are skipped."""
    out, seen = [], set()
    for f in sorted((shared_data / PAIRS).glob("*.csv")):
        d = pd.read_csv(f)
        if len(d) < n_frames:
            continue
        key = (round(float(d["x_leader"].iloc[0]), 3), round(float(d["t"].iloc[0]), 1))
        if key in seen:
            continue
        seen.add(key)
        d = d.iloc[:n_frames]
        out.append({"s": d["x_leader"].to_numpy() * FT, "v": d["v_leader"].to_numpy() * FT,
                    "length": float(d["leader_length"].iloc[0]) * FT,
                    "s0": float(d["x_follower"].iloc[0]) * FT,
                    "v0": float(d["v_follower"].iloc[0]) * FT, "name": f.name})
        if len(out) == n:
            break
    return out


def draw_truth(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {k: rng.uniform(lo, hi, n) for k, (lo, hi) in TRUTH_BOX.items()}


def simulate(leaders: list[dict[str, np.ndarray]], truth: dict[str, np.ndarray], dt: float,
             rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """True follower positions and speeds (V, T), all drivers at once."""
    ls = np.stack([l["s"] for l in leaders])
    lv = np.stack([l["v"] for l in leaders])
    ll = np.array([l["length"] for l in leaders])
    V, T = ls.shape
    p = idm.IDMParams(**{k: truth[k] for k in idm.PARAM_NAMES})
    x = np.empty((V, T))
    v = np.empty((V, T))
    x[:, 0] = [l["s0"] for l in leaders]
    v[:, 0] = [l["v0"] for l in leaders]
    for t in range(T - 1):
        gap = ls[:, t] - ll - x[:, t]
        a = idm.idm_accel(v[:, t], gap, lv[:, t], p) + truth["sigma"] * rng.standard_normal(V)
        a = idm.clamp_accel(a, v[:, t], dt, p)  # SUMO's clamps: a_max, v_des cap, -9, v' >= 0
        x[:, t + 1], v[:, t + 1] = idm.step(x[:, t], v[:, t], a, dt)
    return x, v


def observe(leaders: list[dict[str, np.ndarray]], x: np.ndarray, noise: np.ndarray | float,
            dt: float, rng: np.random.Generator) -> observations.Observations:
    """Noisy observations: positions + N(0, noise^2) (noise per driver), speed from the
    backward difference of the noisy positions, leader as recorded."""
    V, T = x.shape
    r = np.broadcast_to(np.asarray(noise, dtype=float), (V,))[:, None]
    s = x + r * rng.standard_normal(x.shape)
    v = np.empty_like(s)
    v[:, 1:] = np.diff(s, axis=1) / dt
    v[:, 0] = v[:, 1]
    v = np.maximum(v, 0.0)
    return observations.from_arrays(
        s, v, dt, lead_s=np.stack([l["s"] for l in leaders]),
        lead_v=np.stack([l["v"] for l in leaders]),
        lead_length=np.array([l["length"] for l in leaders])[:, None])


def recommended_drivers(leaders: list[dict[str, np.ndarray]], seed: int, dt: float,
                        v_des_prior: tuple[float, float], fixed: dict[str, float],
                        bounds: dict[str, tuple[float, float]],
                        noise: tuple[float, float] = (0.1, 0.3)):
    """Drivers drawn from the recommended configuration's OWN prior: tau, d_min, sigma
    uniform on their bounds, a_max and b_pref at their fixed values, and v_des uniform on
    [v_ref + lo, v_ref + hi] CLIPPED to its bounds (the model's prior box; a clipped draw
    would put a point mass on the bound that no 90% interval can cover) where v_ref is the vehicle's mean OBSERVED speed over its first
    second. v_ref depends (weakly) on v_des, so the draw is iterated to a fixed point with
    the same random numbers (converges in a few rounds). Returns (truth, observations)."""
    g = np.random.default_rng(seed)
    u, truth, r = draw_recommended_truth(g, len(leaders), fixed, bounds, noise)
    sim_seed = int(g.integers(2**31))

    def observed(truth: dict[str, np.ndarray]):
        rs = np.random.default_rng(sim_seed)
        x, _ = simulate(leaders, truth, dt, rs)
        return observe(leaders, x, r, dt, rs)

    return truth, solve_v_des(leaders, truth, u, v_des_prior, bounds["v_des"], dt, observed)


def draw_recommended_truth(g: np.random.Generator, V: int, fixed: dict[str, float],
                           bounds: dict[str, tuple[float, float]], noise: tuple[float, float]):
    """(u, truth without v_des, position noise std per driver), drawn from ``g`` in a fixed
    order: u for v_des, then tau, d_min, sigma, then the noise std."""
    u = g.random(V)
    truth = {"tau": g.uniform(*bounds["tau"], V), "d_min": g.uniform(*bounds["d_min"], V),
             "sigma": g.uniform(*bounds["sigma"], V),
             "a_max": np.full(V, float(fixed["a_max"])), "b_pref": np.full(V, float(fixed["b_pref"]))}
    return u, truth, g.uniform(*noise, V)


def solve_v_des(leaders, truth: dict[str, np.ndarray], u: np.ndarray, v_des_prior: tuple[float, float],
                v_des_bounds: tuple[float, float], dt: float, observed):
    """Set ``truth["v_des"]`` = uniform ``u`` on [v_ref + lo, v_ref + hi] clipped to its
    bounds, where v_ref is the mean OBSERVED speed over the first second, iterating to a
    fixed point (``observed(truth)`` must reuse the same random numbers). Returns the
    observations of the final truth."""
    v_ref = np.array([l["v0"] for l in leaders])
    lo, hi = v_des_prior
    for _ in range(10):
        a, b = (np.clip(v_ref + e, *v_des_bounds) for e in (lo, hi))
        truth["v_des"] = a + u * (b - a)
        obs = observed(truth)
        new = np.nanmean(obs.v[:, : int(round(1.0 / dt))], axis=1)
        if np.allclose(new, v_ref, atol=1e-9, rtol=0.0):
            break
        v_ref = new
    return obs
