"""Driver models that need no estimation: what each target does, given what SUMO shows it.

A controller is a small object with

* ``prepare(history_tracks, target_ids, rng)``: called once before the horizon with the
  Tracks of the HISTORY window only (so a model can never see the evaluation window);
* ``accelerations(inp) -> np.ndarray``: called every step with a :class:`ControlInput`
  of all targets at once (arrays, vectorised), returns one acceleration per target (m/s^2).

* ``lateral_speeds(inp) -> np.ndarray | None`` (optional): one lateral speed per target
  (m/s, positive to the left), realised exactly by the closed loop; ``None`` = the model
  has no lateral model and its targets keep their t0 lateral offset (as before lateral
  motion existed). :class:`Base` delegates it to ``self.lateral`` (a model of
  :mod:`sumo_pf.models.lateral`, chosen by the ``lateral`` option: ``"none"``, ``"const"``,
  ``"intent"``; each class declares its default in ``default_lateral``).

``follows_recording = True`` marks the sanity model ``replay``: its targets are left to the
replay engine, so the whole measurement chain must report zero error. A plug-in whose
``accelerations`` takes named arrays (``v, gap, v_lead, a_prev, dt``...) instead of one
input is wrapped by :func:`adapt` (e.g. :class:`sumo_pf.models.blackbox.BlackBoxPolicy`).
The particle-filter model, which needs the estimation, lives in
:mod:`sumo_pf.evaluation.controllers` with the registry of names.
"""
from __future__ import annotations

import inspect
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, Sequence, runtime_checkable

import numpy as np

from sumo_pf.data.tracks import Tracks
from sumo_pf.errors import InputError
from sumo_pf.models.idm import PRESETS, IDMParams, clamp_accel, idm_accel
from sumo_pf.models.lateral import make_lateral
from sumo_pf.models.population import POPULATION_FILE, load_population

CONST_ACCEL = 1.0  # m/s^2, the paper's constant-acceleration baseline
#: where a sampled noise term meets SUMO's clamps (:class:`IDMController`)
NOISE_CLIPS: tuple[str, ...] = ("sumo", "physical")


@dataclass(frozen=True)
class ControlInput:
    """What the targets see at one step, read from SUMO; one entry per target, in
    ``ids`` order. ``gap`` is the bumper-to-bumper gap to the leader (``inf`` = none) and
    ``v_lead`` the leader's speed (NaN = none). ``neighbours`` is filled only for
    controllers that set ``wants_neighbours`` (name -> array: gap / speed of the leader
    and follower on the left and right lanes, ``inf``/NaN when absent).

    For lateral models (defaults keep plug-ins built before them working): ``vy`` the
    lateral speed realised in the previous step (at step 0 the recorded one), ``width``,
    ``d_min`` / ``d_max`` the range of the lateral centre that keeps the footprint inside
    the outer borders of the lanes present at ``s``, and ``lane_right`` / ``lane_left``
    the borders of the current lane (all m, the d frame)."""

    ids: np.ndarray        # Tracks vehicle ids (int64)
    v: np.ndarray
    gap: np.ndarray
    v_lead: np.ndarray
    a: np.ndarray          # acceleration realised in the previous step
    s: np.ndarray          # front bumper along the road (SUMO x)
    d: np.ndarray          # lateral centre (SUMO y)
    lane: np.ndarray       # SUMO lane index, 0 = rightmost
    length: np.ndarray
    dt: float
    step: int              # 0 = the step that starts at t0
    neighbours: dict[str, np.ndarray] | None = None
    vy: np.ndarray | None = None
    width: np.ndarray | None = None
    d_min: np.ndarray | None = None
    d_max: np.ndarray | None = None
    lane_right: np.ndarray | None = None
    lane_left: np.ndarray | None = None

    @property
    def a_prev(self) -> np.ndarray:
        return self.a


@runtime_checkable
class Controller(Protocol):
    name: str

    def prepare(self, history_tracks: Tracks, target_ids: Sequence[int],
                rng: np.random.Generator) -> None: ...

    def accelerations(self, inp: ControlInput) -> np.ndarray: ...


