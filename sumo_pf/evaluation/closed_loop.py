"""Closed-loop prediction: target vehicles driven by a driver model inside libsumo.

The scene starts at t0 from the recorded states of every vehicle present; vehicles that
enter later are inserted at their recorded entry state and frame, and leave after their
last frame. Non-target vehicles follow the recording exactly (``others="replay"``) or are
driven by SUMO's own deterministic IDM (``others="idm"``: one preset for all, or with
``others_preset="estimated"`` each vehicle's own particle-filter estimate). Each step every target reads
its own state and its leader from SUMO, the controller computes all accelerations at once
and SUMO realises them exactly (speed mode 0, ballistic update). Errors and undesirable
events are read from SUMO's state, never from the model's own bookkeeping.

Time: the simulation's clock equals the data's (SUMO time = frame * dt), so SUMO's log
lines map straight onto frames.
"""
from __future__ import annotations

import json
import sys
import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd

from sumo_pf.evaluation import metrics
from sumo_pf.evaluation.controllers import Observation, make
from sumo_pf.errors import InputError
from sumo_pf.models.idm import PRESETS, IDMParams
from sumo_pf.sumo.session import SumoSession
from sumo_pf.evaluation.targets import Selection, choose
from sumo_pf.sumo.files import sumo_vclass
from sumo_pf.data.tracks import Tracks

#: look-ahead for getLeader (m): the IDM interaction term is negligible beyond it.
LEADER_DIST = 1000.0
#: the gap a controller sees when SUMO reports no leader.
NO_GAP = np.inf


@dataclass
class RunResult:
    """Everything a run produced. ``metrics`` is what goes to metrics.json."""

    metrics: dict[str, Any]
    trajectories: pd.DataFrame
    selection: Selection
    log: str = ""
    controller_info: dict[str, Any] = field(default_factory=dict)
    fcd: bytes | None = None  # SUMO's FCD output of the whole scene
    others_xml: str | None = None  # the others' vTypes (--others idm), as loaded into SUMO


# --------------------------------------------------------------------------- SUMO types
def idm_types_xml(tracks: Tracks, params: IDMParams, dt: float) -> tuple[str, dict[int, str]]:
    """An additional file with SUMO IDM vTypes for the other vehicles (one per recorded
    size) and the type of each vehicle id.

    IDM types must come from XML (sumo-facts TRAP: setAccel at run time does not change
    IDM's 2 sqrt(a b) term); vehicles are switched to them with vehicle.setType.
    speedFactor 1 / speedDev 0 / actionStepLength = dt make SUMO's IDM the textbook one.
    """
    first = tracks.df.drop_duplicates("vehicle_id")
    by_size: dict[tuple, str] = {}
    of_vehicle: dict[int, str] = {}
    lines = ["<additional>"]
    for vid, length, width, vclass in first[["vehicle_id", "length", "width", "vclass"]].itertuples(index=False):
        key = (round(float(length), 3), round(float(width), 3), sumo_vclass(vclass))
        if key not in by_size:
            tid = f"idm_{len(by_size)}"
            by_size[key] = tid
            lines.append(
                f'    <vType id="{tid}" carFollowModel="IDM" vClass="{key[2]}" length="{key[0]!r}" '
                f'width="{key[1]!r}" accel="{float(params.a_max)!r}" decel="{float(params.b_pref)!r}" '
                f'emergencyDecel="9.0" tau="{float(params.tau)!r}" minGap="{float(params.d_min)!r}" '
                f'delta="{float(params.delta)!r}" desiredMaxSpeed="{float(params.v_des)!r}" '
                f'maxSpeed="70.0" speedFactor="1" speedDev="0" actionStepLength="{dt!r}" '
                f'sigma="0"/>')
        of_vehicle[int(vid)] = by_size[key]
    lines.append("</additional>")
    return "\n".join(lines) + "\n", of_vehicle


#: what ``others_preset="estimated"`` gives a vehicle the filter cannot estimate
FALLBACK = "population"


