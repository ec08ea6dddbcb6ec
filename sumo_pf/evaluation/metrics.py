"""The maths of a closed-loop run: errors against the recording and undesirable events.

Pure numpy (no SUMO): :mod:`sumo_pf.evaluation.closed_loop` returns what SUMO showed as
arrays, and :func:`summarise` turns them, with the recording (:func:`recorded`), into the
metrics dict of metrics.json in one pass; every formula can be unit-tested on its own.

* Errors per step over the target vehicles: the honest RMSE (a real root of the mean of
  squared Euclidean distances) and, beside it, the seed paper's "RMSE", which is the mean
  Euclidean distance (no square, no root; see ../shared/notes/paper-vs-code.md).
* Collisions: SUMO reports a persistent overlap every step, so an *event* is a distinct
  unordered pair over the whole run (a pair counts once); *vehicle-steps in collision* (the
  paper's unit) counts each vehicle once per step in which it is in any collision. Events
  with a target (``collisions_target``, split into collider / victim) are the model's;
  events between two non-targets (``collisions_other``) are the traffic's and are kept
  apart, as are their vehicle-steps (``collision_vehicle_steps_target`` /
  ``collision_vehicle_steps_other_other``). ``collisions`` / ``collision_vehicle_steps``
  stay the totals over every vehicle.
* Off-road: a vehicle's footprint (centre +- width/2) must lie within the lanes that exist
  at its longitudinal position (partial lanes only exist over [s_start, s_end]).
* Hard braking: acceleration <= threshold (default -3 m/s^2, the paper's).
* Lateral: the position error is 2-D (longitudinal and lateral) for every model; its two
  parts are reported on their own too (``rmse_position_long_m``: the longitudinal-only
  figure, comparable with runs whose targets could not move sideways; ``rmse_lateral_m``).
  Lane changes (:func:`lane_changes`): a target *changes lane within the horizon* when its
  lane (the lane whose borders contain its centre, the same rule for the recording and
  the simulation, :meth:`sumo_pf.models.lateral.RoadLanes.lane_of`) differs at some step
  from its lane at t0; a predicted change is a true positive when the recording changes
  too, in the same direction first. Precision = TP / predicted, recall = TP / recorded;
  ``end_lane_correct`` counts targets whose predicted lane at the end is the recorded one.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from sumo_pf.data.tracks import Road, Tracks
from sumo_pf.evaluation.targets import Selection
from sumo_pf.models.lateral import RoadLanes

if TYPE_CHECKING:
    from sumo_pf.evaluation.closed_loop import Simulated

HARD_BRAKE = -3.0  # m/s^2, the paper's threshold
#: how far (m) a footprint may overhang the outer lane border before it counts as off-road:
#: lane borders estimated from CommonRoad lanelets / NGSIM lateral positions are good to a
#: few decimetres, and a bounding box over the edge line is not yet driving off the road.
OFFROAD_TOL = 0.5

#: the counters every run reports, in this order (metrics.json, plots). The benchmark's
#: table reads the target / other-other split and the recorded baselines instead.
COUNTERS: tuple[str, ...] = ("collisions", "collision_vehicle_steps", "offroad", "hard_brakes",
                             "emergency_braking")


def euclidean_errors(x_sim: np.ndarray, y_sim: np.ndarray, x_rec: np.ndarray,
                     y_rec: np.ndarray) -> np.ndarray:
    """Per (step, vehicle) Euclidean distance between simulated and recorded positions."""
    return np.hypot(np.asarray(x_sim, float) - x_rec, np.asarray(y_sim, float) - y_rec)


def rmse(err: np.ndarray, axis: int = 1) -> np.ndarray:
    """A real root-mean-square over ``axis`` (vehicles), ignoring NaN (vehicle absent)."""
    err = np.asarray(err, dtype=float)
    with np.errstate(invalid="ignore"):
        return np.sqrt(np.nanmean(err * err, axis=axis))


def mean_error(err: np.ndarray, axis: int = 1) -> np.ndarray:
    """The paper's per-step metric: mean absolute (Euclidean) error, no square, no root."""
    return np.nanmean(np.abs(np.asarray(err, dtype=float)), axis=axis)