class Base:
    """Defaults shared by the built-in models (none of them needs neighbours).

    ``lateral`` (option; default the class's ``default_lateral``) is the lateral model:
    ``"none"`` keeps the targets' t0 lateral offset, the only behaviour before lateral
    motion existed; the name or an object of :mod:`sumo_pf.models.lateral`."""

    name = "base"
    follows_recording = False
    wants_neighbours = False
    default_lateral: str = "none"

    def __init__(self, lateral: Any = None, **_: Any) -> None:
        self.info: dict[str, Any] = {}
        self.lateral = make_lateral(self.default_lateral if lateral is None else lateral)

    def prepare(self, history_tracks: Tracks, target_ids: Sequence[int],
                rng: np.random.Generator) -> None:
        self.ids = np.asarray(target_ids, dtype=np.int64)
        if self.lateral is not None:
            self.lateral.prepare(history_tracks, target_ids)

    def lateral_speeds(self, inp: ControlInput) -> np.ndarray | None:
        """Lateral speeds (m/s, + left) from the lateral model; None without one."""
        return None if self.lateral is None else self.lateral.speeds(inp)

    def lateral_info(self) -> dict[str, Any] | None:
        """What the lateral model chose (for metrics.json's model_info), or None."""
        return None if self.lateral is None else dict(getattr(self.lateral, "info", {}) or {})


class ReplayModel(Base):
    """Targets follow the recording (moved by the replay engine): errors must be 0."""

    name = "replay"
    follows_recording = True

    def accelerations(self, inp: ControlInput) -> np.ndarray:  # never called
        raise RuntimeError("the replay model has no accelerations; its targets are replayed")


class ConstSpeed(Base):
    """Constant speed, and constant lateral velocity (``lateral="const"``)."""

    name = "const-speed"
    default_lateral = "const"

    def accelerations(self, inp: ControlInput) -> np.ndarray:
        return np.zeros_like(inp.v)


class ConstAccel(Base):
    """The paper's constant-acceleration baseline: +1 m/s^2 whatever happens, with
    constant lateral velocity (``lateral="const"``)."""

    name = "const-accel"
    default_lateral = "const"

    def __init__(self, accel: float = CONST_ACCEL, **kw: Any) -> None:
        super().__init__(**kw)
        self.accel = float(accel)

    def accelerations(self, inp: ControlInput) -> np.ndarray:
        return np.full_like(inp.v, self.accel)


def stack_params(params: Sequence[IDMParams]) -> IDMParams:
    """One IDMParams of arrays (one entry per target) so a step is one vectorised call."""
    names = ("v_des", "tau", "d_min", "a_max", "b_pref", "delta")
    return IDMParams(**{n: np.array([float(getattr(p, n)) for p in params]) for n in names})


class IDMController(Base):
    """IDM with fixed parameters per target (a preset, the population fit, or one set per
    driver chosen by a subclass). Accelerations are clamped as SUMO's own IDM would clamp
    them (``idm.clamp_accel``), so this is exactly SUMO's IDM fed SUMO's state.
    ``sigma`` (per target, m/s^2) adds the stochastic IDM's noise each step when given.

    Driver memory (:meth:`set_memory`): the driver's deviation from its IDM at t0,
    ``resid`` (m/s^2), is added to the IDM and decays with the driver's one-second
    correlation ``rho`` (``e_k = resid * rho^(k dt)``), so a steady driver whose IDM would
    accelerate stays steady until the IDM's own reasons take over. With ``sigma`` as well the
    deviation is the AR(1) process itself: ``e_{k+1} = r e_k + sqrt(1 - r^2) sigma w``,
    ``r = rho^dt`` (a sample of the stochastic model instead of its mean path).

    ``noise_clip`` says where a SAMPLED noise term (``sigma`` given) meets SUMO's clamps:
    ``"sumo"`` clamps the noisy acceleration (``clamp_accel(a_IDM + e)``: the filter's own
    model, which cuts the noise at ``a_max`` on one side only, so a driver near ``a_max``
    gets a mean deceleration from noise alone), ``"physical"`` clamps the IDM as SUMO does
    and adds the noise after it, keeping only the physical limits (emergency deceleration,
    no reversing): the noise stays centred. The mean path (no ``sigma``) is the same for
    both. :data:`NOISE_CLIPS`."""

    name = "idm"
    noise_clip: str = "sumo"

    def __init__(self, params: IDMParams | None = None, name: str | None = None,
                 **kw: Any) -> None:
        super().__init__(**kw)
        self.base = params or PRESETS["default"]
        if name:
            self.name = name
        self.params: IDMParams | None = None
        self.sigma: np.ndarray | None = None
        self.rng: np.random.Generator | None = None
        self.resid: np.ndarray | None = None
        self.rho: np.ndarray | None = None
        self._e: np.ndarray | None = None
        self._step = -1

    def set_memory(self, resid: Sequence[float] | np.ndarray, rho: Sequence[float] | np.ndarray) -> None:
        """Carry each target's deviation from its IDM at t0 (``resid``, m/s^2) forward with
        its one-second correlation ``rho`` in [0, 1) (one entry per target each)."""
        r = np.asarray(resid, dtype=float).reshape(-1)
        q = np.asarray(rho, dtype=float).reshape(-1)
        if r.shape != q.shape or not (np.all(np.isfinite(r)) and np.all((q >= 0.0) & (q < 1.0))):
            raise InputError("driver memory needs one finite deviation and one rho in [0, 1) "
                             "per target")
        self.resid, self.rho = r, q
        self._e, self._step = r.copy(), -1

    def _deviation(self, inp: ControlInput) -> np.ndarray:
        """The memory term of step ``inp.step`` (see the class doc)."""
        r = self.rho ** inp.dt
        if self.sigma is None:  # the mean path: stateless in the step number
            return self.resid * r ** inp.step
        if inp.step != self._step + 1:
            raise RuntimeError(f"AR(1) sampling needs steps in order; got {inp.step} after {self._step}")
        if inp.step > 0:
            self._e = r * self._e + np.sqrt(1.0 - r * r) * self.sigma * self.rng.standard_normal(len(r))
        self._step = inp.step
        return self._e

    def prepare(self, history_tracks: Tracks, target_ids: Sequence[int],
                rng: np.random.Generator) -> None:
        super().prepare(history_tracks, target_ids, rng)
        self.params = stack_params([self.base] * len(self.ids))
        self.rng = rng
        self.resid = self.rho = self._e = None  # no memory unless a subclass sets it
        self.info["params"] = {k: float(v) for k, v in self.base.to_dict().items()}

    def accelerations(self, inp: ControlInput) -> np.ndarray:
        p = self.params
        a = idm_accel(inp.v, inp.gap, inp.v_lead, p)
        if self.resid is not None:
            noise = self._deviation(inp)
        elif self.sigma is not None:
            noise = self.sigma * self.rng.standard_normal(len(a))
        else:
            return clamp_accel(a, inp.v, inp.dt, p)
        if self.sigma is not None and self.noise_clip == "physical":
            return clamp_accel(clamp_accel(a, inp.v, inp.dt, p) + noise, inp.v, inp.dt)
        return clamp_accel(a + noise, inp.v, inp.dt, p)


