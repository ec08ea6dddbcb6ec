"""Stochastic IDM as a state-space model for the particle filter (the model, not the algorithm).

A model tells :func:`sumo_pf.estimation.pf.filter.run` three things and nothing else: the initial law
of the particles (:meth:`initial`), how one step of data re-weights them
(:meth:`loglik`, which also advances any latent state carried by a particle) and how
resampled particles are moved to keep diversity (:meth:`rejuvenate`). The driver's
acceleration is ``a = a_IDM(theta; v, gap, v_lead) + sigma * eps`` with ``eps ~ N(0, 1)`` and
the ballistic kinematics of :func:`sumo_pf.models.idm.step`. The arithmetic runs in the
fused kernels of :mod:`sumo_pf.estimation.pf.kernels`; the numpy formulation of every
method is the test oracle ``tests/reference/pf_numpy.py``.

* :class:`~sumo_pf.estimation.pf.paper_model.PaperModel` (its own module) is the seed
  paper's filter: theta = (v_des, sigma), every particle is propagated one step from the
  OBSERVED scene with a SAMPLED acceleration, and weighted by N(x_obs(t+1); x_particle(t+1),
  sigma dt^2) (evaluated in log space).
* :class:`KalmanIDMModel` (mode ``default``) treats the observed positions as noisy
  (std ``r`` per vehicle) measurements of a latent (x, v). Given theta, the latent state is
  tracked by an extended Kalman filter, so the acceleration noise is MARGINALISED, not
  sampled (Rao-Blackwellisation): the weight of a particle is the EKF predictive density of
  the next observed position, Gaussian with variance
  ``P_xx(pred) + r^2`` where ``P_xx(pred)`` contains ``(sigma dt^2/2)^2`` plus the propagated
  state uncertainty. SUMO clips the NOISY acceleration (a_max, the v_des cap, emergency
  braking, no reversing: :func:`sumo_pf.models.idm.sumo_accel_limits`), so the prediction
  uses the mean and variance of that clipped Gaussian, not (a_IDM, sigma^2). Parameters
  live in a logit-bounded space, so Liu-West kernel shrinkage keeps them inside their
  physical bounds.
* Driver memory (``noise="ar1"``, same class): the deviation ``e = a - a_IDM`` is an AR(1)
  process, ``e' = rho^dt e + sqrt(1 - rho^(2 dt)) sigma w``, with rho (the one-second
  correlation) a per-driver parameter (:data:`RHO_BOUNDS`) appended to theta. ``e`` is a
  third Kalman state per particle beside (x, v) (:mod:`.kernels.ar1`): it is linear and
  Gaussian given theta, so it is marginalised like the iid noise, and it cannot be computed
  from the observed scene instead (the acceleration of noisy positions is mostly noise).
  The filter ends with each particle's Kalman law of e at the last frame: the driver's
  current deviation, which the closed-loop controller carries forward.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from sumo_pf.estimation.pf.kernels import ar1, ekf, filter_pass, final, moves
from sumo_pf.estimation.pf.kernels.resampling import take_rows
from sumo_pf.estimation.pf.observations import Observations
from sumo_pf.estimation.pf.weights import Weights
from sumo_pf.models import idm

#: every parameter the default mode can estimate, with its prior bounds (uniform prior on
#: [lo, hi]) and the value used when it is NOT estimated. Bounds are physical: a desired
#: speed of 5-45 m/s, a time headway of 0.3-3 s, etc.
PARAM_BOUNDS: dict[str, tuple[float, float]] = {
    "v_des": (5.0, 45.0),
    "tau": (0.3, 3.0),
    "d_min": (0.5, 6.0),
    "a_max": (0.3, 4.0),
    "b_pref": (0.5, 5.0),
    "sigma": (0.05, 3.0),
}
FIXED_DEFAULTS: dict[str, float] = {**{k: float(v) for k, v in idm.PRESETS["default"].to_dict().items()
                                       if k != "delta"}, "sigma": 0.5}
ALL_PARAMS: tuple[str, ...] = ("v_des", "tau", "d_min", "a_max", "b_pref", "sigma")
#: the default model's likelihoods (:attr:`KalmanIDMModel.likelihood`)
LIKELIHOODS: tuple[str, ...] = ("clamped", "plain", "auto")
#: ``likelihood="auto"``'s latent clamp indicator: each particle carries a column ``clamp``
#: holding an auxiliary u ~ U(0, 1), and the driver's noisy acceleration is clipped at
#: SUMO's upper clamps (a_max, the v_des cap) iff u > CLAMP_THRESHOLD, so the prior
#: P(clamped) = 1 - CLAMP_THRESHOLD = CLAMP_PRIOR. Why a continuous auxiliary, not a 0/1
#: column: every move (Liu-West, the random-walk and independence sweeps) is then the
#: same move in one more dimension, and an MH move on (theta, u) is exact for the joint
#: posterior of (theta, c) (the target is piecewise constant in u; the discrete flip is a
#: move of u across the threshold, accepted with the ratio of the two likelihoods)
CLAMP: str = "clamp"
CLAMP_PRIOR: float = 0.5
CLAMP_THRESHOLD: float = 1.0 - CLAMP_PRIOR
#: the default model's acceleration-noise laws (:attr:`KalmanIDMModel.noise`)
NOISES: tuple[str, ...] = ("iid", "ar1")
#: the AR(1) noise's parameter: rho = the correlation of the driver's deviation from its
#: IDM over ONE SECOND (per step rho ** dt, so a driver's value means the same at 10 and
#: 25 Hz). Prior uniform on [0, 0.99]: from memoryless (the iid model) to a time constant
#: -1 / ln(rho) of ~100 s; the literature's human acceleration-noise correlation times
#: (Treiber, Kesting and Helbing 2006: ~20 s in their stochastic IDM; Laval et al. 2014:
#: a few seconds) lie well inside, and a flat prior lets 3 s of data say which end holds.
RHO_BOUNDS: tuple[float, float] = (0.0, 0.99)
#: what the AR(1) mode can estimate: ALL_PARAMS + rho (always estimated there)
AR1_PARAMS: tuple[str, ...] = ALL_PARAMS + ("rho",)



@dataclass
class State:
    """Particles: ``theta`` (V, N, P) plus model-private per-particle arrays (V, N)."""

    theta: np.ndarray
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    #: per-vehicle constants (V, 1) of this run (e.g. measurement variance): not resampled
    const: dict[str, np.ndarray] = field(default_factory=dict)

    def take(self, rows: np.ndarray, idx: np.ndarray) -> None:
        """Replace the particles of vehicles ``rows`` by their particles ``idx`` (R, N)."""
        r = np.ascontiguousarray(rows, dtype=np.int64)
        i = np.ascontiguousarray(idx, dtype=np.int64)
        take_rows(self.theta, r, i)
        for arr in self.extra.values():
            take_rows(arr[:, :, None], r, i)


class Model(Protocol):
    """What the filter needs from a model (see the module doc)."""

    param_names: tuple[str, ...]

    def initial(self, obs: Observations, n: int, rng: np.random.Generator) -> State: ...

    def loglik(self, state: State, obs: Observations, t: int, rng: np.random.Generator) -> np.ndarray: ...

    def rejuvenate(self, state: State, rows: np.ndarray, ancestor_logw: np.ndarray | None,
                   rng: np.random.Generator,
                   ancestry: tuple[np.ndarray, np.ndarray] | None = None) -> None: ...

    def prior_std(self, obs: Observations) -> np.ndarray: ...

    def fixed(self) -> dict[str, float]: ...


#: log weights are ranked on a grid of this step: weights within ~1e-9 of each other count
#: as tied (then ranked by index), so the 1-ulp differences between numpy's SIMD log/exp
#: and libm's (numba) cannot reorder the top-k (they did: clamped accelerations give many
#: exactly tied particles whose numpy log weights differ in the last bit by array position)
RANK_QUANTUM = 1e-9


def rank_key(logw: np.ndarray) -> np.ndarray:
    """The ranking key of log weights: rint(logw / RANK_QUANTUM), exact and identical for
    the kernels and the numpy oracle for inputs equal up to a few ulp (unless one straddles a grid point: odds
    ~1e-6 per tied group)."""
    return np.rint(np.asarray(logw, dtype=float) * (1.0 / RANK_QUANTUM))  # kernels too


def first_value(x: np.ndarray, present: np.ndarray) -> np.ndarray:
    """(V,) value of ``x`` at each row's first present frame (NaN if never present)."""
    j = np.argmax(present, axis=1)
    out = x[np.arange(x.shape[0]), j].astype(float)
    out[~present.any(axis=1)] = np.nan
    return out


