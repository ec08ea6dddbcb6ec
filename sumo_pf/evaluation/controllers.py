"""The driver models by name: the registry, plug-ins by dotted path, and the particle-filter
model (the one controller that needs the estimation, hence here and not in
:mod:`sumo_pf.models.controllers`).

Models are found by name in :data:`MODELS` (``register`` adds one) or by dotted path
``package.module:Class``; :func:`make` returns them ready for the closed loop
(:func:`sumo_pf.models.controllers.adapt`).
"""
from __future__ import annotations

import copy
import importlib
import inspect
from typing import Any, Callable, Sequence

import numpy as np

from sumo_pf.data.tracks import Tracks
from sumo_pf.errors import InputError
from sumo_pf.estimation.config import (PREDICTION_MEMORY_GATE, PREDICTION_NOISE,
                                       PREDICTION_RHO_SCALE,
                                       PREDICTION_SIGMA_MAX, PREDICTION_V_DES_CAP, FilterConfig,
                                       chosen_params_config, default_config)
from sumo_pf.evaluation.view_end import HiddenLeaders
from sumo_pf.models.controllers import (NOISE_CLIPS, Base, ConstAccel, ConstSpeed, ControlInput,
                                        IDMController, PopulationIDM, ReplayModel, adapt,
                                        stack_params)
from sumo_pf.models.idm import PRESETS, IDMParams
from sumo_pf.models.population import POPULATION_FILE, load_population

#: idm-pf's view of a missing leader near the recorded section's end in the closed loop:
#: "free" (what SUMO shows: free road) or "unknown" (the leader that left the view is still
#: there, at its last speed: sumo_pf.evaluation.view_end); chosen by tools/tune_scene.py
VIEW_END: tuple[str, ...] = ("free", "unknown")
VIEW_END_DEFAULT = "unknown"


def _fallback_params() -> tuple[IDMParams, str]:
    """What a driver the filter cannot estimate gets: the population fit when there is one."""
    try:
        return load_population(POPULATION_FILE), "population"
    except Exception:  # no committed population yet: the paper's default
        return PRESETS["default"], "default"


#: how ``sample=True`` draws a driver: the noise std of the drawn particle ("particle") or
#: the posterior mean ("mean", the sampler before tools/tune_samples.py); the deviation at
#: t0 drawn from the particle's Kalman law ("draw") or that law's mean ("mean"); where the
#: noise meets SUMO's clamps (IDMController.noise_clip); a factor on the sampled noise std.
#: Chosen on development pairs by tools/tune_samples.py (rule 1: coverage of the 90 %
#: interval closest to 0.90 at every horizon, 1-5 s: 0.92 / 0.92 / 0.90 / 0.90 / 0.90).
#: The drawn t0 deviation covers 0.97 at 1 s: its Kalman variance carries the prior-
#: dominated sigma of a 3 s history (tools/tune_samples.txt).
SAMPLE_SIGMA, SAMPLE_START, SAMPLE_CLIP, SAMPLE_NOISE_SCALE = "particle", "mean", "physical", 1.0
SAMPLE_SIGMAS: tuple[str, ...] = ("particle", "mean")
SAMPLE_STARTS: tuple[str, ...] = ("draw", "mean")


def option_float(name: str, value: Any, lo: float = 0.0, hi: float = float("inf"),
                 allow_none: bool = True) -> float | None:
    """A numeric model option that may arrive as text (a benchmark label's
    ``[rho_scale=0.5]``): a float in [lo, hi], or None for None/"none" when allowed."""
    if value is None or (isinstance(value, str) and value.strip().lower() == "none"):
        if allow_none:
            return None
        raise InputError(f"{name} needs a number, not {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number{' or none' if allow_none else ''}, "
                         f"not {value!r}") from None
    if not (np.isfinite(x) and lo <= x <= hi):
        raise InputError(f"{name} must lie in [{lo:g}, {hi:g}], not {value!r}")
    return x


