"""Tracks window -> one row of IDM parameter estimates per driver (the drivers table).

Modes: ``paper`` (the seed paper's filter: theta = v_des, sigma) and ``default``
(Rao-Blackwellised stochastic IDM with measurement noise, Liu-West moves by default or the
MH resample-move with ``move="mh"``; see :mod:`sumo_pf.estimation.pf.model` and
:mod:`sumo_pf.estimation.pf.filter`). Every setting is a field of
:class:`sumo_pf.estimation.config.FilterConfig`; None means :func:`default_config`.

Identification, per driver and parameter P (column ``P_identified``):
  * P is identified when its posterior std is at most ``IDENT_RATIO`` (0.5) of its prior std;
  * ``v_des`` additionally needs at least ``MIN_FREE_STEPS`` (20) valid steps of free
    driving: no leader, or a bumper gap above ``20 m + 5 s x speed`` (there the IDM's
    interaction term is below ~10 %): a driver who only ever follows says nothing about
    the speed they would choose alone, whatever the posterior looks like.
``P_q05``/``P_q95`` are the weighted particle quantiles, except for an UNIDENTIFIED v_des
(:data:`WIDEN_UNIDENTIFIED`), whose interval is widened to at least its prior's central
90 % (:meth:`DriverEstimates.interval`).
``conditional_on`` names the parameters the configuration did not estimate and their
values (e.g. ``a_max=1;b_pref=1.5`` for the recommended configuration): every interval of
the row is conditional on them.
``estimable`` is True when the driver had at least one valid step, a finite evidence, and
at least one CORE parameter (``v_des``, ``tau``, those estimated) is identified; ``reason``
says why not otherwise. A driver with fewer than 2 frames or no valid step gets a row with
empty (NaN) estimates and ``estimable = False``: never a NaN presented as a result.
"""
from __future__ import annotations

import functools
import multiprocessing as mp
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import pandas as pd

from sumo_pf.models import idm
from sumo_pf.atomic import atomic_file
from sumo_pf.errors import InputError
from sumo_pf.data.tracks import Tracks
from sumo_pf.estimation.config import DEFAULT_WORKERS, MODES, FilterConfig, default_config
from sumo_pf.estimation.pf import filter as pf_filter
from sumo_pf.estimation.pf import model as pf_model
from sumo_pf.estimation.pf.paper_model import PaperModel
from sumo_pf.estimation.pf.observations import Observations, window_rows
from sumo_pf.workers import map_processes

IDENT_RATIO = 0.5
MIN_FREE_STEPS = 20
CORE_PARAMS = ("v_des", "tau")
#: parameters whose reported interval is at least the prior's when not identified
WIDEN_UNIDENTIFIED: tuple[str, ...] = ("v_des",)
#: the AR(1) mode's latent deviation e at the window's end, per particle: its Kalman mean
#: and variance (``noise="ar1"``; the drivers table's ``e_mean``/``e_std``)
RESIDUAL_KEYS: tuple[str, ...] = ("me", "pee")
FLOAT_FORMAT = "%.6f"