def estimated_types_xml(tracks: Tracks, history_tracks: Tracks, t0_frame: int,
                        exclude: Any, dt: float, rng: np.random.Generator,
                        n_particles: int = 500, t1_frame: int | None = None
                        ) -> tuple[str, dict[int, str], dict[str, Any]]:
    """An additional file with one IDM vType per non-target vehicle (``others_preset=
    "estimated"``), the type of each vehicle id, and what each vehicle got.

    Every vehicle present at ``t0_frame`` and in the history window (targets in
    ``exclude`` left out) is estimated by the particle filter on that SAME window, all in
    one vectorised ``estimate()`` call (default mode, recommended configuration, seed drawn
    from ``rng``); its vType is the posterior mean (fixed values where not estimated). A
    driver the filter marks as not identified still gets its posterior mean, as the
    ``idm-pf`` targets do. Vehicles with no usable posterior (too little history) and those
    entering after t0 (up to ``t1_frame``, the horizon's end) get the population fit.
    Types are per vehicle (own recorded length/width, sumo_pf.vtypes.vtype_element).
    """
    from lxml import etree

    from sumo_pf.models.population import POPULATION_FILE
    from sumo_pf.models.population import load_population
    from sumo_pf.estimation.config import default_config
    from sumo_pf.estimation.pf.estimate import estimate
    from sumo_pf.sumo.vtypes import vtype_element

    df = tracks.df
    first = df.drop_duplicates("vehicle_id").set_index("vehicle_id")
    at_t0 = np.unique(df.loc[df["frame"] == t0_frame, "vehicle_id"].to_numpy())
    seen = np.unique(history_tracks.df["vehicle_id"].to_numpy())
    excl = np.asarray(list(exclude), dtype=np.int64)
    cand = np.setdiff1d(np.intersect1d(at_t0, seen), excl)
    seed = int(rng.integers(2**31))
    params: dict[int, IDMParams] = {}
    not_identified: list[int] = []
    if len(cand):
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
    population = load_population(POPULATION_FILE)
    root = etree.Element("additional")
    of_vehicle: dict[int, str] = {}
    fmin = df.groupby("vehicle_id")["frame"].min()
    fmax = df.groupby("vehicle_id")["frame"].max()
    t1 = t1_frame if t1_frame is not None else int(fmax.max())
    in_run = fmin.index[(fmax >= t0_frame) & (fmin <= t1)].to_numpy(dtype=np.int64)
    for vid in in_run.tolist():  # only vehicles the run can meet get a type
        row = first.loc[vid]
        own = params.get(vid)
        p = {"sigma": 0.0, **(own or population).to_dict()}
        tid = f"{'est' if own is not None else 'pop'}_{vid}"
        vtype_element(root, tid, {k: float(v) for k, v in p.items()}, dt, float(row["length"]),
                      float(row["width"]), vclass=sumo_vclass(row["vclass"]))
        of_vehicle[int(vid)] = tid
    xml = etree.tostring(root, pretty_print=True, encoding="unicode")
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
    return xml, of_vehicle, info