def initial_speed(obs: Observations, seconds: float = 1.0) -> np.ndarray:
    """(V,) mean observed speed over each vehicle's first ``seconds`` in the window (from
    its first present frame; NaN if never present). Summed over a block of exactly those
    frames, so the bits do not depend on where in the window the vehicle appears or how
    long the window is (the online estimator sees only the vehicle's first second)."""
    j0 = np.argmax(obs.present, axis=1)
    m = int(max(1, round(seconds / obs.dt)))
    k = j0[:, None] + np.arange(m)[None, :]  # (V, m) frames j0 .. j0 + m - 1
    inside = k < obs.n_frames
    kk = np.minimum(k, obs.n_frames - 1)
    rows = np.arange(obs.n_vehicles)[:, None]
    sel = inside & obs.present[rows, kk]
    n = sel.sum(axis=1)
    tot = np.where(sel, obs.v[rows, kk], 0.0).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, tot / np.maximum(n, 1), np.nan)


# --------------------------------------------------------------------------- default model
def measurement_std(s: np.ndarray, present: np.ndarray, floor: float = 0.03) -> np.ndarray:
    """Per-vehicle position noise std from the data: the third difference of white noise
    of std r has std r sqrt(20), while a smooth trajectory's third difference (jerk dt^3)
    is ~1e-3 m at 10 Hz; a robust (MAD) std of it over the valid frames, floored at
    ``floor`` so an over-smoothed trajectory does not make the filter over-confident."""
    d3 = s[:, 3:] - 3 * s[:, 2:-1] + 3 * s[:, 1:-2] - s[:, :-3]
    ok = present[:, 3:] & present[:, 2:-1] & present[:, 1:-2] & present[:, :-3]
    d3 = np.where(ok, d3, np.nan)
    out = np.full(s.shape[0], floor)
    have = ok.sum(axis=1) >= 5
    if have.any():
        with np.errstate(all="ignore"):
            med = np.nanmedian(d3[have], axis=1)
            mad = np.nanmedian(np.abs(d3[have] - med[:, None]), axis=1)
        out[have] = np.maximum(floor, 1.4826 * mad / np.sqrt(20.0))
    return out