@dataclass
class DriverEstimates:
    """The drivers table plus the final particles behind it (see the module doc)."""

    drivers: pd.DataFrame
    param_names: tuple[str, ...]
    fixed: dict[str, float]
    theta: np.ndarray  # (V, N, P) final particles
    weights: np.ndarray  # (V, N) normalised
    vehicle_ids: np.ndarray
    has_posterior: np.ndarray  # (V,) at least one valid step
    particles: pd.DataFrame | None = None
    history: pd.DataFrame | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    #: (V, P) each driver's uniform prior box (None: the model has none, e.g. paper mode)
    prior_lo: np.ndarray | None = None
    prior_hi: np.ndarray | None = None
    #: (V, P) the parameter is identified (the ``P_identified`` columns)
    identified: np.ndarray | None = None
    #: ``noise="ar1"``: (V, N) each particle's Kalman mean and variance of the driver's
    #: deviation from its IDM at the window's last frame (None in the iid mode)
    resid_mean: np.ndarray | None = None
    resid_var: np.ndarray | None = None

    def interval(self, level: float) -> tuple[np.ndarray, np.ndarray]:
        """(V, P) lower and upper ends of the reported central ``level`` interval
        (:func:`reported_interval`)."""
        return reported_interval(self.theta, self.weights, self.param_names, self.prior_lo,
                                 self.prior_hi, self.identified, level)

    def has_posterior_for(self, vehicle_id: int) -> bool:
        """Whether the driver was estimated and has a posterior (at least one valid step)."""
        i = int(np.searchsorted(self.vehicle_ids, vehicle_id))
        return bool(i < len(self.vehicle_ids) and self.vehicle_ids[i] == vehicle_id
                    and self.has_posterior[i])

    def _row(self, vehicle_id: int) -> int:
        i = int(np.searchsorted(self.vehicle_ids, vehicle_id))
        if i >= len(self.vehicle_ids) or self.vehicle_ids[i] != vehicle_id:
            raise InputError(f"vehicle {vehicle_id} was not estimated")
        if not self.has_posterior[i]:
            raise InputError(f"vehicle {vehicle_id} has no posterior (not estimable: "
                             f"{self.drivers['reason'].iloc[i]})")
        return i

    def _params(self, values: dict[str, float]) -> idm.IDMParams:
        full = {**{k: v for k, v in self.fixed.items()}, **values}
        return idm.IDMParams.from_mapping(full)

    def params_for(self, vehicle_id: int) -> idm.IDMParams:
        """Posterior mean of the estimated parameters; fixed ones at their values."""
        i = self._row(vehicle_id)
        row = self.drivers.iloc[i]
        return self._params({p: float(row[f"{p}_mean"]) for p in self.param_names})

    def sigma_for(self, vehicle_id: int) -> float:
        """The driver's acceleration noise std: posterior mean, or the fixed value."""
        i = self._row(vehicle_id)
        if "sigma" in self.param_names:
            return float(self.drivers["sigma_mean"].iloc[i])
        return float(self.fixed["sigma"])

    def sample_indices(self, rng: np.random.Generator) -> dict[int, int]:
        """One particle index per driver with a posterior, drawn by weight (one
        ``rng.choice`` per driver, in row order)."""
        return {int(self.vehicle_ids[i]): int(rng.choice(self.weights.shape[1], p=self.weights[i]))
                for i in np.flatnonzero(self.has_posterior)}

    def particle_params(self, vehicle_id: int, j: int) -> idm.IDMParams:
        """The IDM parameters of particle ``j`` of a driver."""
        i = self._row(vehicle_id)
        return self._params({p: float(self.theta[i, j, k]) for k, p in enumerate(self.param_names)})

    def particle_sigma(self, vehicle_id: int, j: int) -> float:
        """The acceleration noise std of particle ``j`` of a driver (the fixed value when
        sigma is not estimated): a sample's own noise, consistent with its parameters."""
        i = self._row(vehicle_id)
        if "sigma" in self.param_names:
            return float(self.theta[i, j, self.param_names.index("sigma")])
        return float(self.fixed["sigma"])

    def sample_params(self, rng: np.random.Generator) -> dict[int, idm.IDMParams]:
        """One particle per driver with a posterior, drawn by weight (``--sample`` runs)."""
        return {vid: self.particle_params(vid, j) for vid, j in self.sample_indices(rng).items()}

    @property
    def has_memory(self) -> bool:
        """The AR(1) noise mode: each driver has a rho and a deviation at the window's end."""
        return self.resid_mean is not None and "rho" in self.param_names

    def memory_for(self, vehicle_id: int, j: int | None = None) -> tuple[float, float, float]:
        """(rho per second, deviation e, its std) of a driver at the window's last frame:
        the posterior mean of rho and the deviation from the posterior-mean IDM
        (``j`` None: the ``e_mean``/``e_std`` columns, :func:`memory_at_end`), or particle
        ``j``'s rho and the Kalman mean and std of its e. Only in the AR(1) mode."""
        if not self.has_memory:
            raise InputError("this estimate has no driver memory (noise='ar1' has)")
        i = self._row(vehicle_id)
        k = self.param_names.index("rho")
        if j is not None:
            return (float(self.theta[i, j, k]), float(self.resid_mean[i, j]),
                    float(np.sqrt(max(self.resid_var[i, j], 0.0))))
        row = self.drivers.iloc[i]
        return float(row["rho_mean"]), float(row["e_mean"]), float(row["e_std"])

    def write_csv(self, path: str | Path) -> None:
        """drivers.csv, atomically, with fixed float formatting (same seed, same bytes)."""
        with atomic_file(path) as tmp:
            self.drivers.to_csv(tmp, index=False, float_format=FLOAT_FORMAT, lineterminator="\n")