# --------------------------------------------------------------------------- reading SUMO
class _Reader:
    """Reads the targets' state from SUMO with direct getters (faster than subscriptions in
    libsumo); bound methods and minGaps are cached because they never change."""

    def __init__(self, ls: Any, ids: list[str], neighbours: bool) -> None:
        v = ls.vehicle
        self.ids = ids
        self.get_pos, self.get_speed, self.get_acc = v.getPosition, v.getSpeed, v.getAcceleration
        self.get_lane, self.get_leader = v.getLaneIndex, v.getLeader
        self.get_neigh = v.getNeighbors
        self.get_ids = v.getIDList
        self._v = v
        self.min_gap = [v.getMinGap(i) for i in ids]
        self.width = [v.getWidth(i) for i in ids]
        self._size: dict[str, tuple[float, float]] = {}  # id -> (length, width); never changes
        self.relinked = 0  # leaders SUMO named that do not overlap the ego sideways
        self.neighbours = neighbours
        n = len(ids)
        self.x, self.y = np.empty(n), np.empty(n)
        self.v, self.a = np.empty(n), np.empty(n)
        self.gap, self.v_lead = np.empty(n), np.empty(n)
        self.lane = np.empty(n, dtype=np.int64)
        self.leader = np.empty(n, dtype=np.int64)

    def read(self) -> None:
        gp, gs, ga, gl, gld = self.get_pos, self.get_speed, self.get_acc, self.get_lane, self.get_leader
        x, y, v, a, lane = self.x, self.y, self.v, self.a, self.lane
        gap, vl, leader, mg = self.gap, self.v_lead, self.leader, self.min_gap
        for i, vid in enumerate(self.ids):
            x[i], y[i] = gp(vid)
            v[i] = gs(vid)
            a[i] = ga(vid)
            lane[i] = gl(vid)
            res = gld(vid, LEADER_DIST)
            if res is not None and res[0] and not self._overlaps(res[0], y[i], self.width[i]):
                res = self._overlap_leader(vid, x[i], y[i], self.width[i])
                self.relinked += 1
            else:
                res = None if res is None or not res[0] else (res[0], res[1] + mg[i])
            if res is None:
                gap[i] = NO_GAP
                vl[i] = np.nan
                leader[i] = -1
            else:
                gap[i] = res[1]
                vl[i] = gs(res[0])
                leader[i] = int(res[0])

    def size(self, vid: str) -> tuple[float, float]:
        got = self._size.get(vid)
        if got is None:
            got = self._size[vid] = (self._v.getLength(vid), self._v.getWidth(vid))
        return got

    def _overlaps(self, other: str, y: float, width: float) -> bool:
        """Do the footprints overlap sideways? SUMO's getLeader is lane based: in the
        sublane model a vehicle riding the lane line (a truck, say) is the 'leader' of the
        car beside it in the next lane, with a negative gap, though they never touch."""
        return abs(self.get_pos(other)[1] - y) < 0.5 * (width + self.size(other)[1])

    def _overlap_leader(self, vid: str, x: float, y: float, width: float) -> tuple[str, float] | None:
        """The nearest vehicle ahead whose footprint overlaps the ego's sideways, and the
        bumper gap to it (rare path: only when SUMO's lane leader does not overlap)."""
        best, best_front = None, np.inf
        for other in self.get_ids():
            if other == vid:
                continue
            ox, oy = self.get_pos(other)
            length, w = self.size(other)
            if x < ox < best_front and ox - x <= LEADER_DIST + length and abs(oy - y) < 0.5 * (width + w):
                best, best_front = other, ox
        if best is None:
            return None
        return best, best_front - self.size(best)[0] - x

    def neighbour_features(self) -> dict[str, np.ndarray]:
        """Gap and speed of the leader and follower on the left and right lanes
        (getNeighbors modes: bit 0 right, bit 1 leaders)."""
        out: dict[str, np.ndarray] = {}
        for mode, name in ((2, "left_leader"), (3, "right_leader"), (0, "left_follower"),
                           (1, "right_follower")):
            g = np.full(len(self.ids), np.inf)
            sp = np.full(len(self.ids), np.nan)
            for i, vid in enumerate(self.ids):
                res = self.get_neigh(vid, mode)
                if res:
                    other, dist = res[0]
                    g[i] = dist
                    sp[i] = self.get_speed(other)
            out[f"{name}_gap"], out[f"{name}_v"] = g, sp
        return out


