"""The models of the other (non-target) vehicles when SUMO drives them (``others="idm"``).

IDM types must come from XML (sumo-facts TRAP: setAccel at run time does not change IDM's
``2 sqrt(a b)`` term), so each model here is an additional file of vTypes written by the
one vType writer (:func:`sumo_pf.sumo.vtypes.vtype_element`) plus the type of every vehicle
id; the closed loop switches each vehicle to its type when it enters
(:func:`sumo_pf.sumo.state.hand_over`). One preset for all (:func:`idm_types_xml`, one type
per recorded size), or every vehicle's own particle-filter estimate
(:func:`estimated_types_xml`, ``others_preset="estimated"``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterable

import numpy as np
from lxml import etree

from sumo_pf.data.tracks import Tracks
from sumo_pf.errors import InputError
from sumo_pf.estimation.config import default_config
from sumo_pf.evaluation.targets import Selection
from sumo_pf.models.idm import PRESETS, IDMParams
from sumo_pf.models.population import POPULATION_FILE, load_population
from sumo_pf.sumo.files import sumo_vclass
from sumo_pf.sumo.vtypes import additional_xml, vtype_element

#: what ``others_preset="estimated"`` gives a vehicle the filter cannot estimate
FALLBACK = "population"
#: the ``others_preset`` that estimates every other vehicle
ESTIMATED = "estimated"


@dataclass(frozen=True)
class OthersTypes:
    """The additional file SUMO loads, the vType of each vehicle id, and (estimated
    preset only) what each vehicle got, for metrics.json."""

    xml: str
    of_vehicle: dict[int, str]
    info: dict[str, Any] | None = field(default=None)


def preset_params(name: str) -> IDMParams:
    """The IDM parameters of a named preset for the others (``fit`` = the population fit)."""
    if name in PRESETS:
        return PRESETS[name]
    if name == "fit":
        return load_population(POPULATION_FILE)
    raise InputError(f"--others-preset must be one of {', '.join(PRESETS)}, fit, {ESTIMATED}; "
                     f"not {name!r}")


def check(others: str, others_preset: str) -> None:
    """Refuse a bad ``others`` / ``others_preset`` pair before anything slow."""
    if others not in ("replay", "idm"):
        raise InputError(f"--others must be replay or idm, not {others!r}")
    if others == "idm":
        if others_preset != ESTIMATED:
            preset_params(others_preset)
    elif others_preset != "default":
        raise InputError(f"--others-preset {others_preset} needs --others idm (the others "
                         "follow the recording with --others replay)")


def others_types(tracks: Tracks, history_tracks: Tracks, sel: Selection, others_preset: str,
                 seed: int, n_particles: int) -> OthersTypes:
    """The others' types for ``others_preset``. The estimates draw from their own random
    stream (``[seed, 2]``): the targets' estimates do not depend on how the others are
    driven."""
    dt = float(tracks.dt)
    if others_preset == ESTIMATED:
        return estimated_types_xml(tracks, history_tracks, sel.t0_frame, sel.targets, dt,
                                   np.random.default_rng([int(seed), 2]), n_particles=n_particles,
                                   t1_frame=sel.t0_frame + sel.horizon_steps)
    return idm_types_xml(tracks, preset_params(others_preset), dt)


def idm_types_xml(tracks: Tracks, params: IDMParams, dt: float) -> OthersTypes:
    """One IDM vType per recorded size (length and width to the mm, class) for the others."""
    first = tracks.df.drop_duplicates("vehicle_id")
    p = {k: float(v) for k, v in params.to_dict().items()}
    root = etree.Element("additional")
    by_size: dict[tuple, str] = {}
    of_vehicle: dict[int, str] = {}
    rows = first[["vehicle_id", "length", "width", "vclass"]].itertuples(index=False)
    for vid, length, width, vclass in rows:
        key = (round(float(length), 3), round(float(width), 3), sumo_vclass(vclass))
        if key not in by_size:
            by_size[key] = f"idm_{len(by_size)}"
            vtype_element(root, by_size[key], p, dt, key[0], key[1], vclass=key[2])
        of_vehicle[int(vid)] = by_size[key]
    return OthersTypes(additional_xml(root), of_vehicle)


def estimated_types_xml(tracks: Tracks, history_tracks: Tracks, t0_frame: int,
                        exclude: Iterable[int], dt: float, rng: np.random.Generator,
                        n_particles: int = 500, t1_frame: int | None = None) -> OthersTypes:
    """One IDM vType per non-target vehicle, from its own particle-filter estimate.

    Every vehicle present at ``t0_frame`` and in the history window (targets in
    ``exclude`` left out) is estimated by the particle filter on that SAME window, all in
    one vectorised ``estimate()`` call (default mode, recommended configuration, seed drawn
    from ``rng``); its vType is the posterior mean (fixed values where not estimated). A
    driver the filter marks as not identified still gets its posterior mean, as the
    ``idm-pf`` targets do. Vehicles with no usable posterior (too little history) and those
    entering after t0 (up to ``t1_frame``, the horizon's end) get the population fit.
    Types are per vehicle (own recorded length/width).
    """
    df = tracks.df
    at_t0 = np.unique(df.loc[df["frame"] == t0_frame, "vehicle_id"].to_numpy())
    excl = np.asarray(list(exclude), dtype=np.int64)
    seed = int(rng.integers(2**31))
    params, not_identified = _estimate_present(history_tracks, at_t0, excl, seed, n_particles)
    population = load_population(POPULATION_FILE)
    first = df.drop_duplicates("vehicle_id").set_index("vehicle_id")
    fmin = df.groupby("vehicle_id")["frame"].min()
    fmax = df.groupby("vehicle_id")["frame"].max()
    t1 = t1_frame if t1_frame is not None else int(fmax.max())
    in_run = fmin.index[(fmax >= t0_frame) & (fmin <= t1)].to_numpy(dtype=np.int64)
    root = etree.Element("additional")
    of_vehicle: dict[int, str] = {}
    for vid in in_run.tolist():  # only vehicles the run can meet get a type
        row = first.loc[vid]
        own = params.get(vid)
        p = {"sigma": 0.0, **(own or population).to_dict()}
        tid = f"{'est' if own is not None else 'pop'}_{vid}"
        vtype_element(root, tid, {k: float(v) for k, v in p.items()}, dt, float(row["length"]),
                      float(row["width"]), vclass=sumo_vclass(row["vclass"]))
        of_vehicle[int(vid)] = tid
    present = np.setdiff1d(at_t0, excl)
    enters = (fmin > t0_frame) & (fmin <= t1)
    later = np.setdiff1d(fmin.index[enters].to_numpy(dtype=np.int64), excl)
    info = {"estimated": len(params), "not_identified": len(not_identified),
            f"{FALLBACK}_present_at_t0": int(len(present)) - len(params),
            f"{FALLBACK}_entering_after_t0": int(len(later)),
            "fallback": FALLBACK, "n_particles": int(n_particles), "seed": seed,
            "not_identified_ids": sorted(not_identified),
            "params": {str(v): {k: float(x) for k, x in p.to_dict().items()}
                       for v, p in sorted(params.items())}}
    return OthersTypes(additional_xml(root), of_vehicle, info)


def _estimate_present(history_tracks: Tracks, at_t0: np.ndarray, excl: np.ndarray, seed: int,
                      n_particles: int) -> tuple[dict[int, IDMParams], list[int]]:
    """Posterior means of the non-targets present at t0 and seen in the history window
    (finite ones only), and which of them the filter marks as not identified."""
    from sumo_pf.estimation.pf.estimate import estimate  # lazy: the filter is heavy to import

    seen = np.unique(history_tracks.df["vehicle_id"].to_numpy())
    cand = np.setdiff1d(np.intersect1d(at_t0, seen), excl)
    params: dict[int, IDMParams] = {}
    not_identified: list[int] = []
    if not len(cand):
        return params, not_identified
    f0, f1 = history_tracks.frames
    est = estimate(history_tracks, window=(f0, f1), window_unit="frame",
                   vehicles=[int(v) for v in cand],
                   config=default_config(n_particles=int(n_particles)), seed=seed)
    drv = est.drivers.set_index("vehicle_id")
    for i in np.flatnonzero(est.has_posterior):
        vid = int(est.vehicle_ids[i])
        p = est.params_for(vid)
        if all(np.isfinite(float(x)) for x in p.to_dict().values()):
            params[vid] = p
            if not bool(drv.loc[vid, "estimable"]):
                not_identified.append(vid)
    return params, not_identified