def make_model(config: FilterConfig) -> pf_model.Model:
    """The model of ``config.mode`` with the settings that mode reads."""
    mode, params = config.mode, config.params
    if mode not in MODES:
        raise InputError(f"unknown mode {mode!r}; known: {', '.join(MODES)}")
    unused = config.unused_settings()
    if unused:
        raise InputError(f"{mode} mode does not use {', '.join(unused)}")
    if mode == "paper":
        if params is not None and set(params) != {"v_des", "sigma"}:
            raise InputError("paper mode estimates exactly v_des and sigma; drop --params")
        try:
            return PaperModel(free_road=config.free_road)
        except ValueError as exc:
            raise InputError(f"paper mode: {exc}") from None
    try:
        return pf_model.KalmanIDMModel(
            params=tuple(params or pf_model.ALL_PARAMS), meas_std=config.meas_std,
            meas_floor=config.meas_floor, shrink=config.shrink,
            fixed_values=dict(config.fixed_values), bounds=dict(config.bounds),
            v_des_prior=None if config.v_des_prior is None else tuple(config.v_des_prior),
            likelihood=config.likelihood, noise=config.noise)
    except (ValueError, TypeError) as exc:  # a bad value
        raise InputError(str(exc)) from None


def window_frames(tracks: Tracks, window: tuple[float, float], unit: str = "s") -> tuple[int, int]:
    """Frames of ``window``: seconds relative to the first frame of the data (``unit="s"``)
    or absolute frame numbers (``unit="frame"``), both ends inclusive."""
    if len(tracks.df) == 0:
        raise InputError("the scenario holds no trajectories")
    f0, f1 = tracks.frames
    a, b = window
    if not (np.isfinite(a) and np.isfinite(b)) or b <= a:
        raise InputError(f"window {a}:{b} is empty or reversed")
    if unit == "s":
        if a < 0:
            raise InputError(f"window start {a} s is before the start of the data")
        fa, fb = f0 + int(round(a / tracks.dt)), f0 + int(round(b / tracks.dt))
    elif unit == "frame":
        fa, fb = int(a), int(b)
    else:
        raise ValueError(f"unit must be 's' or 'frame', not {unit!r}")
    span = f"0..{(f1 - f0) * tracks.dt:g} s" if unit == "s" else f"frames {f0}..{f1}"
    if fa > f1 or fb < f0:
        raise InputError(f"window {a}:{b} lies outside the data ({span})")
    if unit == "s" and fb > f1:  # an end past the data is a typo (0:1e12), not "to the end"
        raise InputError(f"window end {b:g} s is after the data's end (the data span {span})")
    return max(fa, f0), min(fb, f1)


def estimate(tracks: Tracks, window: tuple[float, float] | None = None,
             vehicles: Sequence[int] | None = None, config: FilterConfig | None = None,
             seed: int = 0, keep_particles: bool = False, keep_history: bool = False,
             window_unit: str = "s", workers: int = DEFAULT_WORKERS) -> DriverEstimates:
    """Estimate every driver of ``vehicles`` (default: all seen) over ``window`` with
    ``config`` (None: :func:`sumo_pf.estimation.config.default_config`, as ``sumo-pf
    estimate`` without flags).

    ``window`` is (start, end) in seconds relative to the first frame of ``tracks``
    (``window_unit="frame"``: absolute frames), inclusive; None = all the data.
    ``workers``: processes the blocks of drivers are filtered in; the result is the same,
    bit for bit, for any number (:func:`sumo_pf.estimation.pf.filter.run`). Each block's
    observations are built over its own frames only (except with ``keep_history``, whose
    table has every frame of the window), so memory stays bounded on a whole recording.
    """
    if window is None:
        fa, fb = tracks.frames
    else:
        fa, fb = window_frames(tracks, window, window_unit)
    rows = window_rows(tracks, fa, fb, vehicles)
    return _estimate_blocks(functools.partial(rows.block, whole_window=keep_history),
                            rows.n_vehicles, config, seed, keep_particles, keep_history, workers)