# --------------------------------------------------------------------------- off-road
@dataclass(frozen=True)
class RoadGeometry:
    """Lane borders as arrays, prepared once so the per-step off-road test is vectorised."""

    d_right: np.ndarray
    d_left: np.ndarray
    s_start: np.ndarray
    s_end: np.ndarray

    @classmethod
    def from_road(cls, road: Road) -> "RoadGeometry":
        """Main lanes continue beyond the recorded section (the network has a lead-in and
        lead-out, the real road goes on, and their measured ends differ by centimetres);
        partial lanes (``kind`` aux / ramp) end where the data says: the rule of
        :class:`sumo_pf.models.lateral.RoadLanes`, which the lateral models' road bound uses."""
        lanes = RoadLanes.from_road(road)
        return cls(d_right=lanes.d_right, d_left=lanes.d_left, s_start=lanes.s_start,
                   s_end=lanes.s_end)


def offroad(geom: RoadGeometry, s_centre: np.ndarray, d: np.ndarray, width: np.ndarray,
            tol: float = 0.0) -> np.ndarray:
    """True where a vehicle's footprint leaves the road.

    ``s_centre`` is the longitudinal position of the vehicle's centre, ``d`` its lateral
    centre, ``width`` its width. The road at ``s_centre`` spans from the lowest right border
    to the highest left border of the lanes that exist there (lanes of one road are
    contiguous; borders measured from data can leave mm-wide slivers between lanes, which
    are road, not off-road); ``tol`` (m) forgives that much overhang. Where no lane exists at
    ``s_centre`` (before a partial road begins) the vehicle is off-road.
    """
    s_c = np.asarray(s_centre, float)[:, None]
    present = (s_c >= geom.s_start - tol) & (s_c <= geom.s_end + tol)  # (V, L)
    lo = np.min(np.where(present, geom.d_right, np.inf), axis=1) - tol
    hi = np.max(np.where(present, geom.d_left, -np.inf), axis=1) + tol
    half = 0.5 * np.asarray(width, float)
    d = np.asarray(d, float)
    return (d - half < lo) | (d + half > hi)


# --------------------------------------------------------------------------- collisions
_EMERGENCY = re.compile(r"Vehicle '([^']*)' performs emergency braking.*?time=(-?[0-9]+(?:\.[0-9]+)?)")


def emergency_braking(log_text: str) -> list[tuple[str, float]]:
    """(vehicle id, time in s) of every "performs emergency braking" warning in SUMO's log."""
    return [(m.group(1), float(m.group(2))) for m in _EMERGENCY.finditer(log_text)]


def per_step_counts(times: Sequence[float], t_start: float, dt: float, n_steps: int) -> np.ndarray:
    """Histogram of event times onto the run's steps. SUMO stamps a warning with the time
    at the START of the step that produced it (measured), so step k (from t_start + k dt
    to t_start + (k+1) dt) owns time t_start + k dt; events outside the run are dropped."""
    out = np.zeros(n_steps, dtype=np.int64)
    if len(times):
        k = np.rint((np.asarray(times, float) - t_start) / dt).astype(np.int64)
        k = k[(k >= 0) & (k < n_steps)]
        np.add.at(out, k, 1)
    return out


# --------------------------------------------------------------------------- one run
def _finite_or_none(x: np.ndarray) -> list[float | None]:
    """``x`` as a list with NaN as None (metrics.json refuses NaN: it is not JSON)."""
    return [float(v) if np.isfinite(v) else None for v in np.asarray(x, dtype=float).ravel()]


def recorded(tracks: Tracks, sel: Selection) -> dict[str, np.ndarray]:
    """The targets' recorded states over [t0, t0 + H] as (H + 1, n) arrays."""
    t0, H = sel.t0_frame, sel.horizon_steps
    df = tracks.df
    df = df[(df["frame"] >= t0) & (df["frame"] <= t0 + H) & df["vehicle_id"].isin(sel.targets)]
    out = {}
    for c in ("s", "d", "v", "lane", "length", "width"):
        p = df.pivot(index="frame", columns="vehicle_id", values=c)
        out[c] = p.reindex(index=range(t0, t0 + H + 1), columns=list(sel.targets)).to_numpy()
    return out