# --------------------------------------------------------------------------- the run
def run(scenario: Any, model: str | Any, t0: float | None = None, horizon: float = 5.0,
        history: float = 3.0, targets: int | str = 20, seed: int = 0, others: str = "replay",
        others_preset: str = "default", out: str | Path | None = None, sample: bool = False,
        progress: bool = True, target_ids: list[int] | None = None, force: bool = False,
        hard_brake: float = metrics.HARD_BRAKE, offroad_tol: float = metrics.OFFROAD_TOL,
        fcd_output: bool = True, model_options: dict[str, Any] | None = None,
        others_particles: int | None = None,
        on_step: Callable[[Any, int], None] | None = None) -> RunResult:
    """Predict the targets of ``scenario`` for ``horizon`` s after ``t0`` with ``model``.

    ``model`` is a name known to :func:`sumo_pf.controllers.make` (or a controller
    object). The same ``seed`` picks the same t0 and targets for every model. With ``out``
    the run's files are written atomically into that directory (see :func:`write_outputs`).
    ``others_preset="estimated"`` (with ``others="idm"``) gives every other vehicle its own
    particle-filter estimate from the same history window (:func:`estimated_types_xml`,
    ``others_particles`` particles each, default: the model's ``n_particles`` or 500).
    ``on_step(libsumo, k)`` is called at t0 (k = 0) and after every step k (a probe for
    tests and diagnostics; it must not change the simulation).
    """
    if others not in ("replay", "idm"):
        raise InputError(f"--others must be replay or idm, not {others!r}")
    if others == "idm":
        if others_preset != "estimated":
            _preset(others_preset)  # refuse an unknown name before anything slow
    elif others_preset != "default":
        raise InputError(f"--others-preset {others_preset} needs --others idm (the others "
                         "follow the recording with --others replay)")
    tracks: Tracks = scenario.tracks
    dt = float(tracks.dt)
    ctrl = make(model, sample=sample, **(model_options or {})) if isinstance(model, str) else model
    sel = choose(tracks, history, horizon, targets, seed, t0=t0, target_ids=target_ids)
    t_start = _time.perf_counter()

    # the model sees the history window only; the evaluation window starts after t0
    h0, h1 = sel.history_frames
    history_tracks = tracks.window(h0, h1)
    assert history_tracks.frames[1] <= sel.t0_frame < sel.t0_frame + 1, "history overlaps horizon"
    rng = np.random.default_rng([int(seed), 1])
    ctrl.prepare(history_tracks, list(sel.targets), rng)
    others_types = None
    others_info: dict[str, Any] | None = None
    if others == "idm" and others_preset == "estimated":
        # own stream: the targets' estimates do not depend on how the others are driven
        n_p = others_particles or int((model_options or {}).get("n_particles", 500))
        xml, of_vehicle, others_info = estimated_types_xml(
            tracks, history_tracks, sel.t0_frame, sel.targets, dt,
            np.random.default_rng([int(seed), 2]), n_particles=n_p,
            t1_frame=sel.t0_frame + sel.horizon_steps)
        others_types = (xml, of_vehicle)
    elif others == "idm":
        others_types = idm_types_xml(tracks, _preset(others_preset), dt)
    t_prepared = _time.perf_counter()

    result = _closed_loop(scenario, tracks, sel, ctrl, seed, others, others_types, out,
                          progress, hard_brake, offroad_tol, fcd_output, on_step)
    t_end = _time.perf_counter()
    m = result.metrics
    m.update(model=getattr(ctrl, "name", str(model)), scenario=getattr(scenario, "name", ""),
             seed=int(seed), others=others,
             others_preset=others_preset if others == "idm" else None, sample=bool(sample))
    if others_info is not None:
        m["others_types"] = others_info
    m["model_info"] = _jsonable(getattr(ctrl, "info", {}))
    m["runtime_s"] = {"prepare": t_prepared - t_start, "simulate": t_end - t_prepared,
                      "total": t_end - t_start,
                      "per_step_ms": 1e3 * (t_end - t_prepared) / max(1, sel.horizon_steps)}
    result.controller_info = m["model_info"]
    result.metrics = _ordered(m)
    if out is not None:
        write_outputs(result, out, force=force)
    return result