def estimate_observations(obs: Observations, config: FilterConfig | None = None, seed: int = 0,
                          keep_particles: bool = False, keep_history: bool = False,
                          workers: int = DEFAULT_WORKERS) -> DriverEstimates:
    """:func:`estimate` on prepared observations (e.g. car-following pairs via
    :func:`sumo_pf.estimation.pf.observations.from_arrays`): the same blocks and streams."""
    return _estimate_blocks(lambda lo, hi: obs.subset(np.arange(lo, hi)), obs.n_vehicles,
                            config, seed, keep_particles, keep_history, workers)


@dataclass
class _Block:
    """What the summary needs of one filtered block (its observations are dropped)."""

    res: pf_filter.FilterResult
    vehicle_ids: np.ndarray
    frames: np.ndarray
    n_obs: np.ndarray
    n_free: np.ndarray
    prior_std: np.ndarray
    prior_lo: np.ndarray | None
    prior_hi: np.ndarray | None


#: in a worker process: the job it was forked with (:func:`_init_worker`)
_WORKER_JOB: dict[str, Any] = {}


def _init_worker(job: dict[str, Any]) -> None:
    _WORKER_JOB.update(job)  # forked: inherited, not pickled


def _worker_block(b: int) -> _Block:
    return _run_block(_WORKER_JOB, b)


def _run_block(job: dict[str, Any], b: int) -> _Block:
    """Filter block ``b`` of ``job`` from its own stream: the one place a
    :class:`FilterConfig` becomes a model and a filter run."""
    cfg, mdl, (lo, hi) = job["cfg"], job["model"], job["bounds"][b]
    obs = job["make"](lo, hi)
    rng, n = job["streams"][b], int(cfg.n_particles)
    if cfg.mode == "paper":
        res = pf_filter.run(mdl, obs, n, rng, scheme="multinomial", resample_every_step=True,
                            keep_history=job["keep_history"], move="model")
    else:
        res = pf_filter.run(mdl, obs, n, rng, scheme="systematic", ess_threshold=0.5,
                            keep_history=job["keep_history"], move=cfg.move, n_moves=cfg.n_moves,
                            final_moves=cfg.n_final_moves, final_move=cfg.final_move)
    # only what the summary reads travels back: theta, and in the AR(1) mode each
    # particle's deviation from its IDM at the window's end (the controller carries it on)
    extra = {}
    if all(k in res.state.extra for k in RESIDUAL_KEYS):
        extra = {k: res.state.extra[k] for k in RESIDUAL_KEYS}
        extra["e_now"], extra["e_now_sd"] = memory_at_end(mdl, obs, res)
    res.state = pf_model.State(theta=res.state.theta, extra=extra)
    box = getattr(mdl, "prior_box", None)
    plo, phi = box(obs) if (box is not None and cfg.mode != "paper") else (None, None)
    return _Block(res=res, vehicle_ids=obs.vehicle_ids, frames=obs.frames, n_obs=obs.n_obs,
                  n_free=free_steps(obs), prior_std=mdl.prior_std(obs), prior_lo=plo, prior_hi=phi)


