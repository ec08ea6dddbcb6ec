"""A follower behind its recorded leader: the standard car-following simulation.

Calibration (:mod:`sumo_pf.estimation.calibration`), validation and the calibration table all need the same thing:
replay the leader exactly as recorded, let the follower drive by the IDM from its observed
initial state, and compare the simulated bumper-to-bumper gap with the observed one
(Punzo et al.: calibrate and judge on SPACING, not speed). The simulation is SUMO's
(``idm.idm_accel`` + ``idm.clamp_accel`` + ``idm.step``, ballistic) in the fused kernel
:func:`sumo_pf.models.follower_kernels.follow`, over K drivers / parameter sets at once so
a least-squares Jacobian or a whole population is one call. The pairs themselves are
:class:`sumo_pf.data.pairs.Pair`.

Timing convention (the one SUMO has, measured in tests/test_idm_sumo.py): during the step
``k -> k+1`` the follower sees the leader's recorded position and speed at frame ``k``.
"""
from __future__ import annotations

from typing import Callable, Iterable, Mapping

import numpy as np
import pandas as pd

from sumo_pf.data.pairs import Pair, pair_from_tracks
from sumo_pf.models import idm
from sumo_pf.models.follower_kernels import follow
from sumo_pf.models.idm import IDMParams


def split_halves(pair: Pair) -> tuple[Pair, Pair]:
    """First and second half of a pair in time (calibrate on one, validate on the other);
    the second half starts at the observed state of its first frame."""
    if not isinstance(pair, Pair):
        pair = pair_from_tracks(pair)
    h = pair.n // 2
    return pair.slice(0, h), pair.slice(h, pair.n)


def _as_2d(x: np.ndarray | float, k: int, t: int) -> np.ndarray:
    """Broadcast a scalar, (T,) or (K, T) array to (K, T) without copying."""
    x = np.asarray(x, dtype=float)
    return np.broadcast_to(x.reshape(1, -1) if x.ndim < 2 else x, (k, t))


def _params_column(p: IDMParams) -> IDMParams:
    """Parameters as (K, 1) columns so they broadcast against (K,) state vectors."""
    return IDMParams(**{k: np.asarray(v, dtype=float).reshape(-1) for k, v in p.to_dict().items()})


