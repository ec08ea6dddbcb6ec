"""Reading a running simulation's watched vehicles, one step at a time (``sumo-pf live``).

Why here: this is the SUMO side of live estimation and knows nothing of the filter. The
same :class:`FrameReader` serves libsumo (``sumo-pf live`` without ``--port``: SUMO runs in
an isolated child, :func:`stream_frames`, which sends each frame to the parent) and a
user's own TraCI connection (``sumo_pf.evaluation.live.LiveEstimator``): both modules
have the same ``vehicle`` / ``simulation`` API.

A frame holds, per watched vehicle, the observation form the online estimator takes:
``s`` = distance driven (``vehicle.getDistance``: SUMO's own odometer, continuous over
edges and lane changes), ``v``, and the leader's position in the same frame,
``lead_s = s + gap + minGap + leader length``, where ``gap`` is ``vehicle.getLeader``'s
(front to the leader's back, minus the follower's minGap), so the estimator's bumper gap
``lead_s - lead_length - s`` is SUMO's front-to-back distance. No leader within
``lookahead`` metres: NaN (free road).
"""
from __future__ import annotations

import math
import pickle
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from sumo_pf.errors import InputError

#: how far ahead a leader is looked for, m (beyond it the IDM's interaction is negligible)
LOOKAHEAD = 250.0


@dataclass
class Frame:
    """One step of the watched vehicles (see the module doc); ``time`` in s."""

    time: float
    ids: list[str]
    s: list[float]
    v: list[float]
    lead_s: list[float]
    lead_v: list[float]
    lead_length: list[float]
    length: list[float]


@dataclass
class FrameReader:
    """Reads :class:`Frame` s through ``traci`` (libsumo or traci). Watched: ``vehicles``
    (SUMO ids), or vehicles of type ``vtype``, or (both None) every vehicle."""

    traci: Any
    vehicles: frozenset[str] | None = None
    vtype: str | None = None
    lookahead: float = LOOKAHEAD
    _watch: dict[str, bool] = field(default_factory=dict)
    _size: dict[str, tuple[float, float]] = field(default_factory=dict)  # length, minGap
    _seen: set[str] = field(default_factory=set)  # vehicles whose departure step was skipped

    def watched(self, vid: str) -> bool:
        w = self._watch.get(vid)
        if w is None:
            if self.vehicles is not None:
                w = vid in self.vehicles
            elif self.vtype is not None:
                w = self.traci.vehicle.getTypeID(vid) == self.vtype
            else:
                w = True
            self._watch[vid] = w
        return w

    def _dims(self, vid: str) -> tuple[float, float]:
        d = self._size.get(vid)
        if d is None:
            veh = self.traci.vehicle
            d = self._size[vid] = (float(veh.getLength(vid)), float(veh.getMinGap(vid)))
        return d

    def read(self) -> Frame:
        """The watched vehicles now (after a simulation step). A vehicle is read from its
        second step on: at the step it departs SUMO reports its departure speed (e.g. 0 in a
        replayed recording, whose positions move on), which no driver drove, and one such
        frame is enough to collapse a posterior."""
        veh = self.traci.vehicle
        ids = []
        for x in veh.getIDList():
            if not self.watched(x):
                continue
            if x not in self._seen:
                self._seen.add(x)
                continue
            ids.append(x)
        fr = Frame(float(self.traci.simulation.getTime()), ids, [], [], [], [], [], [])
        nan = math.nan
        for vid in ids:
            s = float(veh.getDistance(vid))
            length, min_gap = self._dims(vid)
            fr.s.append(s)
            fr.v.append(float(veh.getSpeed(vid)))
            fr.length.append(length)
            lead = veh.getLeader(vid, self.lookahead)
            if lead and lead[0]:
                lid, gap = lead
                llen = self._dims(lid)[0]
                fr.lead_s.append(s + float(gap) + min_gap + llen)
                fr.lead_v.append(float(veh.getSpeed(lid)))
                fr.lead_length.append(llen)
            else:
                fr.lead_s.append(nan)
                fr.lead_v.append(nan)
                fr.lead_length.append(nan)
        return fr

    def forget(self, gone: Sequence[str]) -> None:
        """Drop the cached facts of vehicles that left (memory bounded by those present)."""
        for vid in gone:
            self._watch.pop(vid, None)
            self._size.pop(vid, None)
            self._seen.discard(vid)


def sumo_command(sumocfg: str, extra: Sequence[str] = ()) -> list[str]:
    """The SUMO command line of a live run: the user's configuration as it is."""
    return ["sumo", "-c", str(sumocfg), "--no-step-log", "true", *extra]