def _col(x: np.ndarray) -> np.ndarray:
    return x[:, None]


def _logit(p: np.ndarray) -> np.ndarray:
    return np.log(p) - np.log1p(-p)


def _expit(z: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * z))


def indicator_view(theta: np.ndarray, names: tuple[str, ...] | list[str]) -> np.ndarray:
    """``theta`` (..., P) with the clamp indicator's auxiliary column u replaced by the
    indicator it encodes, 1.0 (clamped) iff u > :data:`CLAMP_THRESHOLD`: what the drivers
    table reports (``clamp_mean`` = the posterior P(clamped)). ``theta`` itself when no
    column is the indicator."""
    names = tuple(names)
    if CLAMP not in names:
        return theta
    k = names.index(CLAMP)
    out = np.array(theta, dtype=float, copy=True)
    out[..., k] = (out[..., k] > CLAMP_THRESHOLD).astype(float)
    return out


@dataclass
class KalmanIDMModel:
    """Mode ``default``: Rao-Blackwellised stochastic IDM with measurement noise.

    ``params`` are estimated (uniform priors on :data:`PARAM_BOUNDS`); the others are fixed
    at ``fixed_values`` (default :data:`FIXED_DEFAULTS`). ``meas_std`` is the position noise
    std in m, a number or ``"auto"`` (per vehicle, :func:`measurement_std`). ``shrink``
    is Liu-West's discount delta (a = (3 delta - 1) / (2 delta)).
    """

    params: tuple[str, ...] = ALL_PARAMS
    meas_std: float | str = "auto"
    meas_floor: float = 0.03
    shrink: float = 0.8
    fixed_values: dict[str, float] = field(default_factory=lambda: dict(FIXED_DEFAULTS))
    bounds: dict[str, tuple[float, float]] = field(default_factory=lambda: dict(PARAM_BOUNDS))
    #: informative desired-speed prior (lo, hi): v_des ~ U[v_ref + lo, v_ref + hi] clipped
    #: to the bounds, v_ref = the vehicle's mean observed speed over its first second
    v_des_prior: tuple[float, float] | None = None
    #: ``"clamped"``: the noisy acceleration is clipped at SUMO's upper clamps (a_max, the
    #: v_des cap) before it moves the car (the censored likelihood); ``"plain"``: only the
    #: physical lower clamps (emergency braking, no reversing), i.e. the paper's
    #: a = IDM + N(0, sigma^2) (see docs/calibration.md for what each costs); ``"auto"``:
    #: the filter does not assume either, each particle carries its own clamp indicator
    #: (the last column, ``clamp``: :data:`CLAMP`, prior P(clamped) = :data:`CLAMP_PRIOR`)
    likelihood: str = "clamped"
    #: ``"iid"``: a = a_IDM + sigma eps, eps i.i.d. (the paper's noise); ``"ar1"``: the
    #: deviation e = a - a_IDM is an AR(1) (Ornstein-Uhlenbeck) process with stationary std
    #: sigma and one-second correlation ``rho`` (estimated per driver, appended to
    #: ``params``), carried as a third Kalman state per particle (:mod:`.kernels.ar1`)
    noise: str = "iid"

    def __post_init__(self) -> None:
        if self.likelihood not in LIKELIHOODS:
            raise ValueError(f"likelihood must be one of {', '.join(LIKELIHOODS)}, not {self.likelihood!r}")
        if self.noise not in NOISES:
            raise ValueError(f"noise must be one of {', '.join(NOISES)}, not {self.noise!r}")
        ar = self.noise == "ar1"
        auto = self.likelihood == "auto"
        names = (AR1_PARAMS if ar else ALL_PARAMS) + ((CLAMP,) if auto else ())
        if not ar and "rho" in self.params:
            raise ValueError("rho is the AR(1) noise's parameter: it needs noise='ar1'")
        if not auto and CLAMP in self.params:
            raise ValueError("clamp is the latent clamp indicator: it needs likelihood='auto'")
        bad = [p for p in self.params if p not in names]
        if bad or not self.params or len(set(self.params)) != len(self.params):
            raise ValueError(f"params must be distinct names from {', '.join(names)}; got "
                             f"{', '.join(self.params) or 'none'}")
        # canonical order, so the column order never depends on how the user spelled it
        # (the AR(1) mode always estimates rho, as the last column)
        # (likelihood "auto" always carries its clamp indicator, after them)
        self.params = tuple(p for p in names if p in self.params or (ar and p == "rho")
                            or p == CLAMP)
        # a partial override (e.g. only v_des) keeps the other defaults
        base = {**PARAM_BOUNDS, **({"rho": RHO_BOUNDS} if ar else {}),
                **({CLAMP: (0.0, 1.0)} if auto else {})}
        self.bounds = {**base, **{k: (float(v[0]), float(v[1])) for k, v in self.bounds.items()}}
        bad_b = [k for k, (lo, hi) in self.bounds.items() if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi)]
        if bad_b or set(self.bounds) - set(names):
            raise ValueError(f"bounds must map names from {', '.join(names)} to (lo, hi) with "
                             f"lo < hi; got {self.bounds!r}")
        if ar and not (0.0 <= self.bounds["rho"][0] and self.bounds["rho"][1] < 1.0):
            raise ValueError(f"rho's bounds must lie in [0, 1), got {self.bounds['rho']!r}")
        if auto and self.bounds[CLAMP] != (0.0, 1.0):
            raise ValueError(f"the clamp indicator's auxiliary lives on (0, 1), got {self.bounds[CLAMP]!r}")
        self._rcol = self.params.index("rho") if ar else -1
        self._lo = np.array([self.bounds[p][0] for p in self.params])
        self._hi = np.array([self.bounds[p][1] for p in self.params])
        # for the fused kernel: theta column of each of ALL_PARAMS and of the clamp
        # indicator (-1 = fixed value; ekf.ekf_params)
        self._cols = np.array([self.params.index(p) if p in self.params else -1
                               for p in ALL_PARAMS + (CLAMP,)], dtype=np.int64)
        self._fixed_arr = np.array([float(self.fixed_values.get(p, np.nan)) if p not in self.params
                                    else np.nan for p in ALL_PARAMS]
                                  + [1.0 if self.likelihood == "clamped" else 0.0, CLAMP_THRESHOLD])
        if self.v_des_prior is not None:
            lo, hi = (float(x) for x in self.v_des_prior)
            if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
                raise ValueError(f"v_des_prior must be (lo, hi) with lo < hi, got {self.v_des_prior!r}")
            self.v_des_prior = (lo, hi)

    @property
    def param_names(self) -> tuple[str, ...]:
        return self.params

    @property
    def latent_keys(self) -> tuple[str, ...]:
        """The per-particle latent arrays of ``State.extra`` (the online estimator keeps these)."""
        return ar1.AR1_LATENT if self.noise == "ar1" else ("mx", "mv", "pxx", "pxv", "pvv")

    def fixed(self) -> dict[str, float]:
        return {k: v for k, v in self.fixed_values.items() if k not in self.params}

    def prior_std(self, obs: Observations) -> np.ndarray:
        """(P,) prior std per parameter: what "identified" is measured against (for an
        informative v_des prior, its width before clipping, so the prior alone never
        counts as identification)."""
        out = (self._hi - self._lo) / np.sqrt(12.0)
        if CLAMP in self.params:  # the indicator's: a Bernoulli(CLAMP_PRIOR)'s std
            out[self.params.index(CLAMP)] = math.sqrt(CLAMP_PRIOR * (1.0 - CLAMP_PRIOR))
        if self.v_des_prior is not None and "v_des" in self.params:
            lo, hi = self.v_des_prior
            out[self.params.index("v_des")] = min(out[self.params.index("v_des")], (hi - lo) / np.sqrt(12.0))
        return out

    # -- the law -----------------------------------------------------------------------
    def prior_box(self, obs: Observations) -> tuple[np.ndarray, np.ndarray]:
        """(V, P) lower and upper ends of each vehicle's uniform prior: the bounds, with the
        informative v_des prior clipped into them. Every move (Liu-West, MH) works in the
        logit space of THIS box, so no particle ever leaves its vehicle's prior."""
        V, P = obs.n_vehicles, len(self.params)
        lo = np.broadcast_to(self._lo, (V, P)).copy()
        hi = np.broadcast_to(self._hi, (V, P)).copy()
        if self.v_des_prior is not None and "v_des" in self.params:
            k = self.params.index("v_des")
            v_ref = initial_speed(obs, 1.0)
            have = np.isfinite(v_ref)  # never present: the uninformative prior
            lo[have, k] = np.clip(v_ref[have] + self.v_des_prior[0], self._lo[k], self._hi[k])
            hi[have, k] = np.clip(v_ref[have] + self.v_des_prior[1], self._lo[k], self._hi[k])
            # a box squeezed onto a bound (v_ref far outside the bounds) keeps a minimal width
            same = hi[:, k] - lo[:, k] < 1e-6
            lo[same, k] = np.maximum(self._lo[k], hi[same, k] - 1e-3)
            hi[same, k] = lo[same, k] + 1e-3
        return lo, hi

    def initial(self, obs: Observations, n: int, rng: np.random.Generator) -> State:
        u = rng.random((obs.n_vehicles, n, len(self.params)))
        lo, hi = self.prior_box(obs)
        return self.init_state(lo[:, None, :] + u * (hi - lo)[:, None, :], obs)

    def init_state(self, theta: np.ndarray, obs: Observations) -> State:
        """Particles ``theta`` (V, N, P) at the start of the data (latent state unset)."""
        V, n = theta.shape[:2]
        r = (np.full(V, float(self.meas_std)) if self.meas_std != "auto"
             else measurement_std(obs.s, obs.present, self.meas_floor))
        # the recorded speed is derived from noisy positions: start it loose
        rv0 = np.maximum(0.5, np.sqrt(2.0) * r / obs.dt)
        z = np.zeros((V, n))
        lo, hi = self.prior_box(obs)
        const = {"r2": _col(r * r), "pvv0": _col(rv0 * rv0), "r": _col(r), "lo": lo, "hi": hi}
        if self.noise == "ar1":
            return State(theta=theta, extra={k: z.copy() for k in ar1.AR1_LATENT}, const=const)
        return State(theta=theta, extra={"mx": z.copy(), "mv": z.copy(), "pxx": z.copy(),
                                         "pxv": z.copy(), "pvv": z.copy()}, const=const)

    def _sigma(self, theta: np.ndarray) -> np.ndarray:
        """(..., N) sigma of particles ``theta`` (..., N, P): its column, or the fixed value."""
        if "sigma" in self.params:
            return theta[..., self.params.index("sigma")]
        return np.full(theta.shape[:-1], float(self.fixed_values["sigma"]))

    def _loglik_ar1(self, state: State, obs: Observations, t: int) -> np.ndarray:
        """:meth:`loglik` of the AR(1) mode: the latent (x, v, e) restarts at the
        observation with e at its stationary law N(0, sigma^2)."""
        e = state.extra
        present = obs.present[:, t]
        prev_ok = obs.step_valid[:, t - 1] if t > 0 else np.zeros_like(present)
        fresh = present & ~prev_ok
        if fresh.any():
            e["mx"][fresh] = obs.s[fresh, t][:, None]
            e["mv"][fresh] = obs.v[fresh, t][:, None]
            e["me"][fresh] = 0.0
            e["pxx"][fresh] = state.const["r2"][fresh]
            e["pxv"][fresh] = 0.0
            e["pxe"][fresh] = 0.0
            e["pvv"][fresh] = state.const["pvv0"][fresh]
            e["pve"][fresh] = 0.0
            e["pee"][fresh] = self._sigma(state.theta[fresh]) ** 2
        out = np.empty(e["mx"].shape)
        ar1.ar1_step(state.theta, self._cols, self._rcol, self._fixed_arr,
                     *(e[k] for k in ar1.AR1_LATENT), state.const["r2"][:, 0], obs.free[:, t],
                     obs.lead_back[:, t], obs.lead_v[:, t], obs.s[:, t + 1], obs.step_valid[:, t],
                     obs.dt, out)
        return out

    def loglik(self, state: State, obs: Observations, t: int, rng: np.random.Generator) -> np.ndarray:
        if self.noise == "ar1":
            return self._loglik_ar1(state, obs, t)
        dt = obs.dt
        e = state.extra
        mx, mv, pxx, pxv, pvv = e["mx"], e["mv"], e["pxx"], e["pxv"], e["pvv"]
        present = obs.present[:, t]
        prev_ok = obs.step_valid[:, t - 1] if t > 0 else np.zeros_like(present)
        fresh = present & ~prev_ok
        if fresh.any():  # (re)start the latent state at the observation
            mx[fresh] = obs.s[fresh, t][:, None]
            mv[fresh] = obs.v[fresh, t][:, None]
            pxx[fresh] = state.const["r2"][fresh]
            pxv[fresh] = 0.0
            pvv[fresh] = state.const["pvv0"][fresh]
        out = np.empty(mx.shape)
        ekf.kalman_step(state.theta, self._cols, self._fixed_arr, mx, mv, pxx, pxv, pvv,
                        state.const["r2"][:, 0], obs.free[:, t], obs.lead_back[:, t],
                        obs.lead_v[:, t], obs.s[:, t], obs.s[:, t + 1], obs.step_valid[:, t], dt, out)
        return out

    def score(self, theta: np.ndarray, const: dict[str, np.ndarray], obs: Observations,
              rows: np.ndarray, t_end: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """(R, N) log-likelihood of steps 0..t_end of particles ``theta`` (R, N, P) of
        vehicles ``rows`` of ``obs`` (``const``: those rows' constants), re-run from the
        start of the data, and the latent state it ends in. The same numbers as
        :meth:`init_state` then :meth:`loglik` per step (what the resample-move re-runs),
        in one fused kernel call."""
        R, n = theta.shape[:2]
        ll = np.empty((R, n))
        if self.noise == "ar1":
            extra = {k: np.empty((R, n)) for k in ar1.AR1_LATENT}
            ar1.ar1_window(np.ascontiguousarray(theta, dtype=float),
                           np.ascontiguousarray(rows, dtype=np.int64), self._cols, self._rcol,
                           self._fixed_arr, np.ascontiguousarray(const["r2"][:, 0], dtype=float),
                           np.ascontiguousarray(const["pvv0"][:, 0], dtype=float),
                           obs.s, obs.v, obs.present, obs.step_valid, obs.free, obs.lead_back,
                           obs.lead_v, obs.dt, int(t_end), ll, *(extra[k] for k in ar1.AR1_LATENT))
            return ll, extra
        extra = {k: np.empty((R, n)) for k in ("mx", "mv", "pxx", "pxv", "pvv")}
        ekf.kalman_window(np.ascontiguousarray(theta, dtype=float),
                          np.ascontiguousarray(rows, dtype=np.int64), self._cols, self._fixed_arr,
                          np.ascontiguousarray(const["r2"][:, 0], dtype=float),
                          np.ascontiguousarray(const["pvv0"][:, 0], dtype=float),
                          obs.s, obs.v, obs.present, obs.step_valid, obs.free, obs.lead_back,
                          obs.lead_v, obs.dt, int(t_end), ll,
                          extra["mx"], extra["mv"], extra["pxx"], extra["pxv"], extra["pvv"])
        return ll, extra

    def mh_sweeps(self, state: State, cum_ll: np.ndarray, obs: Observations, rows: np.ndarray,
                  t_end: int, rng: np.random.Generator, n_moves: int, step: float,
                  kind: str = "rw") -> np.ndarray | None:
        """filter.mh_move fused into one kernel call: the same proposals from the same
        random numbers, accepted by the same rule. Returns the acceptance rate per row, or
        None for a bare State without prior boxes, or the AR(1) mode, which has no fused
        sweep (the filter then runs its generic move on :meth:`score`: the same law).
        ``kind`` ``"independent"`` / ``"delayed"``: the sweeps of :mod:`.kernels.final`
        (iid noise only: an AR(1) configuration with another kind is refused)."""
        if "lo" not in state.const or self.noise == "ar1":
            return None
        if kind != "rw":
            return final.sweeps(kind, self, state, cum_ll, obs, rows, t_end, rng, n_moves, step)
        c = state.const
        e = state.extra
        acc = np.zeros(rows.size)
        moves.kalman_mh(state.theta, np.ascontiguousarray(rows, dtype=np.int64), self._cols,
                        self._fixed_arr, np.ascontiguousarray(c["r2"][rows, 0], dtype=float),
                        np.ascontiguousarray(c["pvv0"][rows, 0], dtype=float),
                        np.ascontiguousarray(c["lo"][rows], dtype=float),
                        np.ascontiguousarray(c["hi"][rows], dtype=float), cum_ll,
                        e["mx"], e["mv"], e["pxx"], e["pxv"], e["pvv"], obs.s, obs.v, obs.present,
                        obs.step_valid, obs.free, obs.lead_back, obs.lead_v, obs.dt, int(t_end),
                        int(n_moves), float(step), rng, acc)
        return acc

    @property
    def window_scheme(self) -> str | None:
        """The resampling scheme of :meth:`run_window` (None: the AR(1) mode has no fused
        pass; filter.run then runs its step loop)."""
        return "systematic" if self.noise == "iid" else None

    def run_window(self, state: State, weights: Weights, obs: Observations, rng: np.random.Generator,
                   every_step: bool, ess_min: float, log_ev: np.ndarray, n_res: np.ndarray) -> None:
        """filter.run's step loop for this model with systematic resampling and Liu-West
        moves, in one kernel call (:func:`.kernels.filter_pass.kalman_pass`): the same
        kernels and draws in the same order, so the same bits. Updates ``state``,
        ``weights``, ``log_ev`` and ``n_res`` in place."""
        V, N, _ = state.theta.shape
        if obs.n_frames < 2 or V == 0:
            return
        a, lo, hi = self._liu_west_args(state, np.arange(V))
        c, e = state.const, state.extra
        W, ess = np.empty((V, N)), np.empty(V)
        filter_pass.kalman_pass(state.theta, self._cols, self._fixed_arr, e["mx"], e["mv"], e["pxx"],
                                e["pxv"], e["pvv"], np.ascontiguousarray(c["r2"][:, 0], dtype=float),
                                np.ascontiguousarray(c["pvv0"][:, 0], dtype=float), lo, hi, a, obs.s,
                                obs.v, obs.present, obs.step_valid, obs.free, obs.lead_back, obs.lead_v,
                                obs.dt, bool(every_step), float(ess_min), float(-np.log(N)), rng,
                                weights.logw, W, ess, log_ev, n_res)
        weights.adopt_caches(W, ess)

    # -- the move -----------------------------------------------------------------------
    def log_prior_z(self, z: np.ndarray) -> np.ndarray:
        """Log density of the uniform prior in logit space (Jacobian of the transform),
        summed over parameters: log s(z) + log(1 - s(z)) per parameter."""
        return -(np.logaddexp(0.0, -z) + np.logaddexp(0.0, z)).sum(axis=-1)

    def _box_of(self, const: dict[str, np.ndarray] | None, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
        """(R, 1, P) prior box of the vehicles whose ``const`` is given (else the bounds)."""
        if const is not None and "lo" in const:
            return const["lo"][:, None, :], const["hi"][:, None, :]
        return self._lo, self._hi

    def to_z(self, theta: np.ndarray, const: dict[str, np.ndarray] | None = None) -> np.ndarray:
        """Logit of ``theta`` (R, N, P) in its vehicles' prior box (``const`` of those rows)."""
        lo, hi = self._box_of(const, theta.shape)
        p = (theta - lo) / (hi - lo)
        return _logit(np.clip(p, 1e-12, 1 - 1e-12))

    def from_z(self, z: np.ndarray, const: dict[str, np.ndarray] | None = None) -> np.ndarray:
        lo, hi = self._box_of(const, z.shape)
        return lo + _expit(z) * (hi - lo)

    def rejuvenate(self, state: State, rows: np.ndarray, ancestor_logw: np.ndarray | None,
                   rng: np.random.Generator,
                   ancestry: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Liu-West kernel shrinkage in logit space for the (just resampled, equally
        weighted) particles of ``rows``: z' = a z + (1 - a) mean + sqrt(1 - a^2) L eps,
        which keeps the set's mean and covariance and never leaves the bounds."""
        if rows.size == 0:
            return
        a, lo, hi = self._liu_west_args(state, rows)
        # the kernel draws rng.standard_normal((R, N, P)) itself
        moves.liu_west(state.theta, np.ascontiguousarray(rows, dtype=np.int64), lo, hi, a, rng)

    def _liu_west_args(self, state: State, rows: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        a = (3.0 * self.shrink - 1.0) / (2.0 * self.shrink)
        R, P = rows.size, state.theta.shape[2]
        if "lo" in state.const:
            lo, hi = state.const["lo"][rows], state.const["hi"][rows]
        else:  # a bare State (tests): the global bounds
            lo, hi = np.broadcast_to(self._lo, (R, P)), np.broadcast_to(self._hi, (R, P))
        return a, np.ascontiguousarray(lo, dtype=float), np.ascontiguousarray(hi, dtype=float)

    def rejuvenate_given(self, state: State, rows: np.ndarray, eps: np.ndarray) -> None:
        """:meth:`rejuvenate` with its normals given, ``eps`` (R, N, P): the same move from
        the same numbers (the online estimator draws each vehicle's from its own stream)."""
        if rows.size == 0:
            return
        a, lo, hi = self._liu_west_args(state, rows)
        moves.liu_west_given(state.theta, np.ascontiguousarray(rows, dtype=np.int64), lo, hi, a,
                             np.ascontiguousarray(eps, dtype=float))


def simulate_ar1(lead_back: np.ndarray, lead_v: np.ndarray, s0: np.ndarray, v0: np.ndarray,
                 params: idm.IDMParams, sigma: np.ndarray | float, rho: np.ndarray | float,
                 dt: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """K synthetic drivers of the AR(1) mode's law behind recorded leaders: the generator
    whose parameters the filter must recover (tests, ``tools/tune_memory.py``).

    ``lead_back``/``lead_v`` (K, T) the leaders' rear bumper and speed, ``s0``/``v0`` (K,),
    ``params`` fields scalars or (K,), ``sigma`` the deviation's stationary std and ``rho``
    its one-second correlation (scalars or (K,)). Each step
    ``a = clamp_accel(idm_accel + e)``, ballistic update, ``e' = rho^dt e + sqrt(1 -
    rho^2dt) sigma w`` with e_0 ~ N(0, sigma^2); returns (s, v, e), each (K, T) (``e[:, k]``
    is applied over step k -> k+1; true positions, add measurement noise yourself)."""
    lb = np.atleast_2d(np.asarray(lead_back, dtype=float))
    lv = np.atleast_2d(np.asarray(lead_v, dtype=float))
    K, T = lb.shape
    sig = np.broadcast_to(np.asarray(sigma, dtype=float), (K,))
    rs = np.broadcast_to(np.asarray(rho, dtype=float), (K,)) ** dt
    s = np.empty((K, T))
    v = np.empty((K, T))
    e = np.empty((K, T))
    s[:, 0], v[:, 0] = s0, v0
    e[:, 0] = sig * rng.standard_normal(K)
    for k in range(T - 1):
        a = idm.clamp_accel(idm.idm_accel(v[:, k], lb[:, k] - s[:, k], lv[:, k], params) + e[:, k],
                            v[:, k], dt, params)
        s[:, k + 1], v[:, k + 1] = idm.step(s[:, k], v[:, k], a, dt)
        e[:, k + 1] = rs * e[:, k] + np.sqrt(1.0 - rs * rs) * sig * rng.standard_normal(K)
    return s, v, e
