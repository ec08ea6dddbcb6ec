"""The particle filter fed one time step at a time: :class:`OnlineEstimator`.

Why: the batch :func:`sumo_pf.estimation.pf.estimate.estimate` needs the whole window in
memory; a running simulation or a long recording delivers frames one by one. The online
estimator keeps, per vehicle present, its particles and its last observation; a vehicle
missing from a frame has left: its row of the drivers table is computed, kept, and its
particles are dropped. Work per vehicle per step is constant (one EKF step over its
particles, and a resampling when its ESS is low); memory is bounded by the vehicles
present (plus one row per vehicle that left). A frame's step of all its vehicles is two
compiled calls over preallocated slot arrays (:mod:`sumo_pf.estimation.online_kernels`:
the EKF row and weights of every vehicle, then resampling + Liu-West of those whose ESS
fell), which release the GIL; only the per-vehicle random draws of a resampling are
numpy calls (each vehicle's own stream).

Same numbers as the batch filter: every step is the batch step (the model's ``loglik``,
the same weight kernel, the same systematic resampling and Liu-West move), and every
vehicle draws from its own random stream ``vehicle_rng(seed, vehicle_id)``, so a vehicle's
result does not depend on which other vehicles share its frames.
:func:`estimate_by_vehicle` is the batch filter with those streams: fed the frames of a
window, the online drivers table equals it bit for bit when the configuration has
``final_moves=0`` and a numeric ``meas_std``. Two settings of the default configuration
need the whole window and cannot be online (docs/online.md measures what they change):

* ``final_moves`` (the resample-moves over the whole window after its last step): not run;
* ``meas_std="auto"`` (each vehicle's position noise from its whole trajectory): online,
  from its first :data:`AUTO_WARMUP_S` seconds.

A vehicle's particles are drawn once its first second is seen (the ``v_des`` prior is
relative to its speed over that second; with ``meas_std="auto"`` after
:data:`AUTO_WARMUP_S`); until then its frames are buffered and then filtered in order.
The paper mode and ``move="mh"`` are refused (the MH move re-runs all the data seen).
Driver memory (``noise="ar1"``) runs online like the iid noise: its latent deviation is one
more per-particle state (``KalmanIDMModel.latent_keys``), stepped, saved and resumed with the
others; the drivers table then has the rho columns, not the batch's ``e_mean``/``e_std``.

Bad input (``update``): a vehicle twice in a frame, or a frame not after the previous
one, is an :class:`~sumo_pf.errors.InputError` and changes nothing. Counted in
:attr:`OnlineEstimator.skipped`, as the batch filter treats them: a NaN position or speed
(the vehicle is absent at that frame: its steps around it are not used), a named leader
that is not in the frame or has a NaN state (the gap is unknown: the step is not used).
A vehicle that left and reappears is an error, or (``on_reappear="skip"``) its rows are
skipped and counted.
"""
from __future__ import annotations

import json
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from sumo_pf.atomic import atomic_file
from sumo_pf.data.schema import BOUNDS
from sumo_pf.data.tracks import NO_LEADER
from sumo_pf.errors import InputError
from sumo_pf.estimation import online_kernels
from sumo_pf.estimation.config import FilterConfig, default_config
from sumo_pf.estimation.pf import estimate as pf_estimate
from sumo_pf.estimation.pf import filter as pf_filter
from sumo_pf.estimation.pf import model as pf_model
from sumo_pf.estimation.pf.kernels.weights import weights_add
from sumo_pf.estimation.pf.observations import Observations, hidden_leader_possible

#: the fastest plausible vehicle (the Tracks schema's bound), m/s, and the slack of the jump
#: check (m): a position step beyond both is no driving
MAX_SPEED = BOUNDS["v"].hi
JUMP_TOLERANCE = 1.0

#: seconds of a vehicle's data its measurement noise is estimated from with meas_std="auto"
AUTO_WARMUP_S = 4.0
#: seconds of a vehicle's data its v_des prior is relative to (model.initial_speed's)
PRIOR_WARMUP_S = 1.0
FORMAT = "sumo-pf online state 1"
#: rows per chunk handed to :attr:`OnlineEstimator.runner`
RUNNER_CHUNK = 128
#: the largest systematic-resampling query (resampling.systematic's clip below 1)
_TOP = float(np.nextafter(1.0, 0.0))
_EXTRA = ("mx", "mv", "pxx", "pxv", "pvv")  # the iid model's; ``self._extra`` is the model's own
_CONST = ("r2", "pvv0", "r", "lo", "hi")
#: per-slot arrays: name -> dtype
_SLOT = {"prev_frame": np.int64, "prev_s": float, "prev_v": float, "prev_lead_s": float,
         "prev_lead_v": float, "prev_lead_len": float, "prev_unknown": bool, "prev_valid": bool,
         "n_obs": np.int64, "n_steps": np.int64, "n_free": np.int64, "n_res": np.int64,
         "log_ev": float, "ess": float, "inited": bool, "active": bool, "j0": np.int64,
         "weighed": bool, "seen_frame": np.int64, "seen_s": float}


