"""The one module that owns libsumo: options, start/close, insertion and control primitives.

libsumo is a process-wide singleton: a second ``start`` silently replaces the running
simulation, so :class:`SumoSession` refuses to start while another session is open.
The primitives are deliberately thin (they sit in the closed-loop hot path; each libsumo
call costs ~0.3-0.6 us, see sumo-facts) and take plain lists / numpy arrays.

Conventions: vehicle ids are strings (``str(Tracks.vehicle_id)``); positions are the
network's x / y, which equal Tracks s / d (see :mod:`sumo_pf.sumo.network`); ``x`` of a
vehicle is its FRONT bumper (what ``vehicle.getPosition`` and ``moveToXY`` use). Leaders
and the targets' state are read by :mod:`sumo_pf.sumo.state`.
"""
from __future__ import annotations

import os
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

import numpy as np

from sumo_pf.sumo import clock
from sumo_pf.sumo.errors import is_libsumo_error, run_error, start_error
from sumo_pf.sumo.network import EDGE_ID

#: one route over the single edge; every vehicle uses it.
ROUTE_ID = "r0"
#: SUMO's angle for driving along +x (0 = north, clockwise).
EAST = 90.0
#: moveToXY keepRoute=2: map to the nearest lane of any edge, keep the exact position.
KEEP_ROUTE_ANY = 2
#: speed mode 0 / lane-change mode 0: SUMO applies exactly what it is told.
NO_CHECKS = 0

_ACTIVE: "SumoSession | None" = None


def active() -> "SumoSession | None":
    """The session open in this process, if any (a fork must not copy it)."""
    return _ACTIVE


@contextmanager
def captured_fd2() -> Iterator[list[str]]:
    """SUMO's C++ side writes its start errors to file descriptor 2, not to the error log:
    catch them there (yields a list that holds the text afterwards)."""
    out: list[str] = []
    sys.stderr.flush()
    with tempfile.TemporaryFile() as f:
        saved = os.dup(2)
        os.dup2(f.fileno(), 2)
        try:
            yield out
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            f.seek(0)
            out.append(f.read().decode(errors="replace"))


class InsertionError(RuntimeError):
    """A vehicle that should be in the simulation is not (never a silent drop); ``missing``
    holds their ids."""

    def __init__(self, message: str, missing: Sequence[str] = ()) -> None:
        super().__init__(message)
        self.missing = list(missing)


def base_options(dt: float, seed: int = 42, lateral_resolution: float | None = None) -> list[str]:
    """The options every sumo-pf simulation uses (sumo-facts): ballistic update, collisions
    reported but nobody teleported, no motorway right-overtaking rule, deterministic."""
    opts = ["--step-length", repr(float(dt)),
            "--step-method.ballistic", "true",
            "--collision.action", "warn",
            "--collision.mingap-factor", "0",
            "--time-to-teleport", "-1",
            "--lanechange.overtake-right", "true",
            "--no-step-log", "true",
            "--seed", str(int(seed)),
            "--default.speeddev", "0"]
    if lateral_resolution is not None:
        opts += ["--lateral-resolution", repr(float(lateral_resolution))]
    return opts


