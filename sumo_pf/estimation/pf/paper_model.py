"""The seed paper's filter as a state-space model (``mode="paper"``): theta = (v_des, sigma).

Every particle is propagated one step from the OBSERVED scene with a SAMPLED acceleration
and weighted by N(x_obs(t+1); x_particle(t+1), sigma dt^2), in log space (the paper's code
multiplied raw likelihoods, which underflow). The other IDM parameters are held at the
paper code's values (:data:`PAPER_FIXED`). The arithmetic runs in
:mod:`sumo_pf.estimation.pf.kernels.paper`; the numpy formulation is the test oracle
``tests/reference/pf_numpy.py``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sumo_pf.estimation.pf.kernels import paper
from sumo_pf.estimation.pf.model import RANK_QUANTUM, State, first_value, rank_key
from sumo_pf.estimation.pf.observations import Observations
from sumo_pf.estimation.pf.weights import Weights

#: the seed paper's fixed IDM constants (its code; see shared notes paper-vs-code.md)
PAPER_FIXED: dict[str, float] = {"tau": 0.2, "d_min": 0.5, "a_max": 3.0, "b_pref": 2.0}


# --------------------------------------------------------------------------- paper model
@dataclass
class PaperModel:
    """The seed paper's filter (see the module doc). ``free_road="linear"`` reproduces the
    reference code's no-leader law a = v_des - v (clamped to [-9, 3]); ``"idm"`` uses the
    IDM free-road term. Dithering moves the top ``dither_frac`` of the resampled particles
    by ANCESTOR weight (the code applied it to a random 20%: a bug)."""

    v_grid_half: float = 2.0
    v_grid_step: float = 0.5
    sigma_grid: tuple[float, float, float] = (1.0, 5.0, 0.1)
    free_road: str = "idm"
    dither_frac: float = 0.2
    dither_v: tuple[float, ...] = (-0.5, 0.0, 0.5)
    dither_sigma: tuple[float, ...] = (-0.1, 0.0, 0.1)
    sigma_floor: float = 0.1
    #: a desired speed is positive: the +-2 m/s grid around a slow vehicle's first speed and
    #: the dithering would otherwise give v_des < 0 (the published code allowed it)
    v_des_floor: float = 0.5
    param_names: tuple[str, ...] = ("v_des", "sigma")

    def __post_init__(self) -> None:
        if self.free_road not in ("idm", "linear"):
            raise ValueError(f"free_road must be 'idm' or 'linear', not {self.free_road!r}")

    def _grids(self) -> tuple[np.ndarray, np.ndarray]:
        k = int(round(self.v_grid_half / self.v_grid_step))
        lo, hi, step = self.sigma_grid
        return (np.arange(-k, k + 1) * self.v_grid_step,
                lo + step * np.arange(int(round((hi - lo) / step)) + 1))

    def fixed(self) -> dict[str, float]:
        return dict(PAPER_FIXED)

    def prior_std(self, obs: Observations) -> np.ndarray:
        vg, sg = self._grids()
        return np.array([vg.std(), sg.std()])

    def initial(self, obs: Observations, n: int, rng: np.random.Generator) -> State:
        vg, sg = self._grids()
        v0 = first_value(obs.v, obs.present)
        theta = np.empty((obs.n_vehicles, n, 2))
        theta[..., 0] = np.nan_to_num(v0)[:, None] + rng.choice(vg, size=(obs.n_vehicles, n))
        np.maximum(theta[..., 0], self.v_des_floor, out=theta[..., 0])
        theta[..., 1] = rng.choice(sg, size=(obs.n_vehicles, n))
        return State(theta=theta)

    def loglik(self, state: State, obs: Observations, t: int, rng: np.random.Generator) -> np.ndarray:
        out = np.empty(state.theta.shape[:2])  # the kernel draws the normals of the valid rows
        paper.paper_step(state.theta, obs.s[:, t], obs.v[:, t], obs.gap[:, t], obs.lead_v[:, t],
                         obs.s[:, t + 1], obs.step_valid[:, t], rng, obs.dt, PAPER_FIXED["tau"],
                         PAPER_FIXED["d_min"], PAPER_FIXED["a_max"], PAPER_FIXED["b_pref"],
                         self.free_road == "linear", out)
        return out

    def rejuvenate(self, state: State, rows: np.ndarray, ancestor_logw: np.ndarray | None,
                   rng: np.random.Generator,
                   ancestry: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Dither the top ``dither_frac`` particles (by the weight they had before
        resampling, on the :func:`rank_key` grid, ties by index) of each vehicle in
        ``rows`` by offsets from the two offset sets.
        ``ancestry`` = (resampled indices, weights before resampling), when known, lets
        the kernel rank only the distinct ancestors (same result)."""
        if rows.size == 0:
            return
        if ancestor_logw is None and ancestry is None:
            raise ValueError("rejuvenate needs ancestor_logw or ancestry")
        self._dither(state, rows, ancestor_logw, rng, ancestry)

    #: the resampling scheme of :meth:`run_window` (filter.run uses it for that scheme only)
    window_scheme = "multinomial"

    def run_window(self, state: State, weights: Weights, obs: Observations, rng: np.random.Generator,
                   every_step: bool, ess_min: float, log_ev: np.ndarray, n_res: np.ndarray) -> None:
        """filter.run's step loop for this model with multinomial resampling and the model's
        own move, in one kernel call (:func:`sumo_pf.estimation.pf.kernels.paper.paper_window`):
        the same kernels and random draws in the same order, so the same bits, without the
        Python-level calls of every step. Updates ``state``, ``weights``, ``log_ev`` and
        ``n_res`` in place."""
        V, N, _ = state.theta.shape
        if obs.n_frames < 2 or V == 0:
            return
        W, ess = np.empty((V, N)), np.empty(V)
        paper.paper_window(state.theta, obs.s, obs.v, obs.gap, obs.lead_v, obs.step_valid, rng, obs.dt,
                           PAPER_FIXED["tau"], PAPER_FIXED["d_min"], PAPER_FIXED["a_max"],
                           PAPER_FIXED["b_pref"], self.free_road == "linear", bool(every_step),
                           float(ess_min), float(-np.log(N)), int(np.ceil(self.dither_frac * N)),
                           np.asarray(self.dither_v, dtype=float), np.asarray(self.dither_sigma, dtype=float),
                           1.0 / RANK_QUANTUM, float(self.sigma_floor), float(self.v_des_floor),
                           weights.logw, W, ess, log_ev, n_res)
        weights.adopt_caches(W, ess)

    def _dither(self, state: State, rows: np.ndarray, ancestor_logw: np.ndarray | None,
                rng: np.random.Generator, ancestry: tuple[np.ndarray, np.ndarray] | None) -> None:
        n = state.theta.shape[1]
        k = int(np.ceil(self.dither_frac * n))
        # one draw per particle from the product set: the two offsets are independent and
        # uniform, as two draws would make them, at half the random numbers
        v_set = np.asarray(self.dither_v, dtype=float)
        s_set = np.asarray(self.dither_sigma, dtype=float)
        c = rng.integers(0, v_set.size * s_set.size, size=(rows.size, k))
        if ancestry is not None:
            paper.paper_dither_ancestry(state.theta, np.ascontiguousarray(rows, dtype=np.int64),
                                        np.ascontiguousarray(ancestry[0], dtype=np.int64),
                                        np.ascontiguousarray(ancestry[1], dtype=float),
                                        1.0 / RANK_QUANTUM, k, v_set, s_set, c,
                                        float(self.sigma_floor), float(self.v_des_floor))
            return
        dv = v_set[c // s_set.size]
        ds = s_set[c % s_set.size]
        paper.paper_dither(state.theta, np.ascontiguousarray(rows, dtype=np.int64),
                           rank_key(ancestor_logw), k, dv, ds,
                           float(self.sigma_floor), float(self.v_des_floor))