def stream_frames(send: Any, sumocfg: str, vehicles: Sequence[str] | None, vtype: str | None,
                  end: float | None, extra: Sequence[str] = ()) -> dict[str, Any]:
    """The child's side of ``sumo-pf live``: start libsumo on ``sumocfg``, send
    ``{"dt": step length}``, step until the simulation ends (or ``end`` s), and send each
    step's :class:`Frame` (pickled) through ``send``. Returns how it ended. Runs in :func:`sumo_pf.sumo.isolation.run_isolated`."""
    import libsumo

    from sumo_pf.sumo import clock
    from sumo_pf.sumo.session import _close_quietly, start_captured

    start_captured(libsumo, sumo_command(sumocfg, extra))
    reader = FrameReader(libsumo, None if vehicles is None else frozenset(vehicles), vtype)
    try:
        send.send_bytes(pickle.dumps({"dt": float(libsumo.simulation.getDeltaT())}))
        steps = run_steps(libsumo, reader, lambda fr: send.send_bytes(pickle.dumps(fr, protocol=5)),
                          end, on_time=clock.note_time if clock.CLOCK is not None else None)
    finally:
        _close_quietly(libsumo)
    return {"ended": "done", "steps": steps}


def run_steps(traci: Any, reader: FrameReader, emit: Callable[[Frame], None],
              end: float | None, on_time: Callable[[float], None] | None = None) -> int:
    """Step ``traci`` until no vehicle is expected any more or past ``end`` s (default: the
    configuration's own end, as plain ``sumo`` stops there; none configured: -1), emitting
    each step's frame; returns the number of steps. The one loop of libsumo and TraCI runs."""
    if end is None:
        configured = float(traci.simulation.getEndTime())
        end = configured if configured >= 0 else None
    n = 0
    prev: set[str] = set()
    while traci.simulation.getMinExpectedNumber() > 0:
        if end is not None and traci.simulation.getTime() >= end - 1e-9:
            break
        traci.simulationStep()
        fr = reader.read()
        if on_time is not None:
            on_time(fr.time)
        now = set(traci.vehicle.getIDList())
        reader.forget(list(prev - now))
        prev = now
        emit(fr)
        n += 1
    return n


def check_ids(text: str | None) -> list[str] | None:
    """``--vehicles a,b,c`` -> the ids (None: not given); an empty list is refused."""
    if text is None:
        return None
    ids = [x.strip() for x in text.split(",") if x.strip()]
    if not ids:
        raise InputError("--vehicles names no vehicle id")
    return ids


def write_demo_study(folder: str | Path, vehicles: int = 15, lanes: int = 2, length: float = 2000.0,
                     depart_until: float = 30.0, trucks: float = 0.2, seed: int = 0) -> Path:
    """A small study to try ``sumo-pf live`` on (and its tests and tools/perf_live.py):
    a straight ``netgenerate`` road of ``lanes`` lanes and ``length`` m, ``vehicles`` IDM
    cars and trucks (vTypes ``car``, ``truck``) departing over ``depart_until`` s.
    Returns the ``study.sumocfg``."""
    import subprocess

    from sumo_pf.sumo.network import sumo_binary

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    net = folder / "road.net.xml"
    res = subprocess.run([sumo_binary("netgenerate"), "--grid", "--grid.x-number", "2",
                          "--grid.y-number", "1", "--grid.length", repr(float(length)),
                          "--default.lanenumber", str(int(lanes)), "--default.speed", "33",
                          "--no-turnarounds", "true", "--seed", str(int(seed)), "-o", str(net)],
                         capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"netgenerate failed: {res.stderr.strip()}")
    n_truck = int(round(vehicles * trucks))
    (folder / "study.rou.xml").write_text(
        "<routes>\n"
        '  <vType id="car" carFollowModel="IDM" tau="1.2" accel="1.2" decel="2.0" sigma="0.3" '
        'length="4.5" minGap="2"/>\n'
        '  <vType id="truck" carFollowModel="IDM" tau="1.8" accel="0.8" decel="1.5" sigma="0.3" '
        'length="12" minGap="2.5" maxSpeed="25"/>\n'
        '  <route id="r" edges="A0B0"/>\n'
        f'  <flow id="c" type="car" route="r" begin="0" end="{depart_until!r}" '
        f'number="{vehicles - n_truck}" departLane="random" departSpeed="max"/>\n'
        + (f'  <flow id="t" type="truck" route="r" begin="0" end="{depart_until!r}" '
           f'number="{n_truck}" departLane="random" departSpeed="max"/>\n' if n_truck else "")
        + "</routes>\n")
    cfg = folder / "study.sumocfg"
    cfg.write_text(
        "<configuration>\n"
        '  <input><net-file value="road.net.xml"/><route-files value="study.rou.xml"/></input>\n'
        '  <time><step-length value="0.1"/></time>\n'
        '  <processing><step-method.ballistic value="true"/></processing>\n'
        f'  <random_number><seed value="{int(seed)}"/></random_number>\n'
        "</configuration>\n")
    return cfg