def history_max_speed(tracks: Tracks, ids: Sequence[int]) -> np.ndarray:
    """(len(ids),) each vehicle's highest speed in ``tracks`` (NaN when absent): what the
    ``v_des_cap`` of :class:`ParticleFilterIDM` is relative to."""
    df = tracks.df
    vmax = df.loc[df["vehicle_id"].isin(list(ids))].groupby("vehicle_id")["v"].max()
    return vmax.reindex(list(ids)).to_numpy(dtype=float)


def cap_v_des(params: Sequence[IDMParams], v_max: np.ndarray, cap: float | None,
              skip: Sequence[int] = ()) -> list[IDMParams]:
    """``params`` with v_des at most ``v_max + cap`` (per target, ``skip`` = indices left as
    they are, e.g. the population fall-back); None or a NaN v_max leaves it. Why: 3 s of
    following rarely identify v_des, whose posterior mean then sits in its prior's middle
    (+3..5 m/s above the observed speed), and the IDM drives a steady driver towards it."""
    if cap is None:
        return list(params)
    out = []
    for k, p in enumerate(params):
        if k in skip or not np.isfinite(v_max[k]):
            out.append(p)
        else:
            out.append(p.with_(v_des=min(float(p.v_des), float(v_max[k]) + cap)))
    return out


def filter_config(mode: str, n_particles: int, params: Sequence[str] | None,
                  pf_options: dict[str, Any] | None) -> FilterConfig:
    """The filter configuration of ``mode``: the recommended one unless the caller chose
    ``params`` or ``pf_options`` (any :class:`FilterConfig` field), in which case the
    caller's choice stands on the model's own defaults, as ``sumo-pf estimate --params``
    does (:func:`chosen_params_config`). The paper mode has no choice of parameters."""
    if mode == "paper" and params is not None and set(params) != {"v_des", "sigma"}:
        raise InputError("paper mode estimates exactly v_des and sigma; drop --params")
    options = dict(pf_options or {})
    if mode == "default" and (params is not None or pf_options is not None):
        return chosen_params_config(params, n_particles=int(n_particles), **options)
    return default_config(mode, n_particles=int(n_particles), **options)