def memory_at_end(mdl: pf_model.Model, obs: Observations, res: pf_filter.FilterResult
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(V,) the AR(1) mode's driver memory at each vehicle's last frame, as the posterior-
    mean controller must carry it: ``E[a_IDM_j + e_j] - a_IDM(theta_mean)``, the posterior
    mean of the driver's current acceleration minus what the posterior-mean IDM does in the
    same (mean latent) state, and its std (Kalman variance plus spread over particles).

    Why not simply the mean of e: each particle's e is its deviation from ITS OWN IDM;
    with 3 s of data the particles disagree on tau and d_min, the IDM is nonlinear in
    them, and ``a_IDM(theta_mean) + mean(e)`` is then not the acceleration the data show.
    This way the controller's first command is the posterior mean acceleration."""
    e = res.state.extra
    W = res.weights.W
    V = W.shape[0]
    names = tuple(mdl.param_names)
    fixed = mdl.fixed()
    last = obs.n_frames - 1 - np.argmax(obs.present[:, ::-1], axis=1)  # each vehicle's last frame
    rows = np.arange(V)
    lb, lv = obs.lead_back[rows, last], obs.lead_v[rows, last]
    free = obs.free[rows, last]

    def params(theta: np.ndarray) -> idm.IDMParams:
        return idm.IDMParams(**{p: (theta[..., names.index(p)] if p in names else fixed[p])
                                for p in idm.PARAM_NAMES})

    def accel(x: np.ndarray, v: np.ndarray, p: idm.IDMParams, shape: tuple[int, ...]) -> np.ndarray:
        gap = np.where(free.reshape(shape), np.inf, lb.reshape(shape) - x)
        with np.errstate(invalid="ignore"):
            return idm.idm_accel(v, gap, np.where(free, np.nan, lv).reshape(shape), p)

    a_j = accel(e["mx"], e["mv"], params(res.state.theta), (V, 1)) + e["me"]
    mean = np.einsum("vn,vnp->vp", W, res.state.theta)
    a_bar = accel(np.einsum("vn,vn->v", W, e["mx"]), np.einsum("vn,vn->v", W, e["mv"]), params(mean), (V,))
    m = np.einsum("vn,vn->v", W, a_j)
    sd = np.sqrt(np.maximum(np.einsum("vn,vn->v", W, e["pee"] + (a_j - m[:, None]) ** 2), 0.0))
    return m - a_bar, sd


def _map_blocks(job: dict[str, Any], workers: int) -> list[_Block]:
    """:func:`_run_block` for every block of ``job``, in ``workers`` forked processes
    (results in block order); where fork is not available, in this process."""
    n_blocks = len(job["bounds"])
    workers = min(int(workers), n_blocks)
    if workers <= 1 or "fork" not in mp.get_all_start_methods():
        return [_run_block(job, b) for b in range(n_blocks)]
    # the shared pool: on Ctrl-C / SIGTERM its workers are killed, not waited for
    return map_processes(_worker_block, range(n_blocks), workers, method="fork",
                         initializer=_init_worker, initargs=(job,))


def _estimate_blocks(make: Callable[[int, int], Observations], n_vehicles: int,
                     config: FilterConfig | None, seed: int, keep_particles: bool,
                     keep_history: bool, workers: int) -> DriverEstimates:
    cfg = default_config() if config is None else config
    if cfg.move not in ("model", "mh"):
        raise InputError(f"move must be 'model' or 'mh', not {cfg.move!r}")
    if cfg.n_particles < 2:
        raise InputError(f"--particles must be at least 2, got {cfg.n_particles}")
    if int(workers) < 1:
        raise InputError(f"workers must be at least 1, got {workers}")
    mdl = make_model(cfg)
    bounds = pf_filter.block_bounds(n_vehicles)
    streams = pf_filter.block_streams(np.random.default_rng(seed), len(bounds))
    job = {"cfg": cfg, "model": mdl, "bounds": bounds, "make": make, "streams": streams,
           "keep_history": keep_history}
    blocks = _map_blocks(job, workers)
    return _summarise(mdl, blocks, cfg.mode, keep_particles, keep_history)


def weighted_quantiles(theta: np.ndarray, W: np.ndarray, qs: Sequence[float]) -> np.ndarray:
    """(len(qs), V, P) weighted quantiles of particles (V, N, P): the smallest particle
    value whose cumulative weight reaches q."""
    order = np.argsort(theta, axis=1, kind="stable")
    ts = np.take_along_axis(theta, order, axis=1)
    cw = np.cumsum(np.take_along_axis(np.broadcast_to(W[:, :, None], theta.shape), order, axis=1), axis=1)
    out = []
    for q in qs:
        k = np.minimum((cw < q - 1e-12).sum(axis=1), theta.shape[1] - 1)  # (V, P)
        out.append(np.take_along_axis(ts, k[:, None, :], axis=1)[:, 0, :])
    return np.stack(out)


def reported_interval(theta: np.ndarray, W: np.ndarray, names: Sequence[str],
                      prior_lo: np.ndarray | None, prior_hi: np.ndarray | None,
                      identified: np.ndarray | None, level: float) -> tuple[np.ndarray, np.ndarray]:
    """(V, P) lower and upper ends of the reported central ``level`` interval: the weighted
    particle quantiles, widened to at least the prior's central interval for the parameters
    in :data:`WIDEN_UNIDENTIFIED` that are not identified (an unidentified v_des - no free
    driving - must not claim more than its prior; the particles alone did, and missed the
    truth: docs/calibration.md)."""
    q = weighted_quantiles(theta, W, (0.5 - level / 2, 0.5 + level / 2))
    lo, hi = q[0], q[1]
    if prior_lo is None or prior_hi is None or identified is None:
        return lo, hi
    t = (1.0 - level) / 2.0
    plo = prior_lo + t * (prior_hi - prior_lo)
    phi = prior_hi - t * (prior_hi - prior_lo)
    widen = ~identified & np.isin(np.array(names), WIDEN_UNIDENTIFIED)[None, :]
    return np.where(widen, np.minimum(lo, plo), lo), np.where(widen, np.maximum(hi, phi), hi)


def free_steps(obs: Observations) -> np.ndarray:
    """(V,) valid steps with free driving (see the module doc). A step without a leader
    near the end of the recorded section is not valid (its gap is unknown: a leader may be
    just beyond the camera's view, :func:`~sumo_pf.estimation.pf.observations.hidden_leader_possible`),
    so it is not counted: on I-80 such steps "identified" desired speeds at jam speeds."""
    with np.errstate(invalid="ignore"):
        free = obs.gap[:, :-1] > 20.0 + 5.0 * obs.v[:, :-1]
    return (free & obs.step_valid).sum(axis=1)


def drivers_table(names: Sequence[str], prior_std: np.ndarray, mode: str, vehicle_ids: np.ndarray,
                  theta: np.ndarray, W: np.ndarray, ess: np.ndarray, log_evidence: np.ndarray,
                  n_steps: np.ndarray, n_obs: np.ndarray, n_free: np.ndarray,
                  prior_lo: np.ndarray | None = None, prior_hi: np.ndarray | None = None,
                  fixed: dict[str, float] | None = None,
                  ) -> tuple[pd.DataFrame, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The drivers table of vehicles with final particles ``theta`` (V, N, P) and weights
    ``W`` (V, N), from per-vehicle counts (valid steps, frames present, free-driving
    steps: :func:`free_steps`); also ``has`` (a posterior), the means, the stds and the
    identified flags. ``prior_lo``/``prior_hi`` (V, P): each driver's prior box, for the
    reported intervals (:func:`reported_interval`); ``fixed``: the values of the parameters
    not estimated (the ``conditional_on`` column). The one implementation behind the batch
    :func:`estimate` and the online estimator."""
    names = tuple(names)
    theta = pf_model.indicator_view(theta, names)  # clamp_mean = P(clamped) (likelihood "auto")
    has = (n_steps > 0) & np.isfinite(log_evidence) & np.all(np.isfinite(theta), axis=(1, 2))
    if mode == "paper":  # the paper's point estimate: the plain mean of the final particles
        mean = theta.mean(axis=1)
        std = theta.std(axis=1)
    else:
        mean, var = pf_filter.weighted_moments(theta, W)
        std = np.sqrt(var)
    ratio = std / prior_std[None, :]
    ident = (ratio <= IDENT_RATIO) & has[:, None]
    if "v_des" in names:
        ident[:, names.index("v_des")] &= n_free >= MIN_FREE_STEPS
    q05, q95 = reported_interval(theta, W, names, prior_lo, prior_hi, ident, 0.9)
    core = [names.index(p) for p in CORE_PARAMS if p in names]
    core_ok = ident[:, core].any(axis=1) if core else ident.any(axis=1)
    estimable = has & core_ok
    reason = np.where(n_obs < 2, "fewer than 2 frames",
             np.where(n_steps == 0, "no valid step",
             np.where(~has, "degenerate likelihood",
             np.where(~core_ok, "no core parameter identified", ""))))
    cols: dict[str, Any] = {
        "vehicle_id": vehicle_ids, "n_obs": n_obs, "n_steps": n_steps,
        "ess": ess, "log_evidence": log_evidence, "estimable": estimable,
        "reason": reason}
    for k, p in enumerate(names):
        for suffix, arr in (("mean", mean), ("std", std), ("q05", q05), ("q95", q95)):
            cols[f"{p}_{suffix}"] = np.where(has, arr[:, k], np.nan)
        cols[f"{p}_identified"] = ident[:, k]
    for c in ("ess", "log_evidence"):
        cols[c] = np.where(has, cols[c], np.nan)
    if fixed is not None:
        cols["conditional_on"] = np.full(len(vehicle_ids), conditional_on(fixed))  # text, as reason
    return pd.DataFrame(cols), has, mean, std, ident


def _summarise(mdl: pf_model.Model, blocks: list[_Block], mode: str, keep_particles: bool,
               keep_history: bool) -> DriverEstimates:
    names = tuple(mdl.param_names)
    res = pf_filter._concat([b.res for b in blocks])
    theta, W = res.state.theta, res.weights.W
    vids = np.concatenate([b.vehicle_ids for b in blocks])
    V = len(vids)

    def join(key: str) -> np.ndarray | None:
        parts = [getattr(b, key) for b in blocks]
        return None if parts[0] is None else np.concatenate(parts)

    plo, phi = join("prior_lo"), join("prior_hi")
    fixed = mdl.fixed()
    drivers, has, mean, _, ident = drivers_table(
        names, blocks[0].prior_std, mode, vids, theta, W, res.weights.ess,
        res.log_evidence, res.n_steps, join("n_obs"), join("n_free"), prior_lo=plo, prior_hi=phi,
        fixed=fixed)
    out = DriverEstimates(drivers=drivers, param_names=names, fixed=fixed, theta=theta,
                          weights=W, vehicle_ids=vids, has_posterior=has,
                          prior_lo=plo, prior_hi=phi, identified=ident)
    if all(k in res.state.extra for k in RESIDUAL_KEYS):
        out.resid_mean, out.resid_var = res.state.extra["me"], res.state.extra["pee"]
        # the driver's deviation from its posterior-mean IDM at the end (memory_at_end)
        drivers["e_mean"] = np.where(has, res.state.extra["e_now"], np.nan)
        drivers["e_std"] = np.where(has, res.state.extra["e_now_sd"], np.nan)
    particles = None
    if keep_particles:
        N = theta.shape[1]
        pdict: dict[str, Any] = {"vehicle_id": np.repeat(vids[has], N),
                                 "particle": np.tile(np.arange(N), int(has.sum()))}
        for k, p in enumerate(names):
            pdict[p] = theta[has, :, k].ravel()
        pdict["weight"] = W[has].ravel()
        particles = pd.DataFrame(pdict)
    history = None
    if keep_history and res.hist_mean is not None and res.hist_mean.shape[0]:
        Tm = res.hist_mean.shape[0]
        rms = np.sqrt(res.hist_var + (res.hist_mean - mean[None, :, :]) ** 2)  # (T-1, V, P)
        hdict: dict[str, Any] = {"step": np.repeat(np.arange(1, Tm + 1), V),
                                 "frame": np.repeat(blocks[0].frames[1:], V),
                                 "vehicle_id": np.tile(vids, Tm)}
        for k, p in enumerate(names):
            hdict[f"{p}_rms"] = rms[:, :, k].ravel()
        history = pd.DataFrame(hdict)
        history = history[np.tile(has, Tm)].reset_index(drop=True)
    out.drivers, out.particles, out.history = drivers, particles, history
    out.meta = {"mode": mode, "conditional_on": dict(fixed)}
    return out


def conditional_on(fixed: dict[str, float]) -> str:
    """The ``conditional_on`` column: the parameters held at fixed values, ``name=value``
    joined by ``;`` in the drivers table's order (empty when all are estimated). Why: the
    intervals of the estimated parameters hold only if these values are right (measured in
    docs/calibration.md: the recommended configuration on drivers whose a_max and b_pref
    differ from its fixed ones), and a reader of the table must see that."""
    order = [p for p in pf_model.ALL_PARAMS if p in fixed]
    return ";".join(f"{p}={fixed[p]:g}" for p in order)