def errors(sim: "Simulated", rec: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Per (step, target) position error (Euclidean, m) and speed error (m/s)."""
    S = sim.states
    return euclidean_errors(S["x"], S["y"], rec["s"], rec["d"]), S["v"] - rec["v"]


def lane_changes(lane_sim: np.ndarray, lane_rec: np.ndarray) -> dict[str, int]:
    """Lane-change counts of one run from (steps + 1, targets) lane indices (row 0 = t0,
    -1 / negative = unknown): ``targets`` (with a known lane throughout), ``recorded`` and
    ``predicted`` changes within the horizon, ``true_positive`` (both change, same first
    direction) and ``end_lane_correct``."""
    ls, lr = np.asarray(lane_sim), np.asarray(lane_rec)
    known = (ls >= 0).all(axis=0) & (lr >= 0).all(axis=0)
    ls, lr = ls[:, known], lr[:, known]

    def first_direction(lanes: np.ndarray) -> np.ndarray:
        diff = lanes[1:] - lanes[0]
        moved = diff != 0
        k = np.argmax(moved, axis=0)
        return np.where(moved.any(axis=0), np.sign(diff[k, np.arange(diff.shape[1])]), 0)

    ds, dr = first_direction(ls), first_direction(lr)
    return {"targets": int(known.sum()), "recorded": int((dr != 0).sum()),
            "predicted": int((ds != 0).sum()), "true_positive": int(((ds != 0) & (ds == dr)).sum()),
            "end_lane_correct": int((ls[-1] == lr[-1]).sum())}


def precision_recall(counts: dict[str, int]) -> tuple[float, float]:
    """(precision, recall) of lane changes from :func:`lane_changes`' counts (or their
    sums over runs); NaN where the denominator is 0."""
    tp = float(counts["true_positive"])
    p = tp / counts["predicted"] if counts["predicted"] else float("nan")
    r = tp / counts["recorded"] if counts["recorded"] else float("nan")
    return p, r


def offroad_steps(geom: RoadGeometry, x: np.ndarray, y: np.ndarray, length: np.ndarray,
                  width: np.ndarray, tol: float) -> np.ndarray:
    """(steps, targets) off-road flags in one vectorised call (x = front bumper)."""
    shape = x.shape
    lb = np.broadcast_to(length, shape).ravel()
    wb = np.broadcast_to(width, shape).ravel()
    return offroad(geom, x.ravel() - 0.5 * lb, y.ravel(), wb, tol=tol).reshape(shape)


def off_network_steps(x: np.ndarray, network: Any) -> np.ndarray:
    """(steps, n) is the front bumper ``x`` beyond either end of the network's edge? A
    target a lateral model places there with moveToXY (keepRoute 2) stays in SUMO, moved on
    at its speed beyond every lane: no lane, no leader, no collision, and no SUMO error,
    so it is counted here rather than passed over. All False without a network."""
    x = np.asarray(x, dtype=float)
    if network is None:
        return np.zeros(x.shape, dtype=bool)
    with np.errstate(invalid="ignore"):
        return (x < float(network.x_start)) | (x > float(network.x_end))


def summarise(sim: "Simulated", rec: dict[str, np.ndarray], err_pos: np.ndarray,
              err_v: np.ndarray, tracks: Tracks, sel: Selection, hard_brake: float = HARD_BRAKE,
              offroad_tol: float = OFFROAD_TOL, network: Any = None) -> dict[str, Any]:
    """The run's metrics (metrics.json without the run's description): errors per step,
    collisions, off-road, off the network's ends (with ``network``: its ``x_start`` /
    ``x_end``), hard and emergency braking, and their counts per step."""
    dt = float(tracks.dt)
    t0, H = sel.t0_frame, sel.horizon_steps
    S, counter = sim.states, sim.collisions
    geom = RoadGeometry.from_road(tracks.road)
    length, width = rec["length"][0], rec["width"][0]
    off = offroad_steps(geom, S["x"][1:], S["y"][1:], length, width, offroad_tol)
    off_net = off_network_steps(S["x"][1:], network)
    hard = S["a"][1:] <= hard_brake
    rec_off = offroad_steps(geom, rec["s"][1:], rec["d"][1:], length, width, offroad_tol)
    rec_a = np.diff(rec["v"], axis=0) / dt
    tset = counter.targets
    eb = emergency_braking(sim.sumo_log)
    eb_t = [t for v, t in eb if v in tset]
    eb_steps = per_step_counts([t for _, t in eb], t0 * dt, dt, H)
    lanes = RoadLanes.from_road(tracks.road)
    lc = lane_changes(lanes.lane_of(S["x"] - 0.5 * length, S["y"]),
                      lanes.lane_of(rec["s"] - 0.5 * length, rec["d"]))
    prec, recall = precision_recall(lc)
    err_long, err_lat = S["x"] - rec["s"], S["y"] - rec["d"]
    return {
        "dt": dt, "t0": (t0 - tracks.frames[0]) * dt, "t0_frame": int(t0), "t0_time": t0 * dt,
        "history": sel.history_steps * dt, "horizon": H * dt, "steps": H,
        "targets": [int(v) for v in sel.targets], "eligible_targets": sel.eligible,
        "time_s": [round((k + 1) * dt, 10) for k in range(H)],
        "rmse_position_m": rmse(err_pos[1:]).tolist(),
        "rmse_speed_mps": rmse(err_v[1:]).tolist(),
        "mean_error_position_m": mean_error(err_pos[1:]).tolist(),
        "mean_error_speed_mps": mean_error(err_v[1:]).tolist(),
        # the 2-D position error's parts: longitudinal only (comparable with runs before
        # targets moved sideways, where the lateral part was the t0 offset's drift) and lateral
        "rmse_position_long_m": rmse(err_long[1:]).tolist(),
        "rmse_lateral_m": rmse(err_lat[1:]).tolist(),
        # lateral model used (None: targets kept their t0 lateral offset) and its choices
        "lateral_model": sim.lateral_info if sim.lateral_cmd is not None else None,
        "lane_changes": {**lc, "precision": None if np.isnan(prec) else prec,
                         "recall": None if np.isnan(recall) else recall},
        # per target (the order of "targets"): the recorded speed change over the horizon,
        # v(t0 + H) - v(t0) (the benchmark's |dv| bins), and the position error per step
        # (rows as "time_s"; null where the target was absent), so that any pooling over
        # targets (per bin, per dataset) can be redone from metrics.json
        "dv_recorded_mps": _finite_or_none(rec["v"][-1] - rec["v"][0]),
        "error_position_m_per_target": [_finite_or_none(row) for row in err_pos[1:]],
        "collisions": counter.events,
        "collisions_target": counter.target_events,
        "collisions_other": counter.other_events,
        "collisions_target_collider": counter.target_collider_events,
        "collisions_target_victim": counter.target_victim_events,
        "collision_vehicle_steps": counter.vehicle_steps,
        "collision_vehicle_steps_target": counter.target_vehicle_steps,
        "collision_vehicle_steps_other": counter.other_vehicle_steps,
        # non-target vehicle-steps in collisions between two non-targets (not the model's)
        "collision_vehicle_steps_other_other": counter.other_other_vehicle_steps,
        "collision_pairs": sorted(sorted(p) for p in counter.pairs),
        "offroad": int(off.sum()),
        "offroad_vehicles": int(off.any(axis=0).sum()),
        # target vehicle-steps past the network's ends (SUMO keeps such a target silently)
        "off_network": int(off_net.sum()),
        "off_network_vehicles": int(off_net.any(axis=0).sum()),
        "hard_brakes": int(hard.sum()),
        "hard_brake_vehicles": int(hard.any(axis=0).sum()),
        "hard_brake_threshold": hard_brake,
        "emergency_braking": len(eb),
        "emergency_braking_target": len(eb_t),
        "emergency_braking_other": len(eb) - len(eb_t),
        "events_per_step": {
            "collisions": sim.collision_events_per_step.tolist(),
            "collision_vehicle_steps": sim.collision_vehicle_steps_per_step.tolist(),
            "collisions_target": [int(e) for e, _ in counter.per_step],
            "collision_vehicle_steps_target": [int(n) for _, n in counter.per_step],
            "offroad": np.cumsum(off.sum(axis=1)).tolist(),
            "off_network": np.cumsum(off_net.sum(axis=1)).tolist(),
            "hard_brakes": np.cumsum(hard.sum(axis=1)).tolist(),
            "emergency_braking": np.cumsum(eb_steps).tolist(),
        },
        "recorded": {"offroad": int(rec_off.sum()), "hard_brakes": int((rec_a <= hard_brake).sum())},
        # target-steps where SUMO's lane-based leader did not overlap the target sideways and
        # the nearest overlapping vehicle ahead was used instead (sumo_pf.sumo.state.Leaders)
        "leaders_relinked": int(sim.leaders_relinked),
    }