class ParticleFilterIDM(IDMController):
    """``idm-pf`` / ``idm-pf-paper``: each target's IDM parameters from the particle filter
    run on the history window only. Posterior mean by default; ``sample=True`` draws one
    particle per driver and adds its own noise term (sigma) every step.

    A driver whose parameters the filter flags as not identified still gets its posterior
    mean (that is the method's answer; listed in ``info["not_identified"]``); only a driver
    with no usable posterior (no valid step, non-finite values) falls back to the population
    fit (or the default preset while none is committed), listed in ``info["not_estimable"]``.

    ``noise`` (``"iid"`` or ``"ar1"``) sets only the acceleration noise on the configuration
    otherwise chosen; None = :data:`PREDICTION_NOISE` (tools/tune_scene.py) for the recommended
    configuration, the configuration's own noise when ``params``/``pf_options`` chose it.
    With ``"ar1"`` each target also carries its deviation from its IDM at t0
    forward with its estimated rho (:func:`driver_memory`, ``IDMController.set_memory``),
    times ``rho_scale``. ``v_des_cap`` (m/s): v_des at most the highest speed of the
    target's history plus this (:func:`cap_v_des`); ``sigma_max``: the upper end of sigma's
    prior in the estimate (tools/tune_prediction.py); ``memory_gate`` (m/s^2, with ``noise="ar1"``): a second, i.i.d.
    estimate, and memory only for the targets whose i.i.d. sigma is at most this (the
    others drive their i.i.d. estimate without memory; the default only when ``noise`` is
    not given: ``noise="ar1"`` alone is plain memory). Their None defaults are the ``PREDICTION_*`` values of
    :mod:`sumo_pf.estimation.config` for the recommended configuration
    (tools/tune_prediction.py), "as estimated" otherwise. Numbers may be given as text."""

    name = "idm-pf"

    def __init__(self, mode: str = "default", sample: bool = False, n_particles: int = 500,
                 params: Sequence[str] | None = None, pf_options: dict[str, Any] | None = None,
                 noise: str | None = None, view_end: str | None = None,
                 sample_sigma: str = SAMPLE_SIGMA, sample_start: str = SAMPLE_START,
                 noise_clip: str = SAMPLE_CLIP, noise_scale: float = SAMPLE_NOISE_SCALE,
                 rho_scale: float | str | None = None, v_des_cap: float | str | None = None,
                 sigma_max: float | str | None = None,
                 memory_gate: float | str | None = None, **kw: Any) -> None:
        super().__init__(**kw)
        for opt, val, known in (("sample_sigma", sample_sigma, SAMPLE_SIGMAS),
                                ("sample_start", sample_start, SAMPLE_STARTS),
                                ("noise_clip", noise_clip, NOISE_CLIPS)):
            if val not in known:
                raise InputError(f"{opt} must be one of {', '.join(known)}, not {val!r}")
        if not (np.isfinite(noise_scale) and noise_scale >= 0.0):
            raise InputError(f"noise_scale must be finite and >= 0, not {noise_scale!r}")
        self.sample_sigma, self.sample_start, self.noise_clip = sample_sigma, sample_start, noise_clip
        self.noise_scale = float(noise_scale)
        if view_end not in (None, *VIEW_END):
            raise InputError(f"view_end must be one of {', '.join(VIEW_END)}, not {view_end!r}")
        self.view_end = VIEW_END_DEFAULT if view_end is None else view_end
        self.hidden: HiddenLeaders | None = None
        self.config = filter_config(mode, n_particles, params, pf_options)
        noise_given = noise is not None
        if (noise is None and mode == "default" and params is None
                and "noise" not in (pf_options or {})):
            noise = PREDICTION_NOISE  # the prediction model's noise (tools/tune_scene.py)
        if noise is not None:
            self.config = self.config.with_(noise=noise)
        recommended = mode == "default" and params is None and pf_options is None
        rs = option_float("rho_scale", rho_scale, 0.0, 1.0)
        self.rho_scale = rs if rs is not None else (PREDICTION_RHO_SCALE if recommended else 1.0)
        cap = option_float("v_des_cap", v_des_cap, -5.0, 50.0)
        self.v_des_cap = cap if cap is not None or v_des_cap is not None else (
            PREDICTION_V_DES_CAP if recommended else None)
        smax = option_float("sigma_max", sigma_max, 0.06, 10.0)
        if smax is None and sigma_max is None and recommended:
            smax = PREDICTION_SIGMA_MAX
        if smax is not None:
            if mode != "default":
                raise InputError("sigma_max applies to the default mode only")
            from sumo_pf.estimation.pf.model import PARAM_BOUNDS  # lazy: numba-heavy

            lo = dict(self.config.bounds).get("sigma", PARAM_BOUNDS["sigma"])[0]
            self.config = self.config.with_(bounds={**dict(self.config.bounds),
                                                    "sigma": (float(lo), smax)})
        self.sigma_max = smax
        gate = option_float("memory_gate", memory_gate, 0.0, 10.0)
        if gate is None and memory_gate is None and recommended and not noise_given:
            gate = PREDICTION_MEMORY_GATE
        if gate is not None and self.config.noise != "ar1":
            raise InputError("memory_gate needs noise 'ar1' (the memory it gates)")
        self.memory_gate = gate
        self.gate_estimates: Any = None
        self.v_max: np.ndarray | None = None
        self.mode = mode
        self.sample = bool(sample)
        self.n_particles = int(n_particles)
        self.name = "idm-pf" if mode == "default" else f"idm-pf-{mode}"
        self.estimates: Any = None

    def prepare(self, history_tracks: Tracks, target_ids: Sequence[int],
                rng: np.random.Generator) -> None:
        Base.prepare(self, history_tracks, target_ids, rng)
        from sumo_pf.estimation.pf.estimate import estimate  # lazy: the filter is heavy to import

        self.hidden = None
        self.v_max = history_max_speed(history_tracks, self.ids.tolist())
        if self.view_end == "unknown":
            self.hidden = HiddenLeaders()
            self.hidden.prepare(history_tracks, self.ids.tolist())

        f0, f1 = history_tracks.frames
        seed = int(rng.integers(2**31))
        est = estimate(history_tracks, window=(f0, f1), window_unit="frame",
                       vehicles=[int(v) for v in self.ids], keep_history=True,
                       config=self.config, seed=seed)
        self.estimates = est
        self.gate_estimates = None
        if self.memory_gate is not None:  # the i.i.d. estimate that decides, own seed
            self.gate_estimates = estimate(
                history_tracks, window=(f0, f1), window_unit="frame",
                vehicles=[int(v) for v in self.ids], config=self.config.with_(noise="iid"),
                seed=int(rng.integers(2**31)))
        fallback, fb_name = _fallback_params()
        chosen, fell_back, not_identified = self._draw(est, fallback, rng)
        self.info = {"mode": self.mode, "sample": self.sample, "n_particles": self.n_particles,
                     "not_estimable": fell_back, "fallback": fb_name,
                     "not_identified": not_identified,
                     "params": {str(v): {k: float(x) for k, x in p.to_dict().items()}
                                for v, p in zip(self.ids.tolist(), chosen)},
                     "sigma": {str(v): float(est.sigma_for(v)) for v in self.ids.tolist()
                               if v not in fell_back},
                     **({"memory": {str(v): {"resid": float(e), "rho": float(r)}
                                    for v, e, r in zip(self.ids.tolist(), self.resid, self.rho)}}
                        if self.resid is not None else {}),
                     **({"memory_kept": self.info_gate} if self.gate_estimates is not None else {}),
                     "convergence": _convergence(est.history)}

    def redraw(self, rng: np.random.Generator) -> "ParticleFilterIDM":
        """A copy driving another posterior draw from the kept estimates (no second filter
        run): one particle per driver and the noise from ``rng`` (the K-sample benchmark,
        :mod:`sumo_pf.evaluation.samples`). Only for a prepared ``sample=True`` controller."""
        if not self.sample or self.estimates is None:
            raise RuntimeError("redraw needs a prepared controller with sample=True")
        self._posterior_of(self.estimates)
        new = copy.copy(self)
        new.hidden = copy.deepcopy(self.hidden)  # its own hidden leaders' state
        new._draw(self.estimates, _fallback_params()[0], rng)
        return new

    def accelerations(self, inp: ControlInput) -> np.ndarray:
        """The IDM's; with ``view_end="unknown"`` a leader that left the recorded view is
        followed at its last speed (:mod:`sumo_pf.evaluation.view_end`)."""
        if self.hidden is not None:
            inp = self.hidden.apply(inp)
        return super().accelerations(inp)

    def _draw(self, est: Any, fallback: IDMParams, rng: np.random.Generator
              ) -> tuple[list[IDMParams], list[int], list[int]]:
        """Set the targets' parameters, noise and memory from ``est``: posterior means, or
        with ``sample`` one particle per driver drawn from ``rng`` (its own deviation and
        rho too, a fresh AR(1) state). The one path of :meth:`prepare` and :meth:`redraw`.
        Returns (chosen parameters, fell back, not identified)."""
        picked = est.sample_indices(rng) if self.sample else {}
        sampled = {vid: est.particle_params(vid, j) for vid, j in picked.items()}
        chosen, sigma, fell_back, not_identified = self._choose(est, fallback, sampled, picked)
        keep, fb_memory = None, fell_back
        if self.gate_estimates is not None:
            chosen, sigma, fell_back, not_identified, keep = self._gate(
                chosen, sigma, fell_back, not_identified, fallback, rng)
        if self.v_des_cap is not None and self.v_max is not None:
            ids = self.ids.tolist()
            chosen = cap_v_des(chosen, self.v_max, self.v_des_cap,
                               skip=[ids.index(v) for v in fell_back])
        self.params = stack_params(chosen)
        self.sigma = self.noise_scale * np.asarray(sigma) if self.sample else None
        self.rng = rng
        self.resid = self.rho = self._e = None
        if est.has_memory:
            resid, rho = driver_memory(est, self.ids.tolist(), fb_memory, picked, rng,
                                       draw=self.sample_start == "draw")
            if keep is not None:
                resid, rho = np.where(keep, resid, 0.0), np.where(keep, rho, 0.0)
            self.set_memory(resid, np.minimum(rho * self.rho_scale, 0.99))
        return chosen, fell_back, not_identified

    def _gate(self, chosen: list[IDMParams], sigma: list[float], fell_back: list[int],
              not_identified: list[int], fallback: IDMParams, rng: np.random.Generator
              ) -> tuple[list[IDMParams], list[float], list[int], list[int], np.ndarray]:
        """``memory_gate``: per target, the memory estimate's choice where the i.i.d.
        estimate's sigma is at most the gate (``keep``), the i.i.d. estimate's otherwise
        (its own particle when sampling, drawn from ``rng`` after the memory's)."""
        g = self.gate_estimates
        picked = g.sample_indices(rng) if self.sample else {}
        sampled = {vid: g.particle_params(vid, j) for vid, j in picked.items()}
        c_i, s_i, fb_i, ni_i = self._choose(g, fallback, sampled, picked)
        keep = np.array([vid not in fell_back and (vid in fb_i or g.sigma_for(vid) <= self.memory_gate)
                         for vid in self.ids.tolist()], dtype=bool)
        ids = self.ids.tolist()
        chosen = [a if k else b for a, b, k in zip(chosen, c_i, keep)]
        sigma = [a if k else b for a, b, k in zip(sigma, s_i, keep)] if self.sample else sigma
        fell_back = [v for v, k in zip(ids, keep) if (v in fell_back if k else v in fb_i)]
        not_identified = [v for v, k in zip(ids, keep) if (v in not_identified if k else v in ni_i)]
        self.info_gate = {str(v): bool(k) for v, k in zip(ids, keep)}
        return chosen, sigma, fell_back, not_identified, keep

    def _posterior_of(self, est: Any) -> dict[int, tuple[IDMParams | None, bool, bool]]:
        """:func:`_posterior_means` of ``est``, read once per estimate (the K redraws share
        it through copy.copy: the table look-ups were most of a redraw's time)."""
        cache = getattr(self, "_posterior", None)
        if cache is None:
            cache = self._posterior = {}
        got = cache.get(id(est))
        if got is None or got[0] is not est:
            got = cache[id(est)] = (est, _posterior_means(est))
        return got[1]

    def _choose(self, est: Any, fallback: IDMParams, sampled: dict[int, IDMParams],
                picked: dict[int, int] | None = None
                ) -> tuple[list[IDMParams], list[float], list[int], list[int]]:
        """Per target: its parameters, its noise (sampling only: the particle ``picked``'s
        own or the posterior mean, :data:`SAMPLE_SIGMA`), and the two lists of drivers that
        fell back / were not identified."""
        picked = picked or {}
        posterior = self._posterior_of(est)
        chosen: list[IDMParams] = []
        sigma: list[float] = []
        fell_back: list[int] = []
        not_identified: list[int] = []
        for vid in self.ids.tolist():
            # no posterior (no valid step, e.g. a whole history near the section's end with
            # no leader: an unknown gap, not free road): the population's parameters
            p, usable, estimable = posterior.get(vid, (None, False, False))
            if not usable:
                chosen.append(fallback)
                sigma.append(0.0)
                fell_back.append(vid)
                continue
            if not estimable:
                not_identified.append(vid)  # the posterior mean is still the method's answer
            chosen.append(sampled[vid] if self.sample else p)
            if self.sample:
                sigma.append(est.particle_sigma(vid, picked[vid]) if self.sample_sigma == "particle"
                             else float(est.sigma_for(vid)))
        return chosen, sigma, fell_back, not_identified