def _closed_loop(scenario: Any, tracks: Tracks, sel: Selection, ctrl: Any, seed: int,
                 others: str, others_types: tuple[str, dict[int, str]] | None, out: Any,
                 progress: bool, hard_brake: float, offroad_tol: float, fcd_output: bool,
                 on_step: Callable[[Any, int], None] | None = None) -> RunResult:
    import tempfile

    from sumo_pf.sumo.replay import ReplayEngine, ReplayError

    dt = float(tracks.dt)
    t0, H = sel.t0_frame, sel.horizon_steps
    tids = [str(v) for v in sel.targets]
    tset = frozenset(tids)
    drive = not getattr(ctrl, "follows_recording", False)
    geom = metrics.RoadGeometry.from_road(tracks.road)
    n = len(tids)
    tmp = tempfile.TemporaryDirectory(prefix="sumo-pf-run-")
    tmpdir = Path(tmp.name)
    additional: list[Path] = []
    idm_type: dict[int, str] = {}
    if others_types is not None:
        xml, idm_type = others_types
        additional.append(tmpdir / "others.add.xml")
        additional[-1].write_text(xml, encoding="utf-8")
    # warnings still reach the error log (counted below) but not the user's console
    extra = ["--no-warnings", "true"]
    if fcd_output and out is not None:
        extra += ["--fcd-output", str(tmpdir / "fcd.xml")]

    # per-step records (row 0 = the state at t0)
    S = {k: np.empty((H + 1, n)) for k in ("x", "y", "v", "a", "gap", "v_lead")}
    L = {k: np.empty((H + 1, n), dtype=np.int64) for k in ("lane", "leader")}
    coll_steps = np.zeros(H, dtype=np.int64)
    coll_vsteps = np.zeros(H, dtype=np.int64)
    counter = metrics.CollisionCounter(targets=tset)
    accel_cmd = np.zeros((H, n))
    bar = _progress(H, progress)
    try:
        with SumoSession() as sess:
            # SUMO time = frame * dt: the engine reaches t0 after its first step
            sess.start(scenario.net_file, dt, extra_options=extra, seed=seed,
                       additional_files=additional, begin=(t0 - 1) * dt,
                       log_file=tmpdir / "sumo.log")
            ls = sess.libsumo
            # the engine moves every vehicle it does not count as a "target": with
            # --others idm it moves nobody (SUMO drives the others)
            targets_arr = np.asarray(sel.targets, dtype=np.int64)
            if others == "idm":
                engine_targets = tracks.vehicle_ids if drive else np.setdiff1d(tracks.vehicle_ids, targets_arr)
            else:
                engine_targets = targets_arr if drive else np.array([], dtype=np.int64)
            eng = ReplayEngine(sess, tracks, scenario.network, t0, t0 + H, targets=engine_targets,
                               control_targets=others != "idm", keep_targets=True)
            sumo_driven = eng.is_target & ~np.isin(eng.ids, targets_arr)
            was_in = eng.in_sim.copy()
            eng.start()
            _hand_over(ls, eng, was_in, sumo_driven, idm_type)
            if drive:
                sess.control(tids)
            reader = _Reader(ls, tids, bool(getattr(ctrl, "wants_neighbours", False)))
            reader.read()
            _store(S, L, reader, 0)
            if on_step is not None:
                on_step(ls, 0)
            lengths = _target_column(tracks, sel, "length")
            n_coll = len(eng.collisions)
            for k in range(H):
                if drive:
                    obs = Observation(ids=targets_arr, v=reader.v.copy(), gap=reader.gap.copy(),
                                      v_lead=reader.v_lead.copy(), a=reader.a.copy(),
                                      s=reader.x.copy(), d=reader.y.copy(),
                                      lane=reader.lane.copy(), length=lengths, dt=dt, step=k,
                                      neighbours=reader.neighbour_features() if reader.neighbours else None)
                    acc = np.asarray(ctrl.accelerations(obs), dtype=float)
                    if acc.shape != (n,) or not np.isfinite(acc).all():
                        raise RuntimeError(f"model {getattr(ctrl, 'name', ctrl)} returned "
                                           f"accelerations of shape {acc.shape} / non-finite")
                    acc = np.maximum(acc, -reader.v / dt)  # a car cannot reverse
                    accel_cmd[k] = acc
                    sess.set_accelerations(tids, acc)
                was_in = eng.in_sim.copy()
                eng.step()  # moves / inserts / removes the recorded vehicles, then steps SUMO
                if others == "idm":
                    _hand_over(ls, eng, was_in, sumo_driven, idm_type)
                counter.add_step((a, b) for _, a, b in eng.collisions[n_coll:])
                n_coll = len(eng.collisions)
                coll_steps[k] = counter.events
                coll_vsteps[k] = counter.vehicle_steps
                reader.read()
                _store(S, L, reader, k + 1)
                if on_step is not None:
                    on_step(ls, k + 1)
                if bar is not None:
                    bar.update(1)
    except ReplayError as exc:
        raise InputError(f"SUMO lost a vehicle during the run ({exc}); a vehicle may have "
                         "left the network: try a shorter --horizon") from None
    except Exception as exc:
        if type(exc).__name__ == "TraCIException":
            raise InputError(f"SUMO refused the run: {exc} (a target may have left the "
                             "network; try a shorter --horizon)") from None
        raise
    finally:
        if bar is not None:
            bar.close()

    # ---------------------------------------------------------------- errors and counters
    log_path = tmpdir / "sumo.log"  # read after close: SUMO flushes it then
    log_text = log_path.read_text(errors="replace") if log_path.exists() else ""
    rec = _recorded(tracks, sel)
    err_pos = metrics.euclidean_errors(S["x"], S["y"], rec["s"], rec["d"])
    err_v = S["v"] - rec["v"]
    length = rec["length"][0]
    width = rec["width"][0]
    off = _offroad_steps(geom, S["x"][1:], S["y"][1:], length, width, offroad_tol)
    hard = S["a"][1:] <= hard_brake
    rec_off = _offroad_steps(geom, rec["s"][1:], rec["d"][1:], length, width, offroad_tol)
    rec_a = np.diff(rec["v"], axis=0) / dt
    eb = metrics.emergency_braking(log_text)
    eb_t = [t for v, t in eb if v in tset]
    eb_o = [t for v, t in eb if v not in tset]
    eb_steps = metrics.per_step_counts([t for _, t in eb], t0 * dt, dt, H)
    m: dict[str, Any] = {
        "dt": dt, "t0": (t0 - tracks.frames[0]) * dt, "t0_frame": int(t0), "t0_time": t0 * dt,
        "history": sel.history_steps * dt, "horizon": H * dt, "steps": H,
        "targets": [int(v) for v in sel.targets], "eligible_targets": sel.eligible,
        "time_s": [round((k + 1) * dt, 10) for k in range(H)],
        "rmse_position_m": metrics.rmse(err_pos[1:]).tolist(),
        "rmse_speed_mps": metrics.rmse(err_v[1:]).tolist(),
        "mean_error_position_m": metrics.mean_error(err_pos[1:]).tolist(),
        "mean_error_speed_mps": metrics.mean_error(err_v[1:]).tolist(),
        "collisions": counter.events,
        "collisions_target": counter.target_events,
        "collisions_other": counter.other_events,
        "collisions_target_collider": counter.target_collider_events,
        "collisions_target_victim": counter.target_victim_events,
        "collision_vehicle_steps": counter.vehicle_steps,
        "collision_vehicle_steps_target": counter.target_vehicle_steps,
        "collision_vehicle_steps_other": counter.other_vehicle_steps,
        "collision_pairs": sorted(sorted(p) for p in counter.pairs),
        "offroad": int(off.sum()),
        "offroad_vehicles": int(off.any(axis=0).sum()),
        "hard_brakes": int(hard.sum()),
        "hard_brake_vehicles": int(hard.any(axis=0).sum()),
        "hard_brake_threshold": hard_brake,
        "emergency_braking": len(eb),
        "emergency_braking_target": len(eb_t),
        "emergency_braking_other": len(eb_o),
        "events_per_step": {
            "collisions": coll_steps.tolist(),
            "collision_vehicle_steps": coll_vsteps.tolist(),
            "offroad": np.cumsum(off.sum(axis=1)).tolist(),
            "hard_brakes": np.cumsum(hard.sum(axis=1)).tolist(),
            "emergency_braking": np.cumsum(eb_steps).tolist(),
        },
        "recorded": {"offroad": int(rec_off.sum()), "hard_brakes": int((rec_a <= hard_brake).sum())},
        # target-steps where SUMO's lane-based leader did not overlap the target sideways and
        # the nearest overlapping vehicle ahead was used instead (see _Reader._overlaps)
        "leaders_relinked": int(reader.relinked),
    }
    traj = _trajectories(sel, S, L, rec, err_pos, err_v, dt, accel_cmd if drive else None)
    fcd = _strip_generated((tmpdir / "fcd.xml").read_bytes()) if (tmpdir / "fcd.xml").exists() else None
    tmp.cleanup()
    header = _log_header(scenario, sel, ctrl, others)
    return RunResult(metrics=m, trajectories=traj, selection=sel, log=header + log_text, fcd=fcd,
                     others_xml=others_types[0] if others_types is not None else None)


