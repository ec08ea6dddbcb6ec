"""Driver models for the closed loop: what each target does, given what SUMO shows it.

A controller is a small object with

* ``prepare(history_tracks, target_ids, rng)``: called once before the horizon with the
  Tracks of the HISTORY window only (so a model can never see the evaluation window);
* ``accelerations(obs) -> np.ndarray``: called every step with an :class:`Observation`
  of all targets at once (arrays, vectorised), returns one acceleration per target (m/s^2).

``follows_recording = True`` marks the sanity model ``replay``: its targets are left to the
replay engine, so the whole measurement chain must report zero error. Models are found by
name in :data:`MODELS` (``register`` adds one) or by dotted path ``package.module:Class``;
a plug-in whose ``accelerations`` takes named arrays (``v, gap, v_lead, a_prev, dt``...)
instead of one ``obs`` is adapted automatically (e.g. :class:`sumo_pf.blackbox.BlackBoxPolicy`).
"""
from __future__ import annotations

import importlib
import inspect
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Protocol, Sequence, runtime_checkable

import numpy as np

from sumo_pf.errors import InputError
from sumo_pf.models.idm import PRESETS, IDMParams, clamp_accel, idm_accel
from sumo_pf.data.tracks import Tracks

#: the committed population fit (the ``idm-fit`` model's default).
from sumo_pf.models.population import POPULATION_FILE, load_population  # noqa: F401 (re-exported)
CONST_ACCEL = 1.0  # m/s^2, the paper's constant-acceleration baseline


@dataclass(frozen=True)
class Observation:
    """What the targets see at one step, read from SUMO; one entry per target, in
    ``ids`` order. ``gap`` is the bumper-to-bumper gap to the leader (``inf`` = none) and
    ``v_lead`` the leader's speed (NaN = none). ``neighbours`` is filled only for
    controllers that set ``wants_neighbours`` (name -> array: gap / speed of the leader
    and follower on the left and right lanes, ``inf``/NaN when absent)."""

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

    @property
    def a_prev(self) -> np.ndarray:
        return self.a


@runtime_checkable
class Controller(Protocol):
    name: str

    def prepare(self, history_tracks: Tracks, target_ids: Sequence[int],
                rng: np.random.Generator) -> None: ...

    def accelerations(self, obs: Observation) -> np.ndarray: ...


class Base:
    """Defaults shared by the built-in models (none of them needs neighbours)."""

    name = "base"
    follows_recording = False
    wants_neighbours = False

    def __init__(self, **_: Any) -> None:
        self.info: dict[str, Any] = {}

    def prepare(self, history_tracks: Tracks, target_ids: Sequence[int],
                rng: np.random.Generator) -> None:
        self.ids = np.asarray(target_ids, dtype=np.int64)


class ReplayModel(Base):
    """Targets follow the recording (moved by the replay engine): errors must be 0."""

    name = "replay"
    follows_recording = True

    def accelerations(self, obs: Observation) -> np.ndarray:  # never called
        raise RuntimeError("the replay model has no accelerations; its targets are replayed")


class ConstSpeed(Base):
    name = "const-speed"

    def accelerations(self, obs: Observation) -> np.ndarray:
        return np.zeros_like(obs.v)


class ConstAccel(Base):
    """The paper's constant-acceleration baseline: +1 m/s^2 whatever happens."""

    name = "const-accel"

    def __init__(self, accel: float = CONST_ACCEL, **kw: Any) -> None:
        super().__init__(**kw)
        self.accel = float(accel)

    def accelerations(self, obs: Observation) -> np.ndarray:
        return np.full_like(obs.v, self.accel)


def stack_params(params: Sequence[IDMParams]) -> IDMParams:
    """One IDMParams of arrays (one entry per target) so a step is one vectorised call."""
    names = ("v_des", "tau", "d_min", "a_max", "b_pref", "delta")
    return IDMParams(**{n: np.array([float(getattr(p, n)) for p in params]) for n in names})


class IDMController(Base):
    """IDM with fixed parameters per target (a preset, the population fit, or one set per
    driver after :meth:`set_params`). Accelerations are clamped as SUMO's own IDM would
    clamp them (``idm.clamp_accel``), so this is exactly SUMO's IDM fed SUMO's state.
    ``sigma`` (per target, m/s^2) adds the stochastic IDM's noise each step when given."""

    name = "idm"

    def __init__(self, params: IDMParams | None = None, name: str | None = None,
                 **kw: Any) -> None:
        super().__init__(**kw)
        self.base = params or PRESETS["default"]
        if name:
            self.name = name
        self.params: IDMParams | None = None
        self.sigma: np.ndarray | None = None
        self.rng: np.random.Generator | None = None

    def prepare(self, history_tracks: Tracks, target_ids: Sequence[int],
                rng: np.random.Generator) -> None:
        super().prepare(history_tracks, target_ids, rng)
        self.params = stack_params([self.base] * len(self.ids))
        self.rng = rng
        self.info["params"] = {k: float(v) for k, v in self.base.to_dict().items()}

    def accelerations(self, obs: Observation) -> np.ndarray:
        p = self.params
        a = idm_accel(obs.v, obs.gap, obs.v_lead, p)
        if self.sigma is not None:
            a = a + self.sigma * self.rng.standard_normal(len(a))
        return clamp_accel(a, obs.v, obs.dt, p)