def simulate_follower(leader_s: np.ndarray, leader_v: np.ndarray, leader_length: np.ndarray | float,
                      s0: np.ndarray | float, v0: np.ndarray | float, params: IDMParams, dt: float,
                      noise: np.ndarray | float | None = None,
                      rng: np.random.Generator | None = None,
                      emergency_decel: float = idm.EMERGENCY_DECEL
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Simulate K followers behind recorded leaders; returns ``(s, v, a)``, each (K, T).

    ``leader_s``/``leader_v``/``leader_length`` are (T,) (one leader for all K) or (K, T);
    ``s0``, ``v0`` and every field of ``params`` are scalars or (K,). ``a[:, k]`` is the
    acceleration realised over step ``k -> k+1`` (SUMO's clamps included), ``s[:, 0] = s0``.
    ``noise`` (m/s^2, scalar or (K,)) adds Gaussian acceleration noise before the clamp
    (stochastic IDM); it needs ``rng`` so that runs are reproducible.
    """
    leader_s = np.asarray(leader_s, dtype=float)
    T = leader_s.shape[-1]
    p = _params_column(params)
    k_sizes = [np.size(s0), np.size(v0), *(np.size(v) for v in p.to_dict().values())]
    if leader_s.ndim == 2:
        k_sizes.append(leader_s.shape[0])
    if noise is not None:
        k_sizes.append(np.size(noise))
    K = max(k_sizes)
    lv = _as_2d(leader_v, K, T)
    # subtract before broadcasting: one leader for all K stays one row (stride 0)
    back = _as_2d(leader_s - np.asarray(leader_length, dtype=float), K, T)
    if noise is not None and rng is None:
        raise ValueError("noise needs an rng (numpy Generator) for reproducible runs")
    sig = None if noise is None else np.broadcast_to(np.asarray(noise, dtype=float), (K,))
    s = np.empty((K, T))
    v = np.empty((K, T))
    a = np.empty((K, T))
    _follow_fused(back, lv, s0, v0, p, sig, rng, dt, emergency_decel, s, v, a)
    return s, v, a


def _leader_rows(back: np.ndarray, lv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The distinct leader rows of broadcast (K, T) views: one row when every follower has
    the same leader (stride 0), so the kernel never gets K copies of one leader."""
    K = back.shape[0]
    if back.strides[0] == 0 and lv.strides[0] == 0:
        return back[:1], lv[:1], np.zeros(K, dtype=np.int64)
    return back, lv, np.arange(K, dtype=np.int64)


def _follow_fused(back: np.ndarray, lv: np.ndarray, s0, v0, p: IDMParams, sig, rng,
                  dt: float, emergency_decel: float, s: np.ndarray, v: np.ndarray,
                  a: np.ndarray) -> None:
    """simulate_follower's time loop in the numba kernel (the numpy loop's operations in
    its order; the noise is drawn up front as (T, K), the same stream as T draws of K)."""
    K, T = s.shape
    lb, lvv, row = _leader_rows(back, lv)
    theta = np.empty((K, 7))
    for j, name in enumerate((*idm.PARAM_NAMES, "delta")):
        theta[:, j] = np.broadcast_to(getattr(p, name), (K,))
    theta[:, 6] = 0.0 if sig is None else sig
    z = np.empty((0, 0)) if sig is None else rng.standard_normal((T, K))
    follow(np.ascontiguousarray(lb), np.ascontiguousarray(lvv), row,
           np.ascontiguousarray(np.broadcast_to(np.asarray(s0, dtype=float), (K,))),
           np.ascontiguousarray(np.broadcast_to(np.asarray(v0, dtype=float), (K,))),
           theta, float(dt), float(emergency_decel), z, s, v, a)


def simulate_pair(pair: Pair, params: IDMParams, **kw) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`simulate_follower` from the pair's observed initial state."""
    return simulate_follower(pair.s_l, pair.v_l, pair.leader_length, pair.s_f[0], pair.v_f[0],
                             params, pair.dt, **kw)


def spacing_error(sim_gap: np.ndarray, obs_gap: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Spacing RMSE (m) over the last axis and RMSE / mean observed spacing (a fraction;
    Punzo et al.'s normalised measure). Broadcasts: sim (K, T) against obs (T,)."""
    err = np.asarray(sim_gap, dtype=float) - np.asarray(obs_gap, dtype=float)
    rmse = np.sqrt(np.mean(err ** 2, axis=-1))
    return rmse, rmse / np.mean(np.asarray(obs_gap, dtype=float), axis=-1)


Estimator = Callable[[Pair], IDMParams]


def calibration_table(pairs: Iterable[Pair], estimators: Mapping[str, Estimator],
                      per_driver: bool = False) -> pd.DataFrame:
    """Calibrate on each pair's first half, validate on its second half.

    Each estimator maps a first-half :class:`Pair` to :class:`IDMParams` (a preset, a
    per-driver fit, a population fit, the particle filter's estimate ...). The follower is
    then simulated over the second half from its observed state there, behind the recorded
    leader. Returns, per estimator, the median and mean over drivers of the spacing RMSE
    (m) and of the relative RMSE (%); with ``per_driver`` the long table instead.
    """
    rows = []
    for pair in pairs:
        first, second = split_halves(pair)
        for name, est in estimators.items():
            params = est(first)
            s, _, _ = simulate_pair(second, params)
            rmse, rel = spacing_error(second.s_l - second.leader_length - s[0], second.gap)
            rows.append({"pair": pair.name, "estimator": name, "n": second.n,
                         "rmse_m": float(rmse), "rel_rmse_pct": 100.0 * float(rel)})
    long = pd.DataFrame(rows, columns=["pair", "estimator", "n", "rmse_m", "rel_rmse_pct"])
    if per_driver:
        return long
    g = long.groupby("estimator", sort=False)
    return pd.DataFrame({
        "n_drivers": g.size(),
        "rmse_median_m": g["rmse_m"].median(), "rmse_mean_m": g["rmse_m"].mean(),
        "rel_rmse_median_pct": g["rel_rmse_pct"].median(), "rel_rmse_mean_pct": g["rel_rmse_pct"].mean(),
    }).reset_index()