def _offroad_steps(geom: metrics.RoadGeometry, x: np.ndarray, y: np.ndarray, length: np.ndarray,
                   width: np.ndarray, tol: float) -> np.ndarray:
    """(steps, targets) off-road flags in one vectorised call (x = front bumper)."""
    shape = x.shape
    lb = np.broadcast_to(length, shape).ravel()
    wb = np.broadcast_to(width, shape).ravel()
    return metrics.offroad(geom, x.ravel() - 0.5 * lb, y.ravel(), wb, tol=tol).reshape(shape)


def _strip_generated(xml: bytes) -> bytes:
    """Drop SUMO's leading "generated on <date>" comment (it also names temporary paths),
    so the same run gives the same bytes."""
    start = xml.find(b"<!-- generated on")
    if start < 0:
        return xml
    end = xml.find(b"-->", start)
    return xml[:start] + xml[end + 3:].lstrip(b"\n")


def _preset(name: str) -> IDMParams:
    if name in PRESETS:
        return PRESETS[name]
    if name == "fit":
        from sumo_pf.models.population import load_population
        from sumo_pf.models.population import POPULATION_FILE

        return load_population(POPULATION_FILE)
    raise InputError(f"--others-preset must be one of {', '.join(PRESETS)}, fit, estimated; "
                     f"not {name!r}")