class PopulationIDM(IDMController):
    """``idm-fit``: one parameter set fitted offline on car-following pairs."""

    name = "idm-fit"

    def __init__(self, population: str | Path | None = None, **kw: Any) -> None:
        path = Path(population) if population else POPULATION_FILE
        from sumo_pf.models.population import load_population  # lazy: fit.py is optional for the other models

        if not path.exists():
            raise InputError("no such population file (produce it with sumo-pf fit)", file=path)
        super().__init__(params=load_population(path), **kw)
        self.population_file = str(path)


def _fallback_params() -> tuple[IDMParams, str]:
    """What a driver the filter cannot estimate gets: the population fit when there is one."""
    try:
        from sumo_pf.models.population import load_population

        return load_population(POPULATION_FILE), "population"
    except Exception:  # no committed population yet: the paper's default
        return PRESETS["default"], "default"


class ParticleFilterIDM(IDMController):
    """``idm-pf`` / ``idm-pf-paper``: each target's IDM parameters from the particle filter
    run on the history window only. Posterior mean by default; ``sample=True`` draws one
    particle per driver and adds its own noise term (sigma) every step.

    A driver whose parameters the filter flags as not identified still gets its posterior
    mean (that is the method's answer; listed in ``info["not_identified"]``); only a driver
    with no usable posterior (no valid step, non-finite values) falls back to the population
    fit (or the default preset while none is committed), listed in ``info["not_estimable"]``."""

    name = "idm-pf"

    def __init__(self, mode: str = "default", sample: bool = False, n_particles: int = 500,
                 params: Sequence[str] | None = None, pf_options: dict[str, Any] | None = None,
                 **kw: Any) -> None:
        super().__init__(**kw)
        self.pf_options = {k: (dict(v) if isinstance(v, dict) else v)
                           for k, v in (pf_options or {}).items()}
        self.mode = mode
        self.sample = bool(sample)
        self.n_particles = int(n_particles)
        self.estimated = list(params) if params else None
        self.name = "idm-pf" if mode == "default" else f"idm-pf-{mode}"
        self.estimates: Any = None

    def prepare(self, history_tracks: Tracks, target_ids: Sequence[int],
                rng: np.random.Generator) -> None:
        Base.prepare(self, history_tracks, target_ids, rng)
        from sumo_pf.estimation.config import default_config
        from sumo_pf.estimation.pf.estimate import estimate  # lazy: the filter is heavy to import

        f0, f1 = history_tracks.frames
        seed = int(rng.integers(2**31))
        kw: dict[str, Any] = dict(self.pf_options)
        if self.estimated:
            kw["params"] = self.estimated
        est = estimate(history_tracks, window=(f0, f1), window_unit="frame",
                       vehicles=[int(v) for v in self.ids], keep_history=True,
                       config=default_config(self.mode, n_particles=self.n_particles, **kw), seed=seed)
        self.estimates = est
        drivers = est.drivers.set_index("vehicle_id")
        fallback, fb_name = _fallback_params()
        sampled = est.sample_params(rng) if self.sample else {}
        chosen: list[IDMParams] = []
        sigma: list[float] = []
        fell_back: list[int] = []
        not_identified: list[int] = []
        for vid in self.ids.tolist():
            p = est.params_for(vid) if vid in drivers.index else None
            usable = (p is not None and int(drivers.loc[vid].get("n_steps", 1)) > 0
                      and all(np.isfinite(float(x)) for x in p.to_dict().values()))
            if not usable:
                chosen.append(fallback)
                sigma.append(0.0)
                fell_back.append(vid)
                continue
            if not bool(drivers.loc[vid, "estimable"]):
                not_identified.append(vid)  # the posterior mean is still the method's answer
            chosen.append(sampled[vid] if self.sample else p)
            if self.sample:
                sigma.append(float(est.sigma_for(vid)))
        self.params = stack_params(chosen)
        self.sigma = np.asarray(sigma) if self.sample else None
        self.rng = rng
        self.info = {"mode": self.mode, "sample": self.sample, "n_particles": self.n_particles,
                     "not_estimable": fell_back, "fallback": fb_name,
                     "not_identified": not_identified,
                     "params": {str(v): {k: float(x) for k, x in p.to_dict().items()}
                                for v, p in zip(self.ids.tolist(), chosen)},
                     "sigma": {str(v): float(est.sigma_for(v)) for v in self.ids.tolist()
                               if v not in fell_back},
                     "convergence": _convergence(est.history)}