def vehicle_rng(seed: int, vehicle_id: int) -> np.random.Generator:
    """The random stream of one vehicle: independent of the others and of their order."""
    return np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF,
                                                         int(vehicle_id) & 0xFFFFFFFFFFFFFFFF]))


def check_order(frame: int, last: int | None) -> None:
    """A frame must come after the previous one (``update``'s check, also run by a caller
    that feeds frames through a worker thread before handing them over)."""
    if last is not None and frame <= last:
        raise InputError(f"frame {frame} is not after the previous frame {last}: time must move forward")


def check_unique(sorted_ids: np.ndarray, frame: int) -> None:
    """A frame holds each vehicle once (``sorted_ids`` sorted)."""
    dup = sorted_ids[1:][sorted_ids[1:] == sorted_ids[:-1]]
    if dup.size:
        raise InputError(f"frame {frame}: vehicle {int(dup[0])} appears twice")


def _check_config(cfg: FilterConfig) -> None:
    if cfg.mode != "default":
        raise InputError(f"online estimation runs the default mode, not {cfg.mode!r} (the paper "
                         f"mode samples its likelihood from one shared stream)")
    if cfg.move != "model":
        raise InputError("online estimation needs move='model': the MH move re-runs all the data "
                         "seen so far (memory and work grow with time)")
    if cfg.n_particles < 2:
        raise InputError(f"--particles must be at least 2, got {cfg.n_particles}")


def estimate_by_vehicle(obs: Observations, config: FilterConfig | None = None,
                        seed: int = 0) -> pf_estimate.DriverEstimates:
    """The batch filter (:func:`sumo_pf.estimation.pf.filter.run`, the settings of
    :func:`~sumo_pf.estimation.pf.estimate.estimate_observations`) with one random stream
    per vehicle: what the online estimator equals (see the module doc)."""
    cfg = default_config() if config is None else config
    _check_config(cfg)
    mdl = pf_estimate.make_model(cfg)
    parts = [pf_filter.run(mdl, obs.subset(np.array([i])), int(cfg.n_particles),
                           vehicle_rng(seed, int(vid)), scheme="systematic", ess_threshold=0.5,
                           move="model", final_moves=cfg.n_final_moves)
             for i, vid in enumerate(obs.vehicle_ids)]
    # the weights and ESS each run's weight kernel left (per vehicle, as the online
    # estimator has them; numpy's exp over a joined array can differ in the last bit by
    # position, which is why filter._concat's recomputed ones are not used)
    W = np.concatenate([p.weights.W for p in parts])
    ess = np.concatenate([p.weights.ess for p in parts])
    res = pf_filter._concat(parts)
    lo, hi = mdl.prior_box(obs)  # type: ignore[attr-defined]  # each row: its vehicle's own box
    drivers, has, _, _, ident = pf_estimate.drivers_table(
        mdl.param_names, mdl.prior_std(obs), cfg.mode, obs.vehicle_ids, res.state.theta, W, ess,
        res.log_evidence, res.n_steps, obs.n_obs, pf_estimate.free_steps(obs), prior_lo=lo,
        prior_hi=hi, fixed=mdl.fixed())
    return pf_estimate.DriverEstimates(drivers=drivers, param_names=tuple(mdl.param_names),
                                       fixed=mdl.fixed(), theta=res.state.theta, weights=W,
                                       vehicle_ids=obs.vehicle_ids, has_posterior=has,
                                       meta={"mode": cfg.mode, "streams": "vehicle",
                                             "conditional_on": dict(mdl.fixed())},
                                       prior_lo=lo, prior_hi=hi, identified=ident)


@dataclass(frozen=True)
class Posterior:
    """One driver now: its drivers-table row, and its particles while it is present
    (None after it left: only the row is kept)."""

    vehicle_id: int
    row: pd.Series
    param_names: tuple[str, ...]
    theta: np.ndarray | None  # (N, P)
    weights: np.ndarray | None  # (N,)


@dataclass
class _Frame:
    frame: int
    vid: np.ndarray
    s: np.ndarray
    v: np.ndarray
    lead_s: np.ndarray
    lead_v: np.ndarray
    lead_len: np.ndarray
    unknown: np.ndarray
    #: rows whose position jumps now / whose vehicle jumped earlier (see update)
    jump: np.ndarray
    after_jump: np.ndarray


def _col(frame: Any, name: str, n: int, default: float | None = None) -> np.ndarray:
    if name in frame:
        return np.asarray(frame[name], dtype=float).reshape(-1)
    if default is None:
        raise InputError(f"a frame needs the column {name!r}")
    return np.full(n, default)