def _hand_over(ls: Any, eng: Any, was_in: np.ndarray, sumo_driven: np.ndarray,
               idm_type: dict[int, str]) -> None:
    """Vehicles SUMO drives (--others idm) that the engine just inserted: switch them to
    their XML IDM type, release the speed the exact insertion pinned, default safety
    checks; no own lane changes (the targets cannot change lanes either)."""
    for i in np.flatnonzero(eng.in_sim & ~was_in & sumo_driven):
        vid = eng.sids[i]
        ls.vehicle.setType(vid, idm_type[int(eng.ids[i])])
        ls.vehicle.setSpeed(vid, -1.0)
        ls.vehicle.setSpeedMode(vid, 31)
        ls.vehicle.setLaneChangeMode(vid, 0)


def _target_column(tracks: Tracks, sel: Selection, col: str) -> np.ndarray:
    at_t0 = tracks.df[tracks.df["frame"] == sel.t0_frame].set_index("vehicle_id")[col]
    return at_t0.reindex(list(sel.targets)).to_numpy(dtype=float)


def _store(S: dict, L: dict, r: _Reader, k: int) -> None:
    S["x"][k], S["y"][k], S["v"][k], S["a"][k] = r.x, r.y, r.v, r.a
    S["gap"][k], S["v_lead"][k] = r.gap, r.v_lead
    L["lane"][k], L["leader"][k] = r.lane, r.leader


def _recorded(tracks: Tracks, sel: Selection) -> dict[str, np.ndarray]:
    """The targets' recorded states over [t0, t0 + H] as (H + 1, n) arrays."""
    t0, H = sel.t0_frame, sel.horizon_steps
    df = tracks.df
    df = df[(df["frame"] >= t0) & (df["frame"] <= t0 + H) & df["vehicle_id"].isin(sel.targets)]
    out = {}
    for c in ("s", "d", "v", "lane", "length", "width"):
        p = df.pivot(index="frame", columns="vehicle_id", values=c)
        out[c] = p.reindex(index=range(t0, t0 + H + 1), columns=list(sel.targets)).to_numpy()
    return out


