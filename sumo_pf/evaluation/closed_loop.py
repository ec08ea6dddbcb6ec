"""The closed loop: target vehicles driven by a controller inside libsumo, step by step.

The scene starts at t0 from the recorded states of every vehicle present; vehicles that
enter later are inserted at their recorded entry state and frame, and leave after their
last frame (:class:`sumo_pf.sumo.replay.ReplayEngine`). Non-target vehicles follow the
recording exactly (``others="replay"``) or are driven by SUMO's own deterministic IDM
(``others="idm"``, types from :mod:`sumo_pf.evaluation.others`). Each step every target
reads its own state and its leader from SUMO (:class:`sumo_pf.sumo.state.TargetState`),
the controller computes all accelerations at once and SUMO realises them exactly (speed
mode 0, ballistic update). A controller with a lateral model (``lateral_speeds(inp)``
returning speeds, :mod:`sumo_pf.models.lateral`) moves its targets sideways too: each step
the target is placed, with moveToXY (keepRoute 2, exact, sumo-facts), at the front-bumper
position SUMO's ballistic update gives for the commanded acceleration, ``x + (v + v') dt
/ 2`` with ``v' = v + a dt``, and at ``y + vy dt``, with speed ``v'``; SUMO maps it to the
lane it is now in (a lane change changes its lane index) and still checks collisions. A
controller without one (``None``) keeps its targets' t0 lateral offset and is driven by
setAcceleration, as before lateral motion existed. What SUMO showed is returned as arrays (:class:`Simulated`);
errors and events are computed from them (:mod:`sumo_pf.evaluation.metrics`), never from
the model's own bookkeeping.

Time: the simulation's clock equals the data's (SUMO time = frame * dt), so SUMO's log
lines map straight onto frames.
"""
from __future__ import annotations

import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from sumo_pf.data.tracks import Tracks
from sumo_pf.errors import InputError
from sumo_pf.evaluation.others import OthersTypes
from sumo_pf.evaluation.targets import Selection
from sumo_pf.models.controllers import ControlInput
from sumo_pf.models.lateral import RoadLanes
from sumo_pf.sumo.replay import ReplayEngine, ReplayError
from sumo_pf.sumo.session import SumoSession
from sumo_pf.sumo.state import CollisionCounter, TargetState, hand_over

#: the per-step states of the targets, as (H + 1, n) arrays (row 0 = the state at t0)
STATES = ("x", "y", "v", "a", "gap", "v_lead")
#: the same, integer valued
LABELS = ("lane", "leader")


@dataclass
class Simulated:
    """What SUMO showed for the targets over the horizon: ``states`` (:data:`STATES`) and
    ``labels`` (:data:`LABELS`) per step and target, the accelerations commanded (None when
    the targets were replayed), the collisions and their cumulative counts per step, the
    leader re-links (:class:`sumo_pf.sumo.state.Leaders`), SUMO's log, and its FCD output
    of the whole scene (None unless asked for)."""

    states: dict[str, np.ndarray]
    labels: dict[str, np.ndarray]
    accel_cmd: np.ndarray | None
    #: lateral speeds commanded per step (None: no lateral model, targets kept their offset)
    lateral_cmd: np.ndarray | None
    collisions: CollisionCounter
    collision_events_per_step: np.ndarray
    collision_vehicle_steps_per_step: np.ndarray
    leaders_relinked: int
    sumo_log: str
    fcd: bytes | None
    #: what the controller's lateral model chose (intents, t0 lateral speeds), or None
    lateral_info: dict[str, Any] | None = None


class _Recorder:
    """Fills the per-step arrays of :class:`Simulated` as the loop goes."""

    def __init__(self, steps: int, n: int) -> None:
        self.states = {k: np.empty((steps + 1, n)) for k in STATES}
        self.labels = {k: np.empty((steps + 1, n), dtype=np.int64) for k in LABELS}
        self.accel_cmd = np.zeros((steps, n))
        self.lateral_cmd = np.zeros((steps, n))
        self.lateral = False  # did the controller command lateral speeds?
        self.events = np.zeros(steps, dtype=np.int64)
        self.vehicle_steps = np.zeros(steps, dtype=np.int64)

    def store(self, st: TargetState, k: int) -> None:
        S, L = self.states, self.labels
        S["x"][k], S["y"][k], S["v"][k], S["a"][k] = st.x, st.y, st.v, st.a
        S["gap"][k], S["v_lead"][k] = st.gap, st.v_lead
        L["lane"][k], L["leader"][k] = st.lane, st.leader


