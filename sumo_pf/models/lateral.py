"""Lateral motion of the targets: what a controller's ``lateral_speeds(inp)`` returns.

A lateral model is prepared once on the HISTORY window (like a controller) and then gives,
every step, one lateral speed per target (m/s, positive to the LEFT, the project's d
frame); the closed loop realises ``d' = d + vy dt`` exactly in SUMO (moveToXY).

Three models:

* :class:`ConstLateral` (``"const"``): constant lateral velocity, what constant-velocity
  extrapolation does; ``const-speed`` and ``const-accel`` use it. The t0 lateral speed is
  the least-squares slope of d over the last ``window`` s of the history (one-step
  differences of NGSIM-like positions are noise).
* :class:`IntentLateral` (``"intent"``): a lateral-intent filter. A three-state
  Bayes (HMM forward) filter over the lateral intent {keep, left, right} runs on the
  history's lateral speeds (slopes over non-overlapping windows, so the observations are
  roughly independent): under *keep* the lateral speed is N(0, s_keep^2), under
  *left*/*right* N(+-u, s_change^2); intents persist with a mean dwell ``t_switch``. At t0
  an intent whose posterior exceeds ``threshold`` (and whose target lane exists) is
  executed as a smooth lateral move (:func:`change_target`): to the lane centre the
  vehicle approaches from the side (a change finishing), or to the next lane's centre
  once it is ``margin`` m past its own lane's centre in that direction (under way):
  the lateral speed approaches ``sign * min(u_exec, sqrt(2 a_lat rem))`` with lateral
  acceleration at most ``a_lat`` (rem = distance left), ``u_exec`` = the larger of the
  observed t0 lateral speed and the population value ``u``. *keep* brings the lateral
  speed to 0 at the same bounded lateral acceleration (the driver holds the offset).
* :class:`CosineLateral` (``"intent-cos"``): intent's decision, executed as the rest of a
  raised-cosine lane change whose phase and duration are read off the t0 offset and
  lateral speed (tools/tune_lateral_scene.py stage 2).

Why a lateral-intent filter rather than SUMO's LC2013/sublane model: LC2013 decides lane
changes from its own incentives (speed gain, keep-right, cooperation), whose parameters a
3 s history does not identify, and in the sublane model its lateral moves are SUMO's
(maxSpeedLat, latAlignment drift), neither exact nor measured; the closed loop would lose
"SUMO realises exactly what the model commands". A filter on the observed lateral motion
is small, deterministic, exact in SUMO, and can be checked against a known generator. It
predicts only changes that have begun in the history (no incentive model): a change
started after t0 is not predicted by any model here.

Road bound (both models, :func:`bound`): a lateral speed that would push the footprint
past the outer border of the lanes present at the vehicle's position is cut so the
footprint stops at the border; a vehicle already outside (a lane that ends under it) is
not pulled back. So a target never leaves the road by its own lateral motion; off-road
can still come from a partial lane ending under a target that does not merge.

Which of them the IDM models use by default is ``IDM_LATERAL`` in
``sumo_pf/evaluation/controllers.py``, chosen on whole development scenes with lane changes
(``devsynth-lc``) by ``tools/tune_lateral_scene.py``; const-speed and const-accel use const.

Settings (:data:`CONST_DEFAULTS`, :data:`INTENT_DEFAULTS`) were chosen on development data
only: synthetic recordings (``sumo_pf.sumo.synth``, seeds declared in
``tools/tune_lateral.py``) whose instantaneous LC2013 lane changes are replaced by smooth
moves with durations drawn from a declared range, because the development I-80 pairs
have no lateral data. Table: ``tools/tune_lateral.txt``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from sumo_pf.errors import InputError

#: ConstLateral's settings (tools/tune_lateral.txt)
CONST_DEFAULTS: dict[str, float] = {"window": 2.0}
#: IntentLateral's settings (tools/tune_lateral.txt: the grid's lowest pooled 5 s lateral
#: RMSE; s_change, t_switch, a_lat are declared, not tuned; u is a population value)
INTENT_DEFAULTS: dict[str, float] = {
    "window": 0.5,      # s, one lateral-speed observation per window
    "s_keep": 0.2,      # m/s, lateral speed spread while keeping the lane
    "u": 0.6,           # m/s, lateral speed of a lane change (population)
    "s_change": 0.35,   # m/s, its spread
    "t_switch": 8.0,    # s, mean dwell of an intent
    "threshold": 0.95,  # posterior needed to execute a change
    "margin": 0.3,      # m past the lane centre before a change toward the next lane is executed
    "a_lat": 0.5,       # m/s^2, bound on the lateral acceleration of the executed move
}
#: intents, in the filter's state order
INTENTS = ("keep", "left", "right")


@dataclass(frozen=True)
class RoadLanes:
    """A road's lanes as arrays (borders and extent in s). Main lanes continue beyond the
    recorded section (the network has a lead-in and lead-out); partial lanes (aux, ramp)
    exist over [s_start, s_end] only."""

    d_right: np.ndarray
    d_left: np.ndarray
    s_start: np.ndarray
    s_end: np.ndarray

    @classmethod
    def from_road(cls, road: Any) -> "RoadLanes":
        lanes = road.lanes
        main = np.array([l.kind == "main" for l in lanes])
        return cls(d_right=np.array([l.d_right for l in lanes], float),
                   d_left=np.array([l.d_left for l in lanes], float),
                   s_start=np.where(main, -np.inf, [l.s_start for l in lanes]),
                   s_end=np.where(main, np.inf, [l.s_end for l in lanes]))

    def present(self, s: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """(n, lanes) which lanes exist at each position ``s``."""
        s = np.asarray(s, float)[:, None]
        return (s >= self.s_start - tol) & (s <= self.s_end + tol)

    def span(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lowest right and highest left border of the lanes present at each ``s`` (lanes
        of one road are contiguous); (-inf, inf) where none is."""
        p = self.present(s)
        lo = np.min(np.where(p, self.d_right, np.inf), axis=1)
        hi = np.max(np.where(p, self.d_left, -np.inf), axis=1)
        none = ~p.any(axis=1)
        return np.where(none, -np.inf, lo), np.where(none, np.inf, hi)

    def lane_of(self, s: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Index (position in the road's lane list, right to left as SUMO's) of the lane
        present at ``s`` whose borders contain ``d``; outside the road the nearest lane
        present, -1 where none is."""
        s = np.asarray(s, float)
        d = np.asarray(d, float)
        shape = d.shape
        s, d = s.ravel(), d.ravel()
        p = self.present(s)
        centre = 0.5 * (self.d_right + self.d_left)
        inside = p & (d[:, None] >= self.d_right) & (d[:, None] < self.d_left)
        dist = np.where(p, np.abs(d[:, None] - centre), np.inf)
        dist = np.where(inside, -1.0, dist)
        out = np.argmin(dist, axis=1)
        return np.where(p.any(axis=1) & np.isfinite(d), out, -1).reshape(shape)

    def centres(self, s: float) -> np.ndarray:
        """Sorted centres of the lanes present at ``s``."""
        p = self.present(np.array([s]))[0]
        return np.sort(0.5 * (self.d_right[p] + self.d_left[p]))


def bound(vy: np.ndarray, inp: Any) -> np.ndarray:
    """``vy`` cut so the footprint does not cross the road's outer border in this step
    (``inp.d_min`` / ``inp.d_max``: the centre's range on the road); never pulls a vehicle
    already outside back in."""
    vy = np.asarray(vy, dtype=float)
    if inp.d_min is None or inp.d_max is None:
        return vy
    hi = np.maximum(0.0, (inp.d_max - inp.d) / inp.dt)
    lo = np.minimum(0.0, (inp.d_min - inp.d) / inp.dt)
    return np.clip(vy, lo, hi)


def _history(history_tracks: Any, ids: Sequence[int]) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per target: (frames, d) of the history window, time ordered."""
    df = history_tracks.df
    df = df[df["vehicle_id"].isin(list(ids))].sort_values(["vehicle_id", "frame"], kind="stable")
    out = {}
    for vid, g in df.groupby("vehicle_id", sort=False):
        out[int(vid)] = (g["frame"].to_numpy(), g["d"].to_numpy(dtype=float))
    return out


def slope(frames: np.ndarray, d: np.ndarray, dt: float) -> float:
    """Least-squares lateral speed (m/s) of (frames, d); 0 with fewer than 2 points."""
    if len(d) < 2:
        return 0.0
    t = (frames - frames.mean()) * dt
    den = float(np.dot(t, t))
    return float(np.dot(t, d - d.mean()) / den) if den > 0 else 0.0


def last_slope(frames: np.ndarray, d: np.ndarray, dt: float, window: float) -> float:
    """The slope over the last ``window`` s of the history (the t0 lateral speed)."""
    n = max(2, int(round(window / dt)) + 1)
    return slope(frames[-n:], d[-n:], dt)


class ConstLateral:
    """Constant lateral velocity: the t0 lateral speed (slope over the last ``window`` s
    of the history), kept over the horizon, bounded to the road (:func:`bound`)."""

    name = "const"

    def __init__(self, window: float = CONST_DEFAULTS["window"]) -> None:
        self.window = float(window)
        self.vy: np.ndarray = np.zeros(0)
        self.info: dict[str, Any] = {}

    def prepare(self, history_tracks: Any, target_ids: Sequence[int]) -> None:
        """``history_tracks`` None (no history): no lateral motion."""
        if history_tracks is None:
            self.vy = np.zeros(len(target_ids))
            self.info = {"model": self.name, "window_s": self.window, "vy0": {}}
            return
        dt = float(history_tracks.dt)
        hist = _history(history_tracks, target_ids)
        self.vy = np.array([last_slope(*hist[int(v)], dt, self.window) if int(v) in hist else 0.0
                            for v in target_ids])
        self.info = {"model": self.name, "window_s": self.window,
                     "vy0": {str(int(v)): float(x) for v, x in zip(target_ids, self.vy)}}

    def speeds(self, inp: Any) -> np.ndarray:
        return bound(self.vy, inp)


def intent_posterior(vy_obs: np.ndarray, dt_obs: float, s_keep: float, u: float,
                     s_change: float, t_switch: float) -> np.ndarray:
    """Posterior over :data:`INTENTS` after the lateral-speed observations ``vy_obs``
    (one per ``dt_obs`` s), HMM forward pass from a uniform prior; a switch leaves an
    intent with probability dt_obs / t_switch per observation, to either other intent."""
    p_leave = min(0.5, dt_obs / t_switch)
    T = np.full((3, 3), p_leave / 2.0)
    np.fill_diagonal(T, 1.0 - p_leave)
    mu = np.array([0.0, u, -u])
    sd = np.array([s_keep, s_change, s_change])
    post = np.full(3, 1.0 / 3.0)
    for y in np.asarray(vy_obs, float):
        prior = post @ T
        loglik = -0.5 * ((y - mu) / sd) ** 2 - np.log(sd)
        w = prior * np.exp(loglik - loglik.max())
        post = w / w.sum()
    return post


def change_target(centres: np.ndarray, d: float, sign: float, margin: float) -> float:
    """The lane centre a move in direction ``sign`` (+1 left) from ``d`` ends at: the
    nearest centre when approaching it from the side (a change finishing), the next centre
    beyond once the vehicle is at least ``margin`` m past its lane centre in that direction
    (a change under way); NaN in between (too early to tell from wander) or without a lane
    there."""
    if centres.size == 0:
        return float("nan")
    near = float(centres[np.argmin(np.abs(centres - d))])
    offset = sign * (d - near)
    if offset < 0.0:
        return near
    if offset < margin:
        return float("nan")
    beyond = centres[sign * (centres - near) > 0.0]
    if beyond.size == 0:
        return float("nan")
    return float(beyond.min() if sign > 0 else beyond.max())


@dataclass
class _Plan:
    target: float          # d of the lane centre to reach (NaN: keep)
    sign: float
    u_exec: float


class IntentLateral:
    """Lateral-intent filter over {keep, left, right} and smooth execution (module
    docstring). ``info`` records each target's posterior and chosen intent."""

    name = "intent"

    def __init__(self, hold: bool = False, **settings: float) -> None:
        """``hold``: a target whose intent is *keep* holds its t0 lateral offset at once
        (its observed t0 lateral speed taken as noise) instead of braking its lateral
        speed to 0 at ``a_lat``."""
        self.hold = bool(hold)
        unknown = set(settings) - set(INTENT_DEFAULTS)
        if unknown:
            raise InputError(f"unknown intent settings {sorted(unknown)}; known: "
                             f"{', '.join(INTENT_DEFAULTS)}")
        self.settings = {**INTENT_DEFAULTS, **{k: float(v) for k, v in settings.items()}}
        self.plans: list[_Plan] = []
        self.vy: np.ndarray = np.zeros(0)
        self.info: dict[str, Any] = {}

    def observations(self, frames: np.ndarray, d: np.ndarray, dt: float) -> np.ndarray:
        """Lateral speeds over non-overlapping windows of the history, ending at t0."""
        n = max(2, int(round(self.settings["window"] / dt)) + 1)
        out = []
        end = len(d)
        while end - n >= 0:
            out.append(slope(frames[end - n:end], d[end - n:end], dt))
            end -= n - 1
        return np.array(out[::-1])

    def prepare(self, history_tracks: Any, target_ids: Sequence[int]) -> None:
        """``history_tracks`` None (no history): every target keeps its lane."""
        st = self.settings
        if history_tracks is None:
            self._plan([_Plan(np.nan, 0.0, 0.0)] * len(target_ids), np.zeros(len(target_ids)))
            self.info = {"model": self.name, "settings": dict(st), "posterior": {},
                         "intent": {str(int(v)): "keep" for v in target_ids}}
            return
        dt = float(history_tracks.dt)
        lanes = RoadLanes.from_road(history_tracks.road)
        hist = _history(history_tracks, target_ids)
        dt_obs = (max(2, int(round(st["window"] / dt)) + 1) - 1) * dt
        self.plans, vy0, posts, chosen = [], [], {}, {}
        s_last = history_tracks.df.sort_values("frame").groupby("vehicle_id")["s"].last()
        for v in target_ids:
            v = int(v)
            frames, d = hist.get(v, (np.zeros(0, np.int64), np.zeros(0)))
            obs = self.observations(frames, d, dt)
            post = intent_posterior(obs, dt_obs, st["s_keep"], st["u"], st["s_change"],
                                    st["t_switch"])
            vy = obs[-1] if len(obs) else 0.0
            plan = _Plan(np.nan, 0.0, 0.0)
            k = int(np.argmax(post))
            if k > 0 and post[k] > st["threshold"] and len(d):
                sign = 1.0 if k == 1 else -1.0
                target = change_target(lanes.centres(float(s_last.get(v, 0.0))), float(d[-1]),
                                       sign, st["margin"])
                if np.isfinite(target):
                    plan = _Plan(target, sign, max(st["u"], abs(vy)))
                else:
                    k = 0
            else:
                k = 0
            self.plans.append(plan)
            vy0.append(vy)
            posts[str(v)] = [float(p) for p in post]
            chosen[str(v)] = INTENTS[k]
        self._plan(self.plans, np.array(vy0, dtype=float))
        self.info = {"model": self.name, "settings": dict(st), "posterior": posts,
                     "intent": chosen}

    def _plan(self, plans: list[_Plan], vy0: np.ndarray) -> None:
        self.plans = list(plans)
        self.vy = vy0
        self._sign = np.array([p.sign for p in self.plans], dtype=float)
        self._target = np.array([p.target for p in self.plans], dtype=float)
        self._u = np.array([p.u_exec for p in self.plans], dtype=float)

    def speeds(self, inp: Any) -> np.ndarray:
        a_lat = self.settings["a_lat"]
        sign = self._sign
        with np.errstate(invalid="ignore"):
            rem = np.where(sign != 0.0, np.maximum(0.0, sign * (self._target - inp.d)), 0.0)
        des = sign * np.minimum(self._u, np.sqrt(2.0 * a_lat * rem))
        a = a_lat * inp.dt
        vy = self.vy + np.clip(des - self.vy, -a, a)
        # the step that reaches the target lands on it (no overshoot from the discrete lag)
        vy = np.where(sign != 0.0, sign * np.minimum(sign * vy, rem / inp.dt), vy)
        if self.hold:
            vy = np.where(sign != 0.0, vy, 0.0)
        self.vy = bound(vy, inp)
        return self.vy


#: CosineLateral's declared settings (not tuned): a change's duration when the t0 lateral
#: speed does not give one, and the range a duration read off the data is held to (NGSIM's
#: lane changes take 3-5 s; the range is wider so a slow or a quick one stays itself)
COSINE_DEFAULTS: dict[str, float] = {"t_default": 4.0, "t_min": 2.0, "t_max": 8.0}


def cosine_phase(f: float, v_toward: float, width: float, t_default: float, t_min: float,
                 t_max: float) -> tuple[float, float]:
    """(phase u0 in (0, 1), duration T in s) of a raised-cosine change
    d = start + width (1 - cos(pi u)) / 2, u = u0 + t / T, that is the share ``f`` of the
    way at t0 with lateral speed ``v_toward`` (m/s, toward the target lane): the phase
    from f, the duration from dd/dt = width pi sin(pi u) / (2 T); ``t_default`` without a
    speed toward the target."""
    f = min(max(f, 0.02), 0.98)
    u0 = float(np.arccos(1.0 - 2.0 * f) / np.pi)
    if v_toward > 1e-6:
        T = width * np.pi * np.sin(np.pi * u0) / (2.0 * v_toward)
    else:
        T = t_default
    return u0, float(min(max(T, t_min), t_max))


class CosineLateral(IntentLateral):
    """``"intent-cos"``: :class:`IntentLateral`'s decision (the same posterior, threshold
    and target lane), but a change is executed as the REST of a raised-cosine manoeuvre
    between the two lane centres, its phase and duration read off the t0 offset and lateral
    speed (:func:`cosine_phase`), instead of a move at bounded lateral acceleration: a
    change caught half-way keeps its pace and eases into the lane centre as drivers do.
    Each step commands the speed that puts the vehicle on the profile at the step's end."""

    name = "intent-cos"

    def __init__(self, hold: bool = False, **settings: float) -> None:
        own = {k: float(settings.pop(k)) for k in list(settings) if k in COSINE_DEFAULTS}
        super().__init__(hold=hold, **settings)
        self.cos_settings = {**COSINE_DEFAULTS, **own}
        self.profiles: list[tuple[float, float, float, float] | None] = []
        self._k = 0

    def prepare(self, history_tracks: Any, target_ids: Sequence[int]) -> None:
        super().prepare(history_tracks, target_ids)
        self._k = 0
        self.profiles = [None] * len(target_ids)
        if history_tracks is None:
            return
        hist = _history(history_tracks, target_ids)
        cs = self.cos_settings
        profiles = {}
        lanes = RoadLanes.from_road(history_tracks.road)
        widths = lanes.d_left - lanes.d_right
        centres = 0.5 * (lanes.d_left + lanes.d_right)
        for i, (v, plan) in enumerate(zip(target_ids, self.plans)):
            if plan.sign == 0.0 or not np.isfinite(plan.target) or int(v) not in hist:
                continue
            d0 = float(hist[int(v)][1][-1])
            width = float(widths[np.argmin(np.abs(centres - plan.target))])
            start = plan.target - plan.sign * width
            f = plan.sign * (d0 - start) / width
            u0, T = cosine_phase(f, plan.sign * float(self.vy[i]), width, cs["t_default"],
                                 cs["t_min"], cs["t_max"])
            self.profiles[i] = (start, plan.sign * width, u0, T)
            profiles[str(int(v))] = {"phase": u0, "duration_s": T}
        self.info["cosine"] = {"settings": dict(cs), "profiles": profiles}

    def speeds(self, inp: Any) -> np.ndarray:
        vy = np.array(super().speeds(inp), dtype=float)
        t_next = (self._k + 1) * inp.dt
        self._k += 1
        for i, prof in enumerate(self.profiles):
            if prof is None:
                continue
            start, span, u0, T = prof
            u = min(1.0, u0 + t_next / T)
            d_next = start + span * 0.5 * (1.0 - np.cos(np.pi * u))
            vy[i] = (d_next - float(np.asarray(inp.d)[i])) / inp.dt
        self.vy = bound(vy, inp)
        return self.vy


#: name -> factory; "none" = no lateral model (targets keep their t0 lateral offset)
#: ("-hold": a *keep* target holds its offset at once, tools/tune_lateral_scene.py stage 3)
LATERAL_MODELS: dict[str, Any] = {"const": ConstLateral, "intent": IntentLateral,
                                  "intent-cos": CosineLateral,
                                  "intent-hold": lambda: IntentLateral(hold=True),
                                  "intent-cos-hold": lambda: CosineLateral(hold=True)}


def make_lateral(spec: Any) -> Any:
    """A lateral model from its name (``"none"``/None = no lateral model) or an object
    with ``prepare(history_tracks, target_ids)`` and ``speeds(inp)``."""
    if spec is None or spec == "none":
        return None
    if isinstance(spec, str):
        if spec not in LATERAL_MODELS:
            raise InputError(f"unknown lateral model {spec!r}; known: none, "
                             f"{', '.join(LATERAL_MODELS)}")
        return LATERAL_MODELS[spec]()
    for need in ("prepare", "speeds"):
        if not callable(getattr(spec, need, None)):
            raise InputError(f"lateral model {spec!r} has no {need}() method")
    return spec