def _convergence(history: Any) -> dict[str, list[float]]:
    """Per filter iteration, the RMS distance of the particle set from its final mean,
    averaged over drivers (the paper's Fig. 3), one list per estimated parameter."""
    if history is None or len(history) == 0:
        return {}
    g = history.groupby("step", sort=True)
    return {c[:-4]: [float(x) for x in g[c].mean().to_numpy()]
            for c in history.columns if c.endswith("_rms")}


class KeywordPolicy(Base):
    """Adapter for a plug-in whose ``accelerations`` takes named arrays (``v``, ``gap``,
    ``v_lead``, ``a_prev``, ``dt``, any :class:`Observation` field) instead of ``obs``."""

    def __init__(self, policy: Any) -> None:
        super().__init__()
        self.policy = policy
        self.name = getattr(policy, "name", type(policy).__name__)
        self.wants_neighbours = bool(getattr(policy, "wants_neighbours", False))
        sig = inspect.signature(policy.accelerations)
        self.args = [p for p in sig.parameters if p not in ("self",)]
        unknown = [a for a in self.args if not hasattr(Observation, a) and
                   a not in Observation.__dataclass_fields__ and
                   sig.parameters[a].default is inspect.Parameter.empty]
        if unknown:
            raise InputError(f"model {self.name}: accelerations() asks for {unknown}, which the "
                             f"closed loop does not provide")

    def prepare(self, history_tracks: Tracks, target_ids: Sequence[int],
                rng: np.random.Generator) -> None:
        super().prepare(history_tracks, target_ids, rng)
        self.policy.prepare(history_tracks, target_ids, rng)
        self.info = dict(getattr(self.policy, "info", {}) or {})

    def accelerations(self, obs: Observation) -> np.ndarray:
        kw = {a: getattr(obs, a) for a in self.args if hasattr(obs, a)}
        return np.asarray(self.policy.accelerations(**kw), dtype=float)


def adapt(obj: Any) -> Any:
    """A controller as the closed loop calls it (``accelerations(obs)``)."""
    params = list(inspect.signature(obj.accelerations).parameters)
    if params[:1] == ["obs"] or isinstance(obj, Base):
        return obj
    return KeywordPolicy(obj)


#: model name -> factory(**options) -> controller
MODELS: dict[str, Callable[..., Any]] = {
    "idm-pf": lambda **kw: ParticleFilterIDM(mode="default", **kw),
    "idm-pf-paper": lambda **kw: ParticleFilterIDM(mode="paper", **kw),
    "idm-default": lambda **kw: IDMController(PRESETS["default"], name="idm-default", **_drop(kw)),
    "idm-nlfit": lambda **kw: IDMController(PRESETS["nlfit"], name="idm-nlfit", **_drop(kw)),
    "idm-fit": lambda **kw: PopulationIDM(**kw),
    "const-speed": lambda **kw: ConstSpeed(**kw),
    "const-accel": lambda **kw: ConstAccel(**kw),
    "replay": lambda **kw: ReplayModel(**kw),
    "blackbox": lambda **kw: _dotted("sumo_pf.models.blackbox:BlackBoxPolicy",
                                     {k: v for k, v in kw.items() if k == "model"}),
}


def _drop(kw: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in kw.items() if k not in ("params",)}


def register(name: str, factory: Callable[..., Any]) -> None:
    """Make ``factory(**options)`` available as ``--model name``."""
    MODELS[name] = factory


def _dotted(path: str, options: dict[str, Any]) -> Any:
    mod_name, _, attr = path.partition(":")
    try:
        mod = importlib.import_module(mod_name)
        factory = getattr(mod, attr)
    except (ImportError, AttributeError) as exc:
        raise InputError(f"cannot load model {path!r}: {exc}") from None
    sig = inspect.signature(factory)
    if any(p.kind == p.VAR_KEYWORD for p in sig.parameters.values()):
        obj = factory(**options)
    else:
        obj = factory(**{k: v for k, v in options.items() if k in sig.parameters})
    for need in ("prepare", "accelerations"):
        if not callable(getattr(obj, need, None)):
            raise InputError(f"model {path!r} has no {need}() method")
    return obj


def make(name: str, **options: Any) -> Any:
    """The controller called ``name`` (registered, or ``package.module:Class``)."""
    if name in MODELS:
        obj = MODELS[name](**options)
    elif ":" in name:
        obj = _dotted(name, options)
    else:
        raise InputError(f"unknown model {name!r}; known: {', '.join(MODELS)} "
                         "(or package.module:Class)")
    return adapt(obj)