def simulate(scenario: Any, sel: Selection, ctrl: Any, seed: int, others: str,
             others_types: OthersTypes | None, fcd_output: bool = False, progress: bool = True,
             on_step: Callable[[Any, int], None] | None = None) -> Simulated:
    """Run the closed loop of ``ctrl`` (prepared) on the targets of ``sel``.

    ``on_step(libsumo, k)`` is called at t0 (k = 0) and after every step k (a probe for
    tests and diagnostics; it must not change the simulation)."""
    with tempfile.TemporaryDirectory(prefix="sumo-pf-run-") as tmp:
        tmpdir = Path(tmp)
        additional: list[Path] = []
        if others_types is not None:
            additional.append(tmpdir / "others.add.xml")
            additional[-1].write_text(others_types.xml, encoding="utf-8")
        # warnings still reach the error log (counted later) but not the user's console
        extra = ["--no-warnings", "true"]
        if fcd_output:
            extra += ["--fcd-output", str(tmpdir / "fcd.xml")]
        bar = _progress(sel.horizon_steps, progress)
        try:
            with SumoSession() as sess:
                # SUMO time = frame * dt: the engine reaches t0 after its first step
                sess.start(scenario.net_file, float(scenario.tracks.dt), extra_options=extra,
                           seed=seed, additional_files=additional,
                           begin=(sel.t0_frame - 1) * float(scenario.tracks.dt),
                           log_file=tmpdir / "sumo.log")
                rec, counter, relinked = _loop(sess, scenario, sel, ctrl, others,
                                               others_types, bar, on_step)
        except ReplayError as exc:  # libsumo's own errors arrive as SumoError (InputError)
            hint = "; try a shorter --horizon" if exc.left_network else ""
            raise InputError(f"SUMO lost a vehicle during the run ({exc}){hint}") from None
        finally:
            if bar is not None:
                bar.close()
        log_path, fcd_path = tmpdir / "sumo.log", tmpdir / "fcd.xml"  # complete after close
        log_text = log_path.read_text(errors="replace") if log_path.exists() else ""
        fcd = fcd_path.read_bytes() if fcd_path.exists() else None
    drive = not getattr(ctrl, "follows_recording", False)
    info = getattr(ctrl, "lateral_info", None)
    return Simulated(states=rec.states, labels=rec.labels,
                     accel_cmd=rec.accel_cmd if drive else None,
                     lateral_cmd=rec.lateral_cmd if rec.lateral else None, collisions=counter,
                     collision_events_per_step=rec.events,
                     collision_vehicle_steps_per_step=rec.vehicle_steps,
                     leaders_relinked=relinked, sumo_log=log_text, fcd=fcd,
                     lateral_info=info() if rec.lateral and callable(info) else None)


def _engine(sess: SumoSession, scenario: Any, sel: Selection, others: str,
            drive: bool) -> ReplayEngine:
    """The replay engine for the run. It moves every vehicle it does not count as one of
    its "targets": with --others idm nobody (SUMO drives the others), else everybody but
    the model's targets (all of them with the replay model)."""
    tracks = scenario.tracks
    targets = np.asarray(sel.targets, dtype=np.int64)
    if others == "idm":
        engine_targets = tracks.vehicle_ids if drive else np.setdiff1d(tracks.vehicle_ids, targets)
    else:
        engine_targets = targets if drive else np.array([], dtype=np.int64)
    t0 = sel.t0_frame
    return ReplayEngine(sess, tracks, scenario.network, t0, t0 + sel.horizon_steps,
                        targets=engine_targets, control_targets=others != "idm",
                        keep_targets=True)


def _loop(sess: SumoSession, scenario: Any, sel: Selection, ctrl: Any, others: str,
          others_types: OthersTypes | None, bar: Any,
          on_step: Callable[[Any, int], None] | None) -> tuple[_Recorder, CollisionCounter, int]:
    tracks = scenario.tracks
    dt = float(tracks.dt)
    H = sel.horizon_steps
    tids = [str(v) for v in sel.targets]
    targets = np.asarray(sel.targets, dtype=np.int64)
    drive = not getattr(ctrl, "follows_recording", False)
    types = others_types.of_vehicle if others_types is not None else {}
    counter = CollisionCounter(targets=frozenset(tids))
    rec = _Recorder(H, len(tids))
    ls = sess.libsumo
    eng = _engine(sess, scenario, sel, others, drive)
    sumo_driven = eng.is_target & ~np.isin(eng.ids, targets)

    def advance(first: bool) -> None:
        """One engine step, then hand the vehicles it just inserted to SUMO's model
        (--others idm; nobody is SUMO-driven otherwise)."""
        was_in = eng.in_sim.copy()
        if first:
            eng.start()
        else:
            eng.step()
        entered = np.flatnonzero(eng.in_sim & ~was_in & sumo_driven)
        hand_over(sess, [(eng.sids[i], types[int(eng.ids[i])]) for i in entered])

    advance(first=True)
    if drive:
        sess.control(tids)
    state = TargetState(sess, tids, bool(getattr(ctrl, "wants_neighbours", False)))
    state.read()
    rec.store(state, 0)
    if on_step is not None:
        on_step(ls, 0)
    lengths = _target_column(tracks, sel, "length")
    side = _Sideways(tracks, sel)
    n_coll = len(eng.collisions)
    for k in range(H):
        if drive:
            inp = _input(state, targets, lengths, side, dt, k)
            acc = _command(ctrl, inp, state, dt, k)
            rec.accel_cmd[k] = acc
            vy = _lateral(ctrl, inp, k)
            if vy is None:
                sess.set_accelerations(tids, acc)
            else:
                rec.lateral = True
                rec.lateral_cmd[k] = vy
                v_next = np.maximum(state.v + acc * dt, 0.0)
                sess.move_to(tids, state.x + 0.5 * (state.v + v_next) * dt, state.y + vy * dt,
                             v_next)
            side.y_prev = state.y.copy()
        advance(first=False)  # moves / inserts / removes the recorded vehicles, steps SUMO
        counter.add_step((a, b) for _, a, b in eng.collisions[n_coll:])
        n_coll = len(eng.collisions)
        rec.events[k] = counter.events
        rec.vehicle_steps[k] = counter.vehicle_steps
        state.read()
        rec.store(state, k + 1)
        if on_step is not None:
            on_step(ls, k + 1)
        if bar is not None:
            bar.update(1)
    return rec, counter, state.relinked