class OnlineEstimator:
    """Streaming drivers table (see the module doc).

    ``config``: a :class:`FilterConfig` (None: :func:`default_config`); ``dt`` the time
    step in s (frames are numbered in steps of ``dt``); ``vehicles``: the ids to estimate
    (None: every vehicle in the frames; the others still serve as leaders); ``view_end``:
    the end s of the recorded section (a recording's ``road.s_max``, as the batch's
    ``from_tracks``): near it a missing leader is no evidence of free road
    (:func:`~sumo_pf.estimation.pf.observations.hidden_leader_possible`); None (live
    SUMO, whose network is the whole road): no end."""

    #: runs ``fn(lo, hi)`` over chunks of :data:`RUNNER_CHUNK` rows covering ``range(n)``
    #: (``runner(fn, n)``), in any order and threads, returning when all are done; None: one
    #: call per step. ``LiveEstimator``'s worker thread sets it, so that the caller's thread
    #: takes chunks while it waits to hand over its next frame.
    runner: Callable[[Callable[[int, int], None], int], None] | None = None

    def __init__(self, config: FilterConfig | None = None, dt: float = 0.1, seed: int = 0,
                 vehicles: Sequence[int] | None = None, on_reappear: str = "error",
                 capacity: int = 64, view_end: float | None = None) -> None:
        self.config = default_config() if config is None else config
        _check_config(self.config)
        if not (np.isfinite(dt) and dt > 0):
            raise InputError(f"time step must be positive, got {dt!r}")
        if on_reappear not in ("error", "skip"):
            raise InputError(f"on_reappear must be 'error' or 'skip', not {on_reappear!r}")
        self.dt, self.seed, self.on_reappear = float(dt), int(seed), on_reappear
        self.view_end = None if view_end is None else float(view_end)
        self.vehicles = None if vehicles is None else frozenset(int(x) for x in vehicles)
        self.model = pf_estimate.make_model(self.config)
        self.names = tuple(self.model.param_names)
        self._extra = tuple(self.model.latent_keys)  # type: ignore[attr-defined]
        self.N, self.P = int(self.config.n_particles), len(self.names)
        m_prior = max(1, int(round(PRIOR_WARMUP_S / self.dt))) if self.config.v_des_prior is not None else 1
        m_auto = max(1, int(round(AUTO_WARMUP_S / self.dt))) if self.config.meas_std == "auto" else 1
        self.warmup = max(m_prior, m_auto)  # frames from a vehicle's first present one
        self.frame0: int | None = None
        self.last_frame: int | None = None
        self.skipped: Counter[str] = Counter()
        self._slot: dict[int, int] = {}
        self._rng: dict[int, np.random.Generator] = {}
        self._buf: dict[int, list[tuple]] = {}
        self._left: set[int] = set()
        #: vehicles ended by a position jump (their later rows are skipped, whatever on_reappear)
        self._jumped: set[int] = set()
        self._done: list[pd.DataFrame] = []
        self._pending: list[tuple] = []
        self._n_done = 0
        self._prior_std = np.asarray(self.model.prior_std(None), dtype=float)  # type: ignore[arg-type]
        names = self.model.param_names
        # a latent restart of driver memory sets its deviation's variance to sigma^2
        self._sig_col = names.index("sigma") if "sigma" in names else -1
        self._sig_fixed = 0.0 if "sigma" in names else float(self.model.fixed_values["sigma"])  # type: ignore[attr-defined]
        self._alloc(max(1, int(capacity)))
        self._shrink_a = float(self.model._liu_west_args(self.state, np.zeros(0, dtype=np.int64))[0])  # type: ignore[attr-defined]

    # -- storage ---------------------------------------------------------------------
    def _alloc(self, C: int) -> None:
        """Room for ``C`` vehicles present (doubled when full; a slot is reused when its
        vehicle leaves). The latent arrays are rows of one (L, C, N) array (the step
        kernels take them together), ``state.extra`` holds views of it."""
        N, P = self.N, self.P
        old = getattr(self, "_cap", 0)
        theta = np.zeros((C, N, P))
        lat = np.zeros((len(self._extra), C, N))
        const = {k: np.zeros((C, P if k in ("lo", "hi") else 1)) for k in _CONST}
        logw = np.full((C, N), -np.log(N))
        W = np.full((C, N), 1.0 / N)
        slots = {k: np.zeros(C, dtype=t) for k, t in _SLOT.items()}
        if old:
            theta[:old] = self.state.theta
            lat[:, :old] = self._lat
            for k in _CONST:
                const[k][:old] = self.state.const[k]
            logw[:old], W[:old] = self.logw, self.W
            for k in _SLOT:
                slots[k][:old] = self.slots[k]
        self._lat = lat
        self.state = pf_model.State(theta=theta, extra={k: lat[m] for m, k in enumerate(self._extra)},
                                    const=const)
        self.logw, self.W, self.slots, self._cap = logw, W, slots, C
        self._zeros = np.zeros((C, N))
        self._need = np.zeros(C, dtype=np.int64)
        self._free = sorted(set(range(C)) - set(self._slot.values()), reverse=True)

    def _new_slot(self, vid: int) -> int:
        if not self._free:
            self._alloc(2 * self._cap)
        i = self._free.pop()
        for k, t in _SLOT.items():
            self.slots[k][i] = np.zeros((), dtype=t)
        self.slots["prev_frame"][i] = -1
        self.slots["seen_frame"][i] = -1  # no position seen yet (the jump check's reference)
        self.slots["j0"][i] = -1
        self.slots["active"][i] = True
        self._slot[vid] = i
        self._rng[i] = vehicle_rng(self.seed, vid)
        self._buf[i] = []
        return i

    # -- input -----------------------------------------------------------------------
    def _parse(self, frame: Any, frame_number: int | None) -> _Frame:
        if not hasattr(frame, "__getitem__") or "vehicle_id" not in frame:
            raise InputError("a frame needs the column 'vehicle_id'")
        ids = np.asarray(frame["vehicle_id"]).reshape(-1)
        if ids.size and not np.issubdtype(ids.dtype, np.integer):
            raise InputError("vehicle ids must be integers")
        vid = ids.astype(np.int64)
        n = vid.size
        if frame_number is None:
            if "frame" in frame and n:
                fr = np.unique(np.asarray(frame["frame"], dtype=np.int64))
                if fr.size != 1:
                    raise InputError(f"one frame holds one frame number, got {fr[:5].tolist()}")
                frame_number = int(fr[0])
            elif self.last_frame is not None:
                frame_number = self.last_frame + 1
            else:
                frame_number = 0
        f = int(frame_number)
        check_order(f, self.last_frame)
        order = np.argsort(vid, kind="stable")
        sv = vid[order]
        check_unique(sv, f)
        s, v = _col(frame, "s", n), _col(frame, "v", n)
        jump, after = self._jumps(vid, s, f)
        if "lead_s" in frame:  # the observation form: the leader's state given
            lead_s, lead_v = _col(frame, "lead_s", n), _col(frame, "lead_v", n)
            lead_len = _col(frame, "lead_length", n)
            named = np.isfinite(lead_s) | np.isfinite(lead_v)
        else:  # the Tracks form: the leader looked up in the same frame
            lid = (np.asarray(frame["leader_id"], dtype=np.int64).reshape(-1) if "leader_id" in frame
                   else np.full(n, NO_LEADER, dtype=np.int64))
            length = _col(frame, "length", n, default=None if "leader_id" in frame else 0.0)
            named = lid != NO_LEADER
            pos = np.minimum(np.searchsorted(sv, lid), max(n - 1, 0))
            found = named & (sv[pos] == lid) if n else named
            j = order[pos]
            found &= ~(jump | after)[j] if n else found  # a leader that jumped is no leader
            lead_s = np.where(found, s[j], np.nan)
            lead_v = np.where(found, v[j], np.nan)
            lead_len = np.where(found, length[j], np.nan)
        known = np.isfinite(lead_s) & np.isfinite(lead_v) & np.isfinite(lead_len)
        unknown = named & ~known
        if self.view_end is not None:  # no leader, but one may be beyond the recorded view
            unknown |= ~named & hidden_leader_possible(self.view_end - s, v)
        return _Frame(f, vid, s, v, np.where(named, lead_s, np.nan), np.where(named, lead_v, np.nan),
                      np.where(named, lead_len, np.nan), unknown, jump, after)

    def _jumps(self, vid: np.ndarray, s: np.ndarray, f: int) -> tuple[np.ndarray, np.ndarray]:
        """Rows whose position moved further than any vehicle drives since its last frame
        (a teleport, a replayed vehicle taken off the network), and rows of vehicles that
        did so before: neither is driving."""
        ids = vid.tolist()
        after = np.array([x in self._jumped for x in ids], dtype=bool)
        slot = np.array([self._slot.get(x, -1) for x in ids], dtype=np.int64)
        seen_f = np.where(slot >= 0, self.slots["seen_frame"][slot], -1)
        seen_s = self.slots["seen_s"][slot]
        reach = MAX_SPEED * self.dt * np.maximum(f - seen_f, 1) + JUMP_TOLERANCE
        step = s - seen_s
        with np.errstate(invalid="ignore"):
            ok = (step >= -JUMP_TOLERANCE) & (step <= reach)
        jump = ~after & (seen_f >= 0) & np.isfinite(s) & ~ok
        return jump, after

    def update(self, frame: Any, frame_number: int | None = None) -> None:
        """Take one time step: ``frame`` maps column names to one value per vehicle present
        (a DataFrame or a dict of arrays): ``vehicle_id``, ``s``, ``v`` and either
        ``leader_id`` + ``length`` (the Tracks columns; leaders looked up in the frame) or
        ``lead_s``, ``lead_v``, ``lead_length`` (NaN = no leader). The frame number comes
        from ``frame_number``, the ``frame`` column, or the previous one + 1."""
        fr = self._parse(frame, frame_number)
        ids = fr.vid.tolist()
        mine = (np.ones(fr.vid.size, dtype=bool) if self.vehicles is None
                else np.array([x in self.vehicles for x in ids], dtype=bool))
        after = mine & fr.after_jump
        self.skipped["after_position_jump"] += int(after.sum())
        mine &= ~after
        back = mine & np.array([x in self._left for x in ids], dtype=bool)
        if back.any():
            if self.on_reappear == "error":
                raise InputError(f"frame {fr.frame}: vehicle {int(fr.vid[back][0])} reappears after "
                                 f"it left (a vehicle missing from a frame has left)")
            self.skipped["reappeared"] += int(back.sum())
            mine &= ~back
        # a position that moves further than any vehicle drives in the frames since its last
        # one (a teleport, a replayed vehicle taken off the network) ends the vehicle: it is
        # summarised as it was, and this row and its later ones are skipped and counted
        jump = mine & fr.jump
        if jump.any():
            self.skipped["position_jump"] += int(jump.sum())
            for vid in fr.vid[jump].tolist():
                if vid in self._slot:
                    self._finish_vehicle(int(vid))
                self._jumped.add(int(vid))
            mine &= ~jump
        # nothing above changed the state: from here on the frame is taken
        present = np.isfinite(fr.s) & np.isfinite(fr.v)
        self.skipped["nan_state"] += int((mine & ~present).sum())
        self.skipped["leader_missing"] += int((mine & present & fr.unknown).sum())
        if self.frame0 is None:
            self.frame0 = fr.frame
        here = set(fr.vid[mine].tolist())
        for vid in [x for x in self._slot if x not in here]:
            self._finish_vehicle(vid)
        self.last_frame = fr.frame
        idx = np.flatnonzero(mine)
        get = self._slot.get
        slots = np.array([i if (i := get(x)) is not None else self._new_slot(x)
                          for x in fr.vid[idx].tolist()], dtype=np.int64)
        seen = present[idx]
        self.slots["seen_frame"][slots[seen]] = fr.frame
        self.slots["seen_s"][slots[seen]] = fr.s[idx[seen]]
        inited = self.slots["inited"][slots]
        self._step(slots[inited], fr, idx[inited])
        for k, i in zip(idx[~inited], slots[~inited]):
            self._buf[int(i)].append((fr.frame, fr.s[k], fr.v[k], fr.lead_s[k], fr.lead_v[k],
                                      fr.lead_len[k], bool(fr.unknown[k])))
            sl = self.slots
            if sl["j0"][i] < 0 and present[k]:
                sl["j0"][i] = fr.frame
            if sl["j0"][i] >= 0 and fr.frame >= sl["j0"][i] + self.warmup - 1:
                self._init(int(i))

    # -- the filter ------------------------------------------------------------------
    def _run(self, fn: Callable[[int, int], None], n: int) -> None:
        """``fn(lo, hi)`` over chunks covering ``range(n)`` rows: one call, or through
        :attr:`runner` (the rows of a step are independent, so any order and thread
        gives the same bits)."""
        if self.runner is None or n < 2 * RUNNER_CHUNK:
            fn(0, n)
        else:
            self.runner(fn, n)

    def _step(self, rows: np.ndarray, fr: _Frame, k: np.ndarray) -> None:
        """One filter step prev -> this frame for the initialised slots ``rows`` (their
        data at positions ``k`` of ``fr``): the batch loop body of filter.run, for all of
        them in one kernel call (:func:`~sumo_pf.estimation.online_kernels.step_rows`,
        or one per chunk of rows through :attr:`runner`), then the resampling of those
        whose ESS fell below half."""
        if rows.size == 0:
            return
        sl, st, mdl = self.slots, self.state, self.model
        rows = np.ascontiguousarray(rows, dtype=np.int64)
        k = np.ascontiguousarray(k, dtype=np.int64)
        r2, pvv0 = st.const["r2"].reshape(-1), st.const["pvv0"].reshape(-1)
        need = self._need
        found: dict[int, int] = {}

        def part(a: int, b: int) -> None:  # rows a:b, their resampling slots to need[a:...]
            found[a] = online_kernels.step_rows(
                rows[a:b], k[a:b], int(fr.frame), fr.s, fr.v, fr.lead_s, fr.lead_v, fr.lead_len,
                fr.unknown, st.theta, mdl._cols, mdl._rcol, mdl._fixed_arr, self._sig_col,  # type: ignore[attr-defined]
                self._sig_fixed, self._lat, r2, pvv0, sl["prev_frame"], sl["prev_s"], sl["prev_v"],
                sl["prev_lead_s"], sl["prev_lead_v"], sl["prev_lead_len"], sl["prev_unknown"],
                sl["prev_valid"], sl["n_obs"], self.logw, self.W, sl["ess"], sl["weighed"],
                sl["log_ev"], sl["n_steps"], sl["n_free"], 0.5 * self.N, self.dt, need[a:b])

        self._run(part, rows.size)
        todo = [need[a:a + c] for a, c in sorted(found.items()) if c]
        if todo:
            self._resample_rows(np.concatenate(todo))

    def _resample_rows(self, rows: np.ndarray) -> None:
        """Systematic resampling and the Liu-West move of slots ``rows``, each from its own
        stream in the batch's order (its resampling uniform, then its move's normals),
        drawn here and applied in one kernel call
        (:func:`~sumo_pf.estimation.online_kernels.resample_rows`, or one per chunk)."""
        N, P = self.N, self.P
        u = np.empty(rows.size)
        eps = np.empty((rows.size, N, P))
        for k, r in enumerate(rows.tolist()):
            rng = self._rng[r]
            u[k] = rng.random()
            rng.standard_normal(out=eps[k])
        c, sl = self.state.const, self.slots
        logw0 = float(-np.log(N))

        def part(a: int, b: int) -> None:
            online_kernels.resample_rows(rows[a:b], u[a:b], eps[a:b], _TOP, self.W, self.logw,
                                         sl["ess"], sl["n_res"], self.state.theta, self._lat,
                                         c["lo"], c["hi"], self._shrink_a, logw0)

        self._run(part, rows.size)

    def _reset(self, rows: np.ndarray) -> None:  # Weights.reset
        self.logw[rows] = -np.log(self.N)
        self.W[rows] = 1.0 / self.N
        self.slots["ess"][rows] = float(self.N)

    def _init(self, i: int) -> None:
        """Draw slot ``i``'s particles from its buffered first frames (as the batch's
        model.initial over the window would) and filter the buffered steps."""
        buf = self._buf.pop(i)
        f0 = buf[0][0]
        T = buf[-1][0] - f0 + 1
        cols = np.full((6, T), np.nan)
        for rec in buf:
            cols[:, rec[0] - f0] = rec[1:]
        small = Observations(vehicle_ids=np.zeros(1, dtype=np.int64), frames=np.arange(T, dtype=np.int64),
                             dt=self.dt, s=cols[0:1], v=cols[1:2], a=np.full((1, T), np.nan),
                             lead_s=cols[2:3], lead_v=cols[3:4], lead_length=cols[4:5],
                             lead_unknown=cols[5:6] == 1.0)
        st = self.model.initial(small, self.N, self._rng[i])
        self.state.theta[i] = st.theta[0]
        for k in self._extra:
            self.state.extra[k][i] = st.extra[k][0]
        for k in _CONST:
            self.state.const[k][i] = st.const[k][0]
        self._reset(np.array([i]))
        sl = self.slots
        sl["inited"][i] = True
        if f0 != self.frame0:  # a vehicle that came after the window's first step
            self._weigh_first(i)
        rr = np.array([i], dtype=np.int64)
        fake = _Frame(0, np.zeros(1, dtype=np.int64), *(np.zeros(1) for _ in range(5)), np.zeros(1, dtype=bool),
                      np.zeros(1, dtype=bool), np.zeros(1, dtype=bool))
        for rec in buf:
            fake.frame = rec[0]
            fake.s[0], fake.v[0], fake.lead_s[0], fake.lead_v[0], fake.lead_len[0] = rec[1:6]
            fake.unknown[0] = rec[6]
            if sl["prev_frame"][i] < 0:  # the first record: nothing to step from
                sl["prev_frame"][i] = rec[0]
                sl["prev_s"][i], sl["prev_v"][i] = rec[1], rec[2]
                sl["prev_lead_s"][i], sl["prev_lead_v"][i], sl["prev_lead_len"][i] = rec[3:6]
                sl["prev_unknown"][i] = rec[6]
                sl["n_obs"][i] += bool(np.isfinite(rec[1]) and np.isfinite(rec[2]))
                continue
            self._step(rr, fake, np.zeros(1, dtype=np.int64))

    def _weigh_first(self, i: int) -> None:
        """The batch filter's first step weighs every vehicle of the window, with zero
        log-likelihoods where it has no data (rounding may move its log weights): the same
        for slot ``i``, which had no step at the window's first step."""
        sl = self.slots
        inc = np.empty(self._cap)
        todo = np.zeros(self._cap, dtype=bool)
        todo[i] = True
        weights_add(self.logw, self._zeros, inc, self.W, sl["ess"], todo)
        sl["log_ev"][i] += inc[i]
        sl["weighed"][i] = True

    #: vehicles that left, summarised together (one drivers_table call per this many: a
    #: call costs ~2 ms, mostly per call, not per row)
    PENDING = 64
    _ROW = ("ess", "log_ev", "n_steps", "n_obs", "n_free")

    def _rows(self, slots: np.ndarray, vids: np.ndarray) -> pd.DataFrame:
        sl, const = self.slots, self.state.const
        return self._table(vids, self.state.theta[slots], self.W[slots], const["lo"][slots],
                           const["hi"][slots], *(sl[k][slots] for k in self._ROW))

    def _table(self, vids: np.ndarray, theta: np.ndarray, W: np.ndarray, lo: np.ndarray,
               hi: np.ndarray, ess: np.ndarray, log_ev: np.ndarray, n_steps: np.ndarray,
               n_obs: np.ndarray, n_free: np.ndarray) -> pd.DataFrame:
        df, _, _, _, _ = pf_estimate.drivers_table(
            self.names, self._prior_std, "default", vids, theta, W, ess, log_ev, n_steps, n_obs,
            n_free, prior_lo=lo, prior_hi=hi, fixed=self.model.fixed())
        return df

    def _finish_vehicle(self, vid: int) -> None:
        """Vehicle ``vid`` left: its summary is kept (its row is made with the next
        :data:`PENDING` ones, or at :meth:`drivers`), its slot freed."""
        i = self._slot.pop(vid)
        if not self.slots["inited"][i]:
            self._init(i)
        if not self.slots["weighed"][i]:  # it left before the window's second frame
            self._weigh_first(i)
        sl, const = self.slots, self.state.const
        self._pending.append((vid, self.state.theta[i].copy(), self.W[i].copy(), const["lo"][i].copy(),
                              const["hi"][i].copy(), *(sl[k][i] for k in self._ROW)))
        self._n_done += 1
        if len(self._pending) >= self.PENDING:
            self._flush()
        self.slots["active"][i] = False
        del self._rng[i]
        self._left.add(vid)
        self._free.append(i)

    def _flush(self) -> None:
        """The rows of the vehicles that left since the last flush."""
        if not self._pending:
            return
        cols = list(zip(*self._pending))
        self._pending = []
        self._done.append(self._table(np.array(cols[0], dtype=np.int64),
                                      *(np.stack(c) for c in cols[1:5]),
                                      *(np.array(c, dtype=self.slots[k].dtype)
                                        for k, c in zip(self._ROW, cols[5:]))))
        if len(self._done) >= 16:
            self._done = [pd.concat(self._done, ignore_index=True)]

    # -- output ----------------------------------------------------------------------
    def finish(self) -> None:
        """End of the data: vehicles still in their first second get their particles from
        what was seen (as the batch filter over the same window would); call before the
        final :meth:`drivers` when comparing with the batch."""
        for i in [i for i in self._slot.values() if not self.slots["inited"][i]]:
            self._init(i)

    @property
    def present(self) -> list[int]:
        """The vehicles being estimated now (in the last frame)."""
        return sorted(self._slot)

    def drivers(self) -> pd.DataFrame:
        """The drivers table (``sumo-pf estimate``'s columns), one row per vehicle seen,
        sorted by id; a vehicle still in its first second has NaN estimates and the
        reason "warming up"."""
        self._flush()
        parts = list(self._done)
        now = [(v, i) for v, i in self._slot.items() if self.slots["inited"][i]]
        warm = [v for v, i in self._slot.items() if not self.slots["inited"][i]]
        if now:
            parts.append(self._rows(np.array([i for _, i in now], dtype=np.int64),
                                    np.array([v for v, _ in now], dtype=np.int64)))
        if warm:
            parts.append(self._warming(np.array(warm, dtype=np.int64)))
        if not parts:
            return self._rows(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
        df = pd.concat(parts, ignore_index=True) if len(parts) > 1 else parts[0].copy()
        return df.sort_values("vehicle_id", kind="stable").reset_index(drop=True)

    def _warming(self, vids: np.ndarray) -> pd.DataFrame:
        df = self._rows(np.zeros(vids.size, dtype=np.int64), vids)
        df["n_obs"] = [sum(1 for r in self._buf[self._slot[int(v)]] if np.isfinite(r[1]) and np.isfinite(r[2]))
                       for v in vids]
        df["n_steps"] = 0
        for c in df.columns:
            if c.endswith(("_mean", "_std", "_q05", "_q95")) or c in ("ess", "log_evidence"):
                df[c] = np.nan
            elif c.endswith("_identified") or c == "estimable":
                df[c] = False
        df["reason"] = "warming up"
        return df

    def posterior(self, vehicle_id: int) -> Posterior:
        """The driver's row now, with its particles while it is present."""
        vid = int(vehicle_id)
        table = self.drivers()
        hit = table.index[table["vehicle_id"] == vid]
        if hit.empty:
            raise InputError(f"vehicle {vid} has not been seen")
        row = table.loc[hit[0]]
        i = self._slot.get(vid)
        if i is None or not self.slots["inited"][i]:
            return Posterior(vid, row, self.names, None, None)
        return Posterior(vid, row, self.names, self.state.theta[i].copy(), self.W[i].copy())

    # -- save / resume ---------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """Everything needed to resume, atomically (``.npz``, no pickles): a resumed
        estimator gives the same numbers as one that never stopped."""
        cfg = asdict(self.config)
        meta = {"format": FORMAT, "config": cfg, "dt": self.dt, "seed": self.seed,
                "vehicles": None if self.vehicles is None else sorted(self.vehicles),
                "on_reappear": self.on_reappear, "frame0": self.frame0, "last_frame": self.last_frame,
                "skipped": dict(self.skipped), "slot": {str(k): v for k, v in self._slot.items()},
                "rng": {str(k): g.bit_generator.state for k, g in self._rng.items()},
                "buf": {str(k): [[float(x) if isinstance(x, float) else x for x in r] for r in b]
                        for k, b in self._buf.items()},
                "left": sorted(self._left), "capacity": self._cap,
                "jumped": sorted(self._jumped), "view_end": self.view_end}
        arrays: dict[str, np.ndarray] = {"theta": self.state.theta, "logw": self.logw, "W": self.W}
        arrays.update({f"extra_{k}": v for k, v in self.state.extra.items()})
        arrays.update({f"const_{k}": v for k, v in self.state.const.items()})
        arrays.update({f"slot_{k}": v for k, v in self.slots.items()})
        self._flush()
        done = pd.concat(self._done, ignore_index=True) if self._done else None
        if done is not None:
            meta["done_columns"] = list(done.columns)
            for c in done.columns:
                col = done[c].to_numpy()
                arrays[f"done_{c}"] = col.astype(str) if col.dtype == object else col
        arrays["meta"] = np.array(json.dumps(meta))
        with atomic_file(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **arrays)

    @classmethod
    def load(cls, path: str | Path) -> "OnlineEstimator":
        """An estimator saved by :meth:`save`, ready for the next frame."""
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
            meta = json.loads(str(data.pop("meta")))
        except (OSError, ValueError, KeyError) as exc:
            raise InputError(f"not an online estimator state: {exc}", file=path) from None
        if meta.get("format") != FORMAT:
            raise InputError("not an online estimator state (format)", file=path)
        c = meta["config"]
        for k in ("params", "v_des_prior"):
            if c.get(k) is not None:
                c[k] = tuple(c[k])
        c["bounds"] = {k: tuple(v) for k, v in c["bounds"].items()}
        est = cls(FilterConfig(**c), dt=meta["dt"], seed=meta["seed"], vehicles=meta["vehicles"],
                  on_reappear=meta["on_reappear"], capacity=meta["capacity"],
                  view_end=meta.get("view_end"))
        est.state.theta[...] = data["theta"]
        est.logw[...], est.W[...] = data["logw"], data["W"]
        for k in est._extra:
            est.state.extra[k][...] = data[f"extra_{k}"]
        for k in _CONST:
            est.state.const[k][...] = data[f"const_{k}"]
        for k in _SLOT:
            est.slots[k][...] = data[f"slot_{k}"]
        est.frame0, est.last_frame = meta["frame0"], meta["last_frame"]
        est.skipped = Counter(meta["skipped"])
        est._slot = {int(k): int(v) for k, v in meta["slot"].items()}
        for k, st in meta["rng"].items():
            g = np.random.Generator(np.random.PCG64())
            g.bit_generator.state = st
            est._rng[int(k)] = g
        est._buf = {int(k): [tuple(r) for r in b] for k, b in meta["buf"].items()}
        est._left = set(meta["left"])
        est._jumped = set(meta.get("jumped", []))
        est._free = sorted(set(range(est._cap)) - set(est._slot.values()), reverse=True)
        if "done_columns" in meta:
            ref = est._rows(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
            done = pd.DataFrame({col: data[f"done_{col}"] for col in meta["done_columns"]})
            done["reason"] = done["reason"].astype(object)
            est._done = [done.astype(ref.dtypes.to_dict())]
            est._n_done = len(done)
        return est


def frames_of(tracks: Any, frame_start: int | None = None,
              frame_end: int | None = None) -> Mapping[int, pd.DataFrame]:
    """The frames of a Tracks table (or of a window of it) in order: what to feed
    :meth:`OnlineEstimator.update` to replay a recording."""
    df = tracks.df
    f = df["frame"].to_numpy()
    lo = int(f.min()) if frame_start is None else int(frame_start)
    hi = int(f.max()) if frame_end is None else int(frame_end)
    win = df[(f >= lo) & (f <= hi)].sort_values(["frame", "vehicle_id"], kind="stable")
    return {int(k): g for k, g in win.groupby("frame", sort=True)}
