"""Offline least-squares IDM fits on car-following pairs (Punzo et al.'s standard calibration).

The 5 IDM parameters (v_des, tau, d_min, a_max, b_pref; delta fixed at 4) minimise the
squared error of the simulated SPACING (bumper gap) with the recorded leader replayed
(SUMO's IDM, as in :func:`sumo_pf.models.follower.simulate_follower`). scipy's bounded
trust-region-reflective least squares is local and the IDM error surface has several
minima, so it is started from the best few points of a fixed-seed random grid; every
evaluation is one call of the fused kernel :func:`sumo_pf.models.follower_kernels.follow`
(the Jacobian's 5 finite differences and the whole grid included), so a driver takes
~30 ms (a numpy loop took 1.2 s).

``fit_driver`` fits one pair, ``fit_population`` one parameter set for many drivers
(minimising the total squared spacing error). Population files are JSON:
``{"params": {...}, "source": ..., "n_drivers": ..., "rmse": ..., "method": ...}``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.optimize import least_squares

from sumo_pf.data.pairs import Pair, pair_from_tracks
from sumo_pf.errors import InputError
from sumo_pf.models import idm
from sumo_pf.models.follower import simulate_follower, spacing_error
from sumo_pf.models.follower_kernels import follow
from sumo_pf.models.idm import PARAM_NAMES, IDMParams

#: search box (SI); wide enough for congested and free-flowing I-80 drivers.
BOUNDS: dict[str, tuple[float, float]] = {
    "v_des": (1.0, 45.0), "tau": (0.1, 4.0), "d_min": (0.1, 10.0),
    "a_max": (0.1, 6.0), "b_pref": (0.1, 8.0),
}
_REL_STEP = 1e-6  # finite-difference step relative to the parameter


@dataclass(frozen=True)
class FitResult:
    """A fitted parameter set. ``rmse`` is the spacing RMSE (m) over all fitted points,
    ``rmspe`` = rmse / mean observed spacing (a fraction; Punzo et al.'s normalised
    measure), ``n`` the number of points, ``std`` an approximate standard error per
    parameter from the Jacobian at the optimum (NaN when singular)."""

    params: IDMParams
    rmse: float
    rmspe: float
    n: int
    success: bool
    message: str
    n_drivers: int = 1
    std: dict | None = None


class _Problem:
    """Many pairs padded to one (D, T) block, so any number of parameter sets can be
    simulated for all drivers in one call."""

    def __init__(self, pairs: Sequence[Pair], delta: float = 4.0) -> None:
        if not pairs:
            raise InputError("no car-following pairs to fit")
        dts = {round(p.dt, 9) for p in pairs}
        if len(dts) != 1:
            raise InputError(f"pairs have different time steps {sorted(dts)}; fit them separately")
        self.dt = pairs[0].dt
        self.delta = delta
        self.D = len(pairs)
        T = max(p.n for p in pairs)
        self.T = T
        self.mask = np.zeros((self.D, T), dtype=bool)
        ls = np.empty((self.D, T))
        self.lv = np.empty((self.D, T))
        ll = np.empty((self.D, T))
        self.obs = np.zeros((self.D, T))
        for i, p in enumerate(pairs):
            n = p.n
            self.mask[i, :n] = True
            # pad: the leader keeps driving at its last speed (never reached by the residual)
            extra = np.arange(1, T - n + 1) * p.dt * p.v_l[-1]
            ls[i] = np.r_[p.s_l, p.s_l[-1] + extra]
            self.lv[i] = np.r_[p.v_l, np.full(T - n, p.v_l[-1])]
            ll[i] = np.r_[p.leader_length, np.full(T - n, p.leader_length[-1])]
            self.obs[i, :n] = p.gap
        self.s0 = np.array([p.s_f[0] for p in pairs])
        self.v0 = np.array([p.v_f[0] for p in pairs])
        self.n = int(self.mask.sum())
        self.back = ls - ll  # the leaders' back bumpers
        self._no_noise = np.empty((0, 0))
        self.mean_obs = float(self.obs[self.mask].mean())

    def gaps(self, X: np.ndarray) -> np.ndarray:
        """Simulated gaps (M, D, T) for M parameter vectors X (M, 5): the D leaders once,
        indexed by the kernel, instead of M copies."""
        M = X.shape[0]
        K = M * self.D
        theta = np.empty((K, 7))
        theta[:, :5] = np.repeat(X, self.D, axis=0)
        theta[:, 5] = self.delta
        theta[:, 6] = 0.0
        s = np.empty((K, self.T))
        follow(self.back, self.lv, self._rows(M), np.tile(self.s0, M), np.tile(self.v0, M), theta,
               float(self.dt), float(idm.EMERGENCY_DECEL), self._no_noise, s,
               np.empty_like(s), np.empty_like(s))
        return (self.back[self._rows(M)] - s).reshape(M, self.D, self.T)

    def _rows(self, M: int) -> np.ndarray:
        return np.tile(np.arange(self.D, dtype=np.int64), M)

    def residuals(self, X: np.ndarray) -> np.ndarray:
        """(M, n) residuals sim - obs over the real (unpadded) points."""
        return (self.gaps(X) - self.obs)[:, self.mask]


def _to_pairs(data) -> list[Pair]:
    items = data if isinstance(data, (list, tuple)) else [data]
    return [p if isinstance(p, Pair) else pair_from_tracks(p) for p in items]


def _vector(p: IDMParams) -> np.ndarray:
    return np.array([float(getattr(p, k)) for k in PARAM_NAMES])


def _least_squares(problem: _Problem, seed: int, n_grid: int, n_starts: int,
                   max_nfev: int) -> FitResult:
    lo = np.array([BOUNDS[k][0] for k in PARAM_NAMES])
    hi = np.array([BOUNDS[k][1] for k in PARAM_NAMES])
    rng = np.random.default_rng(seed)
    grid = lo + (hi - lo) * rng.random((n_grid, len(PARAM_NAMES)))
    from sumo_pf.models.idm import PRESETS
    grid = np.vstack([grid] + [np.clip(_vector(PRESETS[k]), lo, hi) for k in ("default", "nlfit")])
    cost = np.sum(problem.residuals(grid) ** 2, axis=1)
    starts = grid[np.argsort(cost, kind="stable")[:n_starts]]

    cache: dict[bytes, np.ndarray] = {}

    def fun(x: np.ndarray) -> np.ndarray:
        key = x.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = problem.residuals(x[None, :])[0]
        return cache[key]

    def jac(x: np.ndarray) -> np.ndarray:
        h = _REL_STEP * np.maximum(1.0, np.abs(x))
        # step inwards at the upper bound so every probe stays feasible
        h = np.where(x + h > hi, -h, h)
        X = np.vstack([x[None, :], x + np.diag(h)])
        r = problem.residuals(X)
        cache.clear()
        cache[x.tobytes()] = r[0]
        return ((r[1:] - r[0]) / h[:, None]).T

    best = None
    for x0 in starts:
        res = least_squares(fun, x0, jac=jac, bounds=(lo, hi), method="trf", x_scale="jac",
                            max_nfev=max_nfev, ftol=1e-6, xtol=1e-6)
        if best is None or res.cost < best.cost:
            best = res
    x = best.x
    r = fun(x)
    rmse = float(np.sqrt(np.mean(r ** 2)))
    std = None
    try:
        J = jac(x)
        dof = max(1, problem.n - len(x))
        cov = np.linalg.inv(J.T @ J) * float(r @ r) / dof
        std = {k: float(np.sqrt(max(cov[i, i], 0.0))) for i, k in enumerate(PARAM_NAMES)}
    except np.linalg.LinAlgError:
        std = {k: float("nan") for k in PARAM_NAMES}
    params = IDMParams(**{k: float(x[i]) for i, k in enumerate(PARAM_NAMES)}, delta=problem.delta)
    return FitResult(params=params, rmse=rmse, rmspe=rmse / problem.mean_obs, n=problem.n,
                     success=bool(best.success), message=str(best.message),
                     n_drivers=problem.D, std=std)


def fit_driver(pair, *, seed: int = 0, n_grid: int = 64, n_starts: int = 3,
               max_nfev: int = 200, delta: float = 4.0) -> FitResult:
    """Least-squares IDM fit of one follower (a :class:`Pair` or a pair Tracks) on spacing."""
    pairs = _to_pairs(pair)
    if len(pairs) != 1:
        raise ValueError("fit_driver takes one pair; use fit_population for many")
    return _least_squares(_Problem(pairs, delta), seed, n_grid, n_starts, max_nfev)


def fit_population(pairs, *, seed: int = 0, n_grid: int = 64, n_starts: int = 3,
                   max_nfev: int = 200, delta: float = 4.0) -> FitResult:
    """One IDM parameter set minimising the total squared spacing error over all pairs."""
    return _least_squares(_Problem(_to_pairs(pairs), delta), seed, n_grid, n_starts, max_nfev)


def evaluate(pair: Pair, params: IDMParams) -> tuple[float, float]:
    """Spacing RMSE (m) and relative RMSE (fraction) of ``params`` on ``pair``."""
    s, _, _ = simulate_follower(pair.s_l, pair.v_l, pair.leader_length, pair.s_f[0],
                                pair.v_f[0], params, pair.dt)
    rmse, rel = spacing_error(pair.s_l - pair.leader_length - s[0], pair.gap)
    return float(rmse), float(rel)


def population_dict(result: FitResult, source: str, method: str) -> dict:
    return {"params": result.params.to_dict(), "source": source, "n_drivers": result.n_drivers,
            "n_points": result.n, "rmse": result.rmse, "rmspe": result.rmspe, "method": method}