class _Sideways:
    """What lateral models see of the road: the targets' widths, the recorded lateral
    speed at t0 (step 0's ``vy``), the lanes' borders, and the previous step's d."""

    def __init__(self, tracks: Tracks, sel: Selection) -> None:
        self.width = _target_column(tracks, sel, "width")
        self.lanes = RoadLanes.from_road(tracks.road)
        self.borders = {int(l.index): (float(l.d_right), float(l.d_left)) for l in tracks.road.lanes}
        df = tracks.df
        ids = list(sel.targets)
        d = {f: df[df["frame"] == f].set_index("vehicle_id")["d"].reindex(ids).to_numpy(float)
             for f in (sel.t0_frame - 1, sel.t0_frame)}
        vy0 = (d[sel.t0_frame] - d[sel.t0_frame - 1]) / float(tracks.dt)
        self.vy0 = np.where(np.isfinite(vy0), vy0, 0.0)
        self.y_prev: np.ndarray | None = None

    def fields(self, st: TargetState, lengths: np.ndarray, dt: float) -> dict[str, np.ndarray]:
        lo, hi = self.lanes.span(st.x - 0.5 * lengths)
        nan2 = (np.nan, np.nan)
        lr = np.array([self.borders.get(int(i), nan2) for i in st.lane], dtype=float).reshape(-1, 2)
        vy = self.vy0 if self.y_prev is None else (st.y - self.y_prev) / dt
        return {"vy": vy.copy(), "width": self.width, "d_min": lo + 0.5 * self.width,
                "d_max": hi - 0.5 * self.width, "lane_right": lr[:, 0], "lane_left": lr[:, 1]}


def _input(st: TargetState, targets: np.ndarray, lengths: np.ndarray, side: _Sideways,
           dt: float, k: int) -> ControlInput:
    """What the targets see at step ``k`` (copies: a controller cannot change the state)."""
    return ControlInput(ids=targets, v=st.v.copy(), gap=st.gap.copy(), v_lead=st.v_lead.copy(),
                        a=st.a.copy(), s=st.x.copy(), d=st.y.copy(), lane=st.lane.copy(),
                        length=lengths, dt=dt, step=k,
                        neighbours=st.neighbour_features() if st.neighbours else None,
                        **side.fields(st, lengths, dt))


def _checked(ctrl: Any, out: Any, n: int, what: str, k: int, dt: float) -> np.ndarray:
    arr = np.asarray(out, dtype=float)
    if arr.shape != (n,) or not np.isfinite(arr).all():
        bad = (f"{arr.size} {what}s for {n} targets" if arr.shape != (n,)
               else f"a non-finite {what}")
        raise InputError(f"model {getattr(ctrl, 'name', ctrl)} returned {bad} at step {k} "
                         f"(t = {k * dt:g} s after t0)")
    return arr


def _command(ctrl: Any, inp: ControlInput, st: TargetState, dt: float, k: int) -> np.ndarray:
    """The controller's accelerations for step ``k``, checked; a car cannot reverse."""
    acc = _checked(ctrl, ctrl.accelerations(inp), len(inp.ids), "acceleration", k, dt)
    return np.maximum(acc, -st.v / dt)


def _lateral(ctrl: Any, inp: ControlInput, k: int) -> np.ndarray | None:
    """The controller's lateral speeds for step ``k`` (checked), or None without a
    lateral model."""
    get = getattr(ctrl, "lateral_speeds", None)
    out = get(inp) if callable(get) else None
    return None if out is None else _checked(ctrl, out, len(inp.ids), "lateral speed", k, inp.dt)


def _target_column(tracks: Tracks, sel: Selection, col: str) -> np.ndarray:
    at_t0 = tracks.df[tracks.df["frame"] == sel.t0_frame].set_index("vehicle_id")[col]
    return at_t0.reindex(list(sel.targets)).to_numpy(dtype=float)


def _progress(total: int, wanted: bool) -> Any:
    if not wanted or not (sys.stderr.isatty() or total > 2000):
        return None
    from tqdm import tqdm

    return tqdm(total=total, file=sys.stderr, unit="step", desc="sumo-pf run", leave=False)