def _posterior_means(est: Any) -> dict[int, tuple[IDMParams | None, bool, bool]]:
    """Per estimated driver: (posterior mean, usable, estimable) from the drivers table.
    Usable = a posterior with a valid step and finite values."""
    d = est.drivers
    n_steps = d["n_steps"].to_numpy() if "n_steps" in d else np.ones(len(d), dtype=int)
    out: dict[int, tuple[IDMParams | None, bool, bool]] = {}
    for vid, n, estimable in zip(d["vehicle_id"].tolist(), n_steps.tolist(), d["estimable"].tolist()):
        p = est.params_for(vid) if est.has_posterior_for(vid) else None
        usable = (p is not None and int(n) > 0
                  and all(np.isfinite(float(x)) for x in p.to_dict().values()))
        out[int(vid)] = (p, usable, bool(estimable))
    return out


def driver_memory(est: Any, ids: Sequence[int], fell_back: Sequence[int],
                  picked: dict[int, int], rng: np.random.Generator,
                  draw: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Per target of an AR(1)-mode estimate (``noise="ar1"``): its deviation from its IDM
    at t0 and its one-second correlation rho. The posterior means, or with ``picked``
    (vehicle -> particle index, the ``sample=True`` draw) that particle's rho and a draw
    of its deviation from the particle's Kalman law N(m_e, P_ee) (its mean m_e when
    ``draw`` is False; the normal is drawn either way, so the stream does not shift). A driver that fell back
    to the population has no memory (0, 0)."""
    resid = np.zeros(len(ids))
    rho = np.zeros(len(ids))
    for k, vid in enumerate(ids):
        if vid in fell_back:
            continue
        j = picked.get(vid)
        rho[k], m, sd = est.memory_for(vid, j)
        if j is not None:
            z = float(rng.standard_normal())
            resid[k] = m + sd * z if draw else m
        else:
            resid[k] = m
    return resid, rho


def _convergence(history: Any) -> dict[str, list[float]]:
    """Per filter iteration, the RMS distance of the particle set from its final mean,
    averaged over drivers (the paper's Fig. 3), one list per estimated parameter."""
    if history is None or len(history) == 0:
        return {}
    g = history.groupby("step", sort=True)
    return {c[:-4]: [float(x) for x in g[c].mean().to_numpy()]
            for c in history.columns if c.endswith("_rms")}


#: model name -> factory(**options) -> controller
MODELS: dict[str, Callable[..., Any]] = {
    "idm-pf": lambda **kw: ParticleFilterIDM(mode="default", **_intent(kw)),
    "idm-pf-paper": lambda **kw: ParticleFilterIDM(mode="paper", **_intent(kw)),
    "idm-default": lambda **kw: IDMController(PRESETS["default"], name="idm-default",
                                              **_intent(_drop(kw))),
    "idm-nlfit": lambda **kw: IDMController(PRESETS["nlfit"], name="idm-nlfit",
                                            **_intent(_drop(kw))),
    "idm-fit": lambda **kw: PopulationIDM(**_intent(kw)),
    "const-speed": lambda **kw: ConstSpeed(**kw),
    "const-accel": lambda **kw: ConstAccel(**kw),
    "replay": lambda **kw: ReplayModel(**kw),
    "blackbox": lambda **kw: _dotted("sumo_pf.models.blackbox:BlackBoxPolicy",
                                     {k: v for k, v in kw.items() if k == "model"}),
    "learned": lambda **kw: _dotted("sumo_pf.models.learned:LearnedPolicy",
                                    {k: v for k, v in kw.items() if k == "model"}),
}
#: the built-in models that take the ``lateral`` option (a plug-in has its own or none)
LATERAL_MODELS: tuple[str, ...] = ("idm-pf", "idm-pf-paper", "idm-default", "idm-nlfit",
                                   "idm-fit", "const-speed", "const-accel")


#: the IDM models' lateral model unless the options say otherwise: the t0 offset kept
#: (``none``); kept by tools/tune_lateral_scene.py on devsynth-lc, development scenes with
#: lane changes (intent was better there but 2 mm worse on devsynth; intent-hold not better
#: beyond its interval; ``lateral="intent"`` / ``"const"`` on request)
IDM_LATERAL = "none"


def _intent(kw: dict[str, Any]) -> dict[str, Any]:
    """The IDM models' lateral option: :data:`IDM_LATERAL` unless the options say otherwise."""
    return {"lateral": IDM_LATERAL, **kw}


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