def _trajectories(sel: Selection, S: dict, L: dict, rec: dict, err_pos: np.ndarray,
                  err_v: np.ndarray, dt: float, accel_cmd: np.ndarray | None) -> pd.DataFrame:
    H1, n = S["x"].shape
    step = np.repeat(np.arange(H1), n)
    cmd = np.full((H1, n), np.nan)
    if accel_cmd is not None:
        cmd[:-1] = accel_cmd
    return pd.DataFrame({
        "vehicle_id": np.tile(np.asarray(sel.targets, dtype=np.int64), H1),
        "step": step, "frame": step + sel.t0_frame, "time": (step + sel.t0_frame) * dt,
        "s_sim": S["x"].ravel(), "d_sim": S["y"].ravel(), "v_sim": S["v"].ravel(),
        "a_sim": S["a"].ravel(), "lane_sim": L["lane"].ravel(),
        "leader_sim": L["leader"].ravel(), "gap_sim": S["gap"].ravel(),
        "v_lead_sim": S["v_lead"].ravel(), "a_cmd": cmd.ravel(),
        "s_rec": rec["s"].ravel(), "d_rec": rec["d"].ravel(), "v_rec": rec["v"].ravel(),
        "lane_rec": rec["lane"].ravel().astype(np.int64),
        "error_position_m": err_pos.ravel(), "error_speed_mps": err_v.ravel(),
    })


def _progress(total: int, wanted: bool):
    if not wanted or not (sys.stderr.isatty() or total > 2000):
        return None
    from tqdm import tqdm

    return tqdm(total=total, file=sys.stderr, unit="step", desc="sumo-pf run", leave=False)


def _log_header(scenario: Any, sel: Selection, ctrl: Any, others: str) -> str:
    return (f"# sumo-pf run: scenario {getattr(scenario, 'name', '')}, model "
            f"{getattr(ctrl, 'name', ctrl)}, others {others}\n"
            f"# t0 frame {sel.t0_frame}, history {sel.history_steps} steps, horizon "
            f"{sel.horizon_steps} steps, {len(sel.targets)} target(s) of {sel.eligible} eligible: "
            f"{list(sel.targets)}\n# SUMO's warnings follow\n")


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    return x


_FIRST = ("model", "scenario", "seed", "dt", "t0", "t0_frame", "t0_time", "history", "horizon",
          "steps", "targets")


def _ordered(m: dict[str, Any]) -> dict[str, Any]:
    return {**{k: m[k] for k in _FIRST if k in m}, **{k: v for k, v in m.items() if k not in _FIRST}}


def metrics_json(m: dict[str, Any]) -> str:
    """metrics.json text: fixed key order, NaN refused (it is not JSON)."""
    return json.dumps(_jsonable(m), indent=1, allow_nan=False) + "\n"


def write_outputs(result: RunResult, out: str | Path, force: bool = False) -> Path:
    """Write metrics.json, trajectories.parquet, fcd.xml, run.log, the plots and (with
    --others idm) others.add.xml into
    ``out`` atomically (a failure leaves no partial directory)."""
    from sumo_pf.evaluation import plots
    from sumo_pf.atomic import atomic_dir

    with atomic_dir(out, force=force) as tmp:
        (tmp / "metrics.json").write_text(metrics_json(result.metrics), encoding="utf-8")
        result.trajectories.to_parquet(tmp / "trajectories.parquet", index=False)
        if result.fcd is not None:
            (tmp / "fcd.xml").write_bytes(result.fcd)
        if result.others_xml is not None:
            (tmp / "others.add.xml").write_text(result.others_xml, encoding="utf-8")
        (tmp / "run.log").write_text(result.log, encoding="utf-8")
        plots.rmse_over_time(result.metrics, tmp / "rmse.png")
        plots.cumulative_events(result.metrics, tmp / "events.png")
    return Path(out)