class PopulationIDM(IDMController):
    """``idm-fit``: one parameter set fitted offline on car-following pairs."""

    name = "idm-fit"

    def __init__(self, population: str | Path | None = None, **kw: Any) -> None:
        path = Path(population) if population else POPULATION_FILE
        if not path.exists():
            raise InputError("no such population file (produce it with sumo-pf fit)", file=path)
        super().__init__(params=load_population(path), **kw)
        self.population_file = str(path)


class KeywordPolicy(Base):
    """Adapter for a plug-in whose ``accelerations`` takes named arrays (``v``, ``gap``,
    ``v_lead``, ``a_prev``, ``dt``, any :class:`ControlInput` field) instead of one input."""

    def __init__(self, policy: Any) -> None:
        super().__init__()
        self.policy = policy
        self.name = getattr(policy, "name", type(policy).__name__)
        self.wants_neighbours = bool(getattr(policy, "wants_neighbours", False))
        sig = inspect.signature(policy.accelerations)
        self.args = [p for p in sig.parameters if p not in ("self",)]
        unknown = [a for a in self.args if not hasattr(ControlInput, a) and
                   a not in ControlInput.__dataclass_fields__ and
                   sig.parameters[a].default is inspect.Parameter.empty]
        if unknown:
            raise InputError(f"model {self.name}: accelerations() asks for {unknown}, which the "
                             f"closed loop does not provide")

    def prepare(self, history_tracks: Tracks, target_ids: Sequence[int],
                rng: np.random.Generator) -> None:
        super().prepare(history_tracks, target_ids, rng)
        self.policy.prepare(history_tracks, target_ids, rng)
        self.info = dict(getattr(self.policy, "info", {}) or {})

    def accelerations(self, inp: ControlInput) -> np.ndarray:
        kw = {a: getattr(inp, a) for a in self.args if hasattr(inp, a)}
        return np.asarray(self.policy.accelerations(**kw), dtype=float)

    def lateral_speeds(self, inp: ControlInput) -> np.ndarray | None:
        """The plug-in's own ``lateral_speeds(inp)`` if it has one, else None (its targets
        keep their t0 lateral offset)."""
        own = getattr(self.policy, "lateral_speeds", None)
        return None if own is None else own(inp)


def adapt(obj: Any) -> Any:
    """A controller as the closed loop calls it (``accelerations(inp)``): a plug-in whose
    first argument is not the one input is wrapped in :class:`KeywordPolicy`."""
    params = list(inspect.signature(obj.accelerations).parameters)
    if params[:1] in (["inp"], ["obs"]) or isinstance(obj, Base):
        return obj
    return KeywordPolicy(obj)
