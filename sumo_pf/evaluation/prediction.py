"""Closed-loop prediction of target vehicles: the entry point, :func:`predict`.

One pass, in order: choose t0 and the targets (:mod:`sumo_pf.evaluation.targets`), let
the model see the history window only, give the other vehicles their models
(:mod:`sumo_pf.evaluation.others`), run the loop in SUMO
(:mod:`sumo_pf.evaluation.closed_loop`), compare with the recording
(:mod:`sumo_pf.evaluation.metrics`) and write the files (:mod:`sumo_pf.evaluation.outputs`).
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from sumo_pf.evaluation import metrics, others as others_mod, outputs
from sumo_pf.evaluation.closed_loop import simulate
from sumo_pf.evaluation.outputs import Prediction
from sumo_pf.evaluation.controllers import make
from sumo_pf.evaluation.targets import choose
from sumo_pf.sumo.isolation import run_isolated, should_isolate
from sumo_pf.sumo.window import data_off_network


def _simulate(scenario: Any, sel: Any, ctrl: Any, seed: int, others: str, types: Any,
              fcd_output: bool, progress: bool,
              on_step: Callable[[Any, int], None] | None) -> tuple[Any, Any]:
    """The libsumo part of :func:`predict` (what runs in the child): the closed loop and
    the controller's info as it stands after it (the child's controller is a copy)."""
    sim = simulate(scenario, sel, ctrl, seed, others, types, fcd_output=fcd_output,
                   progress=progress, on_step=on_step)
    return sim, outputs.jsonable(getattr(ctrl, "info", {}))


def predict(scenario: Any, model: str | Any, t0: float | None = None, horizon: float = 5.0,
            history: float = 3.0, targets: int | str = 20, seed: int = 0,
            others: str = "replay", others_preset: str = "default",
            out: str | Path | None = None, sample: bool = False, progress: bool = True,
            target_ids: list[int] | None = None, force: bool = False,
            hard_brake: float = metrics.HARD_BRAKE, offroad_tol: float = metrics.OFFROAD_TOL,
            fcd_output: bool = True, model_options: dict[str, Any] | None = None,
            others_particles: int | None = None,
            extra_metrics: dict[str, Any] | None = None,
            prepared_others: tuple[Any, Any] | None = None,
            on_step: Callable[[Any, int], None] | None = None,
            isolate: bool | None = None) -> Prediction:
    """Predict the targets of ``scenario`` for ``horizon`` s after ``t0`` with ``model``.

    ``model`` is a name known to :func:`sumo_pf.evaluation.controllers.make` (or a
    controller object). The same ``seed`` picks the same t0 and targets for every model.
    With ``out`` the files are written atomically into that directory
    (:func:`sumo_pf.evaluation.outputs.write_outputs`). ``others_preset="estimated"``
    (with ``others="idm"``) gives every other vehicle its own particle-filter estimate from
    the same history window (``others_particles`` particles each, default: the model's
    ``n_particles`` or 500). ``on_step(libsumo, k)`` is called at t0 (k = 0) and after
    every step k (a probe for tests and diagnostics; it must not change the simulation).
    ``isolate``: run SUMO in a child process, so a SUMO crash is an error and not the end
    of the caller (default: yes, unless this process already is a child, e.g. a benchmark
    worker, or ``on_step`` is given: a probe reads libsumo in this process).
    ``extra_metrics`` are added to metrics.json as they are (``run --samples``).
    ``prepared_others``: (selection, others' types) of an earlier run with the same
    arguments (``run --samples``: :attr:`~sumo_pf.evaluation.samples.SampleRuns.others_types`),
    used when its selection is this one, so that the others are estimated once; the same
    types as computed here (their stream ``[seed, 2]`` depends on nothing else).
    """
    others_mod.check(others, others_preset)
    tracks = scenario.tracks
    ctrl = make(model, sample=sample, **(model_options or {})) if isinstance(model, str) else model
    sel = choose(tracks, history, horizon, targets, seed, t0=t0, target_ids=target_ids)
    t_start = time.perf_counter()

    # the model sees the history window only; the evaluation window starts after t0
    h0, h1 = sel.history_frames
    history_tracks = tracks.window(h0, h1)
    assert history_tracks.frames[1] <= sel.t0_frame < sel.t0_frame + 1, "history overlaps horizon"
    ctrl.prepare(history_tracks, list(sel.targets), np.random.default_rng([int(seed), 1]))
    types = None
    if others == "idm" and prepared_others is not None and _same_selection(prepared_others[0], sel):
        types = prepared_others[1]
    elif others == "idm":
        n_p = others_particles or int((model_options or {}).get("n_particles", 500))
        types = others_mod.others_types(tracks, history_tracks, sel, others_preset, seed, n_p)
    t_prepared = time.perf_counter()

    sim_args = (scenario, sel, ctrl, seed, others, types, fcd_output and out is not None,
                progress, on_step)
    if on_step is None and should_isolate(isolate):
        net = scenario.network
        sim, info = run_isolated(_simulate, *sim_args,
                                 diagnose=lambda: data_off_network(tracks, net))
    else:
        sim, info = _simulate(*sim_args)
    rec = metrics.recorded(tracks, sel)
    err_pos, err_v = metrics.errors(sim, rec)
    m = metrics.summarise(sim, rec, err_pos, err_v, tracks, sel, hard_brake, offroad_tol,
                          network=scenario.network)
    dt, first = float(tracks.dt), int(tracks.frames[0])
    traj = outputs.trajectories(sel, sim, rec, err_pos, err_v, dt, first)
    t_end = time.perf_counter()
    m.update(model=getattr(ctrl, "name", str(model)), scenario=getattr(scenario, "name", ""),
             seed=int(seed), others=others,
             others_preset=others_preset if others == "idm" else None, sample=bool(sample))
    if types is not None and types.info is not None:
        m["others_types"] = types.info
    m["model_info"] = info
    m.update(extra_metrics or {})  # e.g. run --samples: the K-sample metrics, written with the rest
    m["runtime_s"] = {"prepare": t_prepared - t_start, "simulate": t_end - t_prepared,
                      "total": t_end - t_start,
                      "per_step_ms": 1e3 * (t_end - t_prepared) / max(1, sel.horizon_steps)}
    result = Prediction(metrics=outputs.ordered(m), trajectories=traj, selection=sel,
                        log=outputs.log_header(scenario, sel, ctrl, others) + sim.sumo_log,
                        controller_info=m["model_info"],
                        fcd=None if sim.fcd is None else outputs.fcd_on_scenario_clock(
                            outputs.strip_generated(sim.fcd), dt, first),
                        others_xml=types.xml if types is not None else None)
    if out is not None:
        outputs.write_outputs(result, out, force=force)
    return result


def _same_selection(a: Any, b: Any) -> bool:
    """Do two selections have the same t0, history and targets (the others' types of one
    are then those of the other)?"""
    return (a is not None and int(a.t0_frame) == int(b.t0_frame)
            and tuple(a.history_frames) == tuple(b.history_frames)
            and [int(t) for t in a.targets] == [int(t) for t in b.targets]
            and int(a.horizon_steps) == int(b.horizon_steps))