class SumoSession:
    """A libsumo simulation, as a context manager. Only one may be open per process.

    ``start`` captures SUMO's warnings (emergency braking, collisions) in ``log_file`` so
    they can be counted afterwards (:meth:`warnings`).
    """

    def __init__(self) -> None:
        self.dt: float = 0.0
        self.log_file: Path | None = None
        self._tmp: tempfile.TemporaryDirectory | None = None
        self._types: set[str] = set()
        self._pending: set[str] = set()
        self._ls = None

    # -- lifecycle ---------------------------------------------------------------------
    def start(self, net: str | Path, dt: float, extra_options: Sequence[str] = (),
              seed: int = 42, lateral_resolution: float | None = 0.1,
              additional_files: Sequence[str | Path] = (), begin: float = 0.0,
              insertion_checks: str = "none", log_file: str | Path | None = None) -> "SumoSession":
        """Start SUMO on ``net`` with step ``dt``. ``lateral_resolution`` enables the
        sublane model so recorded lateral positions are kept (None disables it);
        ``insertion_checks="none"`` makes every insertion exact (an overlap then shows up
        as a collision instead of a vehicle pending forever)."""
        global _ACTIVE
        if _ACTIVE is not None:
            raise RuntimeError("a SUMO session is already running in this process "
                               "(libsumo is a singleton); close it first")
        import libsumo

        if log_file is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="sumo-pf-")
            log_file = Path(self._tmp.name) / "sumo.log"
        self.log_file = Path(log_file)
        self.dt = float(dt)
        cmd = ["sumo", "-n", str(net), "--begin", repr(float(begin)),
               "--error-log", str(self.log_file), "--insertion-checks", insertion_checks,
               *base_options(dt, seed, lateral_resolution)]
        if additional_files:
            cmd += ["-a", ",".join(str(p) for p in additional_files)]
        cmd += list(extra_options)
        loading = start_captured(libsumo, cmd)
        if loading:  # warnings while loading: pass them on as before
            sys.stderr.write(loading)
        _ACTIVE = self
        self._ls = libsumo
        clock.note_time(float(begin))
        libsumo.route.add(ROUTE_ID, [EDGE_ID])
        self._types = set(libsumo.vehicletype.getIDList())
        self._pending = set()
        return self

    def close(self) -> None:
        global _ACTIVE
        if _ACTIVE is self and self._ls is not None:
            self._ls.close()
            _ACTIVE = None
        self._ls = None

    def __enter__(self) -> "SumoSession":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        """Closes SUMO; a libsumo exception leaving the block becomes a
        :class:`~sumo_pf.sumo.errors.SumoError` with SUMO's own text and time."""
        translated = None
        if exc is not None and is_libsumo_error(exc):
            try:
                t = self.time
            except Exception:  # the simulation may be gone already
                t = None
            self._close_after_error()
            translated = run_error(exc, "\n".join(self.warnings()), t)
        self.close()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None
        if translated is not None:
            raise translated from None

    def _close_after_error(self) -> None:
        global _ACTIVE
        if _ACTIVE is self and self._ls is not None:
            _close_quietly(self._ls)
            _ACTIVE = None
        self._ls = None

    @property
    def libsumo(self):
        """The libsumo module, for callers that need a primitive not wrapped here."""
        if self._ls is None:
            raise RuntimeError("SUMO session is not started")
        return self._ls

    @property
    def time(self) -> float:
        return self.libsumo.simulation.getTime()

    # -- vehicle types -------------------------------------------------------------------
    def ensure_type(self, type_id: str, length: float, width: float, vclass: str = "passenger",
                    max_speed: float = 70.0) -> str:
        """A vType for replayed vehicles (copy of the default with the recorded size).
        NOTE (sumo-facts): setAccel/setDecel at run time do not change IDM's sqrt(a b) term;
        model-driven types must come from an XML vType file (``additional_files``)."""
        if type_id not in self._types:
            vt = self.libsumo.vehicletype
            vt.copy("DEFAULT_VEHTYPE", type_id)
            vt.setLength(type_id, float(length))
            vt.setWidth(type_id, float(width))
            vt.setVehicleClass(type_id, vclass)
            vt.setMaxSpeed(type_id, float(max_speed))
            vt.setSpeedFactor(type_id, 1.0)
            vt.setMinGap(type_id, 0.0)
            self._types.add(type_id)
        return type_id

    # -- insertion -----------------------------------------------------------------------
    def add_vehicle(self, vid: str, type_id: str, lane: int, pos: float, speed: float,
                    x: float | None = None, y: float | None = None, control: bool = True) -> None:
        """Insert ``vid`` so that after the NEXT :meth:`step` it is exactly at lane
        position ``pos`` (front bumper) of ``lane`` with ``speed``; with ``x, y`` also its
        exact lateral position (moveToXY on the pending vehicle). ``control`` puts it
        under external control at once. Call :meth:`step`, which checks the insertion."""
        ls = self.libsumo
        ls.vehicle.add(vid, ROUTE_ID, typeID=type_id, depart="now", departLane=str(int(lane)),
                       departPos=repr(float(pos)), departSpeed=repr(max(0.0, float(speed))))
        if x is not None and y is not None:
            ls.vehicle.moveToXY(vid, "", -1, float(x), float(y), EAST, KEEP_ROUTE_ANY)
            ls.vehicle.setSpeed(vid, max(0.0, float(speed)))
        if control:
            ls.vehicle.setSpeedMode(vid, NO_CHECKS)
            ls.vehicle.setLaneChangeMode(vid, NO_CHECKS)
        self._pending.add(vid)

    def control(self, vids: Iterable[str]) -> None:
        """Speed mode 0 and lane-change mode 0: commanded speeds/accelerations are realised
        exactly (no safety clipping, no own lane changes)."""
        veh = self.libsumo.vehicle
        for vid in vids:
            veh.setSpeedMode(vid, NO_CHECKS)
            veh.setLaneChangeMode(vid, NO_CHECKS)

    def remove(self, vids: Iterable[str]) -> None:
        veh = self.libsumo.vehicle
        for vid in vids:
            veh.remove(vid)

    # -- stepping ------------------------------------------------------------------------
    def step(self) -> None:
        """One simulation step; raises :class:`InsertionError` if a vehicle added since the
        last step is not in the network now (SUMO would otherwise drop it silently)."""
        ls = self.libsumo
        ls.simulationStep()
        if clock.CLOCK is not None:  # inside an isolated child: tell the parent the time
            clock.note_time(ls.simulation.getTime())
        if self._pending:
            present = set(ls.vehicle.getIDList())
            missing = self._pending - present
            # a vehicle placed off every lane is "present" for one step with no lane, then
            # vanishes (and getRoadID on it crashes libsumo 1.28): treat it as not inserted
            get_lane = ls.vehicle.getLaneID
            missing |= {v for v in self._pending & present if get_lane(v) == ""}
            self._pending = set()
            if missing:
                raise InsertionError(f"vehicle(s) not inserted at t={ls.simulation.getTime():g}: "
                                     f"{sorted(missing)[:10]}", sorted(missing))

    # -- control -------------------------------------------------------------------------
    def set_accelerations(self, vids: Sequence[str], accel: np.ndarray) -> None:
        """Command accelerations for the next step; exact under ballistic in speed mode 0
        (sumo-facts: 1e-13)."""
        set_acc = self.libsumo.vehicle.setAcceleration
        dt = self.dt
        for vid, a in zip(vids, np.asarray(accel, dtype=float).tolist()):
            set_acc(vid, a, dt)

    def move_to(self, vids: Sequence[str], x: np.ndarray, y: np.ndarray, v: np.ndarray) -> None:
        """Place vehicles exactly at front-bumper (x, y) with speed v after the next step
        (moveToXY keepRoute=2 + setSpeed: getSpeed() == v afterwards)."""
        veh = self.libsumo.vehicle
        move, set_speed = veh.moveToXY, veh.setSpeed
        for vid, xi, yi, vi in zip(vids, np.asarray(x, float).tolist(), np.asarray(y, float).tolist(),
                                   np.maximum(np.asarray(v, float), 0.0).tolist()):
            move(vid, "", -1, xi, yi, EAST, KEEP_ROUTE_ANY)
            set_speed(vid, vi)

    # -- bulk reads ----------------------------------------------------------------------
    def vehicle_ids(self) -> tuple[str, ...]:
        return self.libsumo.vehicle.getIDList()

    def positions(self, vids: Sequence[str]) -> np.ndarray:
        """(n, 2) front-bumper x, y."""
        get = self.libsumo.vehicle.getPosition
        return np.array([get(v) for v in vids], dtype=float).reshape(len(vids), 2)

    def speeds(self, vids: Sequence[str]) -> np.ndarray:
        get = self.libsumo.vehicle.getSpeed
        return np.array([get(v) for v in vids], dtype=float)

    def accelerations(self, vids: Sequence[str]) -> np.ndarray:
        get = self.libsumo.vehicle.getAcceleration
        return np.array([get(v) for v in vids], dtype=float)

    def lanes(self, vids: Sequence[str]) -> np.ndarray:
        get = self.libsumo.vehicle.getLaneIndex
        return np.array([get(v) for v in vids], dtype=np.int64)

    # -- counters ------------------------------------------------------------------------
    def collisions(self) -> set[tuple[str, str]]:
        """Distinct (collider, victim) pairs reported in the last step."""
        return {(c.collider, c.victim) for c in self.libsumo.simulation.getCollisions()}

    def teleports(self) -> int:
        return int(self.libsumo.simulation.getStartingTeleportNumber())

    def pending(self) -> tuple[str, ...]:
        return tuple(self.libsumo.simulation.getPendingVehicles())

    def warnings(self) -> list[str]:
        """SUMO's warning/error lines so far (e.g. 'performs emergency braking')."""
        if self.log_file is None or not self.log_file.exists():
            return []
        return [l for l in self.log_file.read_text(errors="replace").splitlines() if l.strip()]

    def emergency_braking_count(self) -> int:
        return sum("performs emergency braking" in l for l in self.warnings())


def start_captured(libsumo: Any, cmd: list[str]) -> str:
    """``libsumo.start(cmd)`` with SUMO's stderr captured: returns what SUMO printed while
    loading (warnings); a failed start closes libsumo and raises SUMO's own message as one
    line (:func:`sumo_pf.sumo.errors.start_error`)."""
    with captured_fd2() as captured:
        try:
            libsumo.start(cmd)
            failed = None
        except (libsumo.TraCIException, libsumo.FatalTraCIError) as exc:
            failed = exc
    if failed is not None:
        _close_quietly(libsumo)
        raise start_error(captured[0], failed) from None
    return captured[0]


def _close_quietly(libsumo) -> None:
    """Close libsumo after an error, when closing may raise too (nothing was started)."""
    try:
        libsumo.close()
    except Exception:
        pass
