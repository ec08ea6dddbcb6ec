"""Live estimation in a running SUMO simulation: the drivers of watched vehicles while they
drive (``sumo-pf live``, and :class:`LiveEstimator` for a user's own TraCI loop).

Each simulation step, the watched vehicles' state and leader
(:class:`sumo_pf.sumo.live.FrameReader`) go into a
:class:`~sumo_pf.estimation.online.OnlineEstimator`. Outputs, in ``--out DIR``, rewritten
atomically every ``every`` simulated seconds and at the end: ``drivers.csv`` (the
``sumo-pf estimate`` table; ``vehicle_id`` holds the SUMO id, plus the vehicle's
``length``), ``drivers.add.xml`` (its estimable drivers as vTypes, written by
``sumo-pf export-vtypes``'s code from that drivers.csv; absent while no driver is
estimable) and ``live.json`` (how far it got: SUMO time, steps, vehicles, skipped rows).

A vehicle that disappears and comes back (a teleport) keeps the row of its first stay;
the rows of its return are skipped and counted (``skipped.reappeared`` in live.json).

Two cores: with ``background=True`` (the default) the filter's update of step k runs in a
worker thread while the caller's thread steps SUMO to k + 1 (the online kernels release
the GIL). Frames are taken one at a time in the order fed, so the result is the same bits
as ``background=False``; at most one frame waits, so a filter slower than SUMO makes
:meth:`LiveEstimator.step` wait for it (memory stays bounded). A frame that is not after
the previous one, or holds a vehicle twice, is refused in the caller's thread (an
InputError, nothing changed); anything the worker raises is raised again by the next call.
"""
from __future__ import annotations

import hashlib
import json
import queue
import threading
import weakref
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pandas as pd

from sumo_pf.atomic import atomic_file
from sumo_pf.errors import InputError
from sumo_pf.estimation.config import FilterConfig
from sumo_pf.estimation.online import OnlineEstimator, check_order, check_unique
from sumo_pf.sumo.live import LOOKAHEAD, Frame, FrameReader, run_steps

DRIVERS = "drivers.csv"
VTYPES = "drivers.add.xml"
STATUS = "live.json"


def sumo_number(sumo_id: str) -> int:
    """The estimator's integer id of a SUMO vehicle: a hash of its id, so its random stream
    (and so its estimate) does not depend on which other vehicles are watched."""
    return int.from_bytes(hashlib.blake2b(sumo_id.encode(), digest_size=8).digest(), "little") >> 1


class _Share:
    """A step's rows in chunks for two threads (``OnlineEstimator.runner``): the worker
    posts a job and takes its chunks; the caller's thread takes them too while it waits to
    hand over a frame. Rows are independent, so who runs which chunk changes no bit."""

    def __init__(self) -> None:
        self.cv = threading.Condition()
        self.job: list[Any] | None = None  # [fn, next row, n, chunks running, error]

    def run(self, fn: Any, n: int) -> None:
        """The worker's side: every chunk of ``range(n)`` run (by either thread)."""
        from sumo_pf.estimation.online import RUNNER_CHUNK

        job = [fn, 0, n, 0, None, RUNNER_CHUNK]
        with self.cv:
            self.job = job
            self.cv.notify_all()
        while self._one(job):
            pass
        with self.cv:
            while job[3]:
                self.cv.wait()
            self.job = None
        if job[4] is not None:
            raise job[4]

    def _one(self, job: list[Any]) -> bool:
        with self.cv:
            lo = job[1]
            if lo >= job[2]:
                return False
            hi = job[1] = min(lo + job[5], job[2])
            job[3] += 1
        try:
            job[0](lo, hi)
        except BaseException as exc:  # raised by run() in the worker
            job[4] = exc
        finally:
            with self.cv:
                job[3] -= 1
                self.cv.notify_all()
        return True

    def help(self) -> bool:
        """The caller's side: run one chunk of the posted job, if there is one left."""
        job = self.job
        return job is not None and self._one(job)

    def idle(self) -> bool:
        """No chunk is left to take (call holding ``cv``)."""
        job = self.job
        return job is None or job[1] >= job[2]


class _Worker:
    """One thread applying frames to an estimator in the order they were put (so the
    result does not depend on timing); a queue of one frame bounds the lag. While the
    caller waits for room in the queue it runs chunks of the worker's step (:class:`_Share`)."""

    def __init__(self, estimator: OnlineEstimator) -> None:
        self.queue: queue.Queue[tuple[dict[str, np.ndarray], int] | None] = queue.Queue(maxsize=1)
        self.error: BaseException | None = None
        self.share = _Share()
        estimator.runner = self.share.run
        self.thread = threading.Thread(target=self._run, args=(estimator,), name="sumo-pf-estimator",
                                       daemon=True)
        self.thread.start()

    def _run(self, est: OnlineEstimator) -> None:
        while True:
            item = self.queue.get()
            with self.share.cv:  # room in the queue
                self.share.cv.notify_all()
            try:
                if item is None:
                    return
                if self.error is None:  # after a failure nothing more is applied
                    est.update(item[0], frame_number=item[1])
            except BaseException as exc:  # raised again in the caller's thread
                self.error = exc
            finally:
                self.queue.task_done()

    def raise_error(self) -> None:
        if self.error is not None:
            raise self.error

    def put(self, frame: dict[str, np.ndarray], number: int) -> None:
        """Hand over a frame; while the queue is full, help with the worker's step."""
        self.raise_error()
        share = self.share
        while True:
            try:
                self.queue.put_nowait((frame, number))
                return
            except queue.Full:
                pass
            if share.help():
                continue
            with share.cv:
                if self.queue.full() and share.idle():
                    share.cv.wait()

    def sync(self) -> None:
        """Wait until every frame put is applied."""
        self.queue.join()
        self.raise_error()

    @staticmethod
    def stop(q: "queue.Queue[tuple[dict[str, np.ndarray], int] | None]") -> None:
        q.put(None)


class LiveEstimator:
    """The drivers of a running simulation, as a hook: call :meth:`step` after each
    ``traci.simulationStep()`` of your loop (``traci``: the ``traci`` or ``libsumo``
    module, connected). ``vehicles``: SUMO ids to watch, or ``vtype``: a type to watch;
    neither = every vehicle. ``background``: the filter runs in a worker thread beside the
    caller's (see the module doc; the same numbers either way)."""

    def __init__(self, traci: Any, config: FilterConfig | None = None, seed: int = 0,
                 vehicles: Sequence[str] | None = None, vtype: str | None = None,
                 lookahead: float = LOOKAHEAD, dt: float | None = None, background: bool = True) -> None:
        self.reader = (FrameReader(traci, None if vehicles is None else frozenset(vehicles), vtype, lookahead)
                       if traci is not None else None)
        self.config, self.seed = config, seed
        self.dt = dt
        self.estimator: OnlineEstimator | None = None
        self._num: dict[str, int] = {}
        self._name: dict[int, str] = {}
        self._length: dict[int, float] = {}
        self.time = float("nan")
        self.steps = 0
        self.background = bool(background)
        self._worker: _Worker | None = None
        self._last: int | None = None

    def step(self) -> None:
        """Read the watched vehicles now and update their drivers."""
        if self.reader is None:
            raise InputError("this LiveEstimator has no TraCI connection; use feed()")
        if self.dt is None:
            self.dt = float(self.reader.traci.simulation.getDeltaT())
        self.feed(self.reader.read())

    def feed(self, fr: Frame) -> None:
        """Update from one :class:`~sumo_pf.sumo.live.Frame` (what :meth:`step` reads)."""
        if self.dt is None:
            raise InputError("the step length is unknown: pass dt=")
        if self.estimator is None:
            self.estimator = OnlineEstimator(self.config, dt=self.dt, seed=self.seed, on_reappear="skip")
            if self.background:
                self._worker = _Worker(self.estimator)
                weakref.finalize(self, _Worker.stop, self._worker.queue)
        number = int(round(fr.time / self.dt))
        check_order(number, self._last)  # here, so that a bad frame is refused at once
        nums = np.empty(len(fr.ids), dtype=np.int64)
        for k, sid in enumerate(fr.ids):
            n = self._num.get(sid)
            if n is None:
                n = self._num[sid] = sumo_number(sid)
                if n in self._name:
                    raise InputError(f"SUMO ids {sid!r} and {self._name[n]!r} hash alike; rename one")
                self._name[n] = sid
                self._length[n] = fr.length[k]
            nums[k] = n
        check_unique(np.sort(nums), number)
        frame = {"vehicle_id": nums, "s": np.asarray(fr.s, dtype=float),
                 "v": np.asarray(fr.v, dtype=float), "lead_s": np.asarray(fr.lead_s, dtype=float),
                 "lead_v": np.asarray(fr.lead_v, dtype=float),
                 "lead_length": np.asarray(fr.lead_length, dtype=float)}
        if self._worker is not None:
            self._worker.put(frame, number)
        else:
            self.estimator.update(frame, frame_number=number)
        self._last = number
        self.time = fr.time
        self.steps += 1

    def sync(self) -> None:
        """Wait for the worker thread to apply every frame fed (raising what it raised);
        :meth:`drivers`, :meth:`status`, :meth:`write` call it."""
        if self._worker is not None:
            self._worker.sync()

    def drivers(self) -> pd.DataFrame:
        """The drivers table so far, ``vehicle_id`` = SUMO id (sorted), with each vehicle's
        length."""
        if self.estimator is None:
            return pd.DataFrame({"vehicle_id": pd.Series(dtype=object)})
        self.sync()
        df = self.estimator.drivers()
        nums = df["vehicle_id"].to_numpy()
        df["vehicle_id"] = [self._name[int(n)] for n in nums]
        df["length"] = [self._length[int(n)] for n in nums]
        return df.sort_values("vehicle_id", kind="stable").reset_index(drop=True)

    def status(self) -> dict[str, Any]:
        self.sync()
        est = self.estimator
        return {"sumo_time": self.time if self.time == self.time else None, "steps": self.steps,
                "vehicles_seen": len(self._name), "present": len(est.present) if est else 0,
                "skipped": dict(est.skipped) if est else {}}

    def write(self, out: str | Path, final: bool = False, note: str | None = None) -> dict[str, Any]:
        """drivers.csv, drivers.add.xml (when a driver is estimable) and live.json in
        ``out``, each atomically; returns the status written."""
        from sumo_pf.estimation.pf.estimate import FLOAT_FORMAT
        from sumo_pf.sumo.vtypes import export_vtypes

        out = Path(out)
        self.sync()
        if final and self.estimator is not None:
            self.estimator.finish()
        df = self.drivers()
        st = self.status()
        st["final"] = final
        st["estimable"] = int(df["estimable"].sum()) if "estimable" in df else 0
        if len(df):
            with atomic_file(out / DRIVERS) as tmp:
                df.to_csv(tmp, index=False, float_format=FLOAT_FORMAT, lineterminator="\n")
            if st["estimable"]:
                # absolute desired speeds: the types are for this study, whose lanes set the limits
                info = export_vtypes(out / DRIVERS, out / VTYPES, step_length=float(self.dt or 0.1), speed="absolute",
                                     source=f"sumo-pf live at SUMO time {self.time:g} s")
                st["vtypes"] = len(info.type_ids)
        if note:
            st["ended"] = note
        with atomic_file(out / STATUS) as tmp:
            tmp.write_text(json.dumps(st, indent=1) + "\n")
        return st


def run_live(sumocfg: str | Path, out: str | Path, port: int | None = None,
             vehicles: Sequence[str] | None = None, vtype: str | None = None, every: float = 10.0,
             end: float | None = None, config: FilterConfig | None = None, seed: int = 0,
             host: str = "localhost") -> dict[str, Any]:
    """``sumo-pf live``: libsumo in an isolated child (``port`` None) or a SUMO already
    running with ``--remote-port port`` through TraCI; outputs in ``out`` (made by the
    caller) every ``every`` simulated s and at the end. SUMO failing or disconnecting:
    what was estimated is written, then an InputError (one line) says so."""
    live = LiveEstimator(None, config, seed)
    next_write = [every]

    def take(fr: Frame) -> None:
        live.feed(fr)
        if fr.time >= next_write[0] - 1e-9:
            live.write(out)
            next_write[0] = (np.floor(fr.time / every + 1e-9) + 1) * every

    if port is not None:
        return _run_traci(live, take, out, port, host, vehicles, vtype, end)
    return _run_child(live, take, out, str(sumocfg), vehicles, vtype, end)


def _fail(live: LiveEstimator, out: str | Path, what: str) -> InputError:
    live.write(out, final=True, note=what)
    return InputError(f"{what} at SUMO time {live.time:g} s after {live.steps} steps; "
                      f"wrote what was estimated to {out}")


def _run_traci(live: LiveEstimator, take: Any, out: str | Path, port: int, host: str,
               vehicles: Sequence[str] | None, vtype: str | None, end: float | None) -> dict[str, Any]:
    import traci
    from traci.exceptions import FatalTraCIError, TraCIException

    try:
        traci.init(port=port, host=host, numRetries=20)
    except (FatalTraCIError, TraCIException, OSError) as exc:
        raise InputError(f"--port {port}: cannot connect to SUMO ({exc})") from None
    live.dt = float(traci.simulation.getDeltaT())
    reader = FrameReader(traci, None if vehicles is None else frozenset(vehicles), vtype)
    try:
        run_steps(traci, reader, take, end)
    except (FatalTraCIError, TraCIException, OSError, EOFError) as exc:
        raise _fail(live, out, f"SUMO disconnected ({type(exc).__name__})") from None
    finally:
        try:
            traci.close()
        except Exception:  # already gone
            pass
    return live.write(out, final=True, note="done")


def _run_child(live: LiveEstimator, take: Any, out: str | Path, sumocfg: str,
               vehicles: Sequence[str] | None, vtype: str | None, end: float | None) -> dict[str, Any]:
    """SUMO steps in a forked child (sumo_pf.sumo.isolation) and sends frames; this
    process estimates them meanwhile (the two run on two cores)."""
    import multiprocessing as mp
    import pickle

    from sumo_pf.sumo.isolation import run_isolated
    from sumo_pf.sumo.live import stream_frames

    recv, send = mp.get_context("fork").Pipe(duplex=False)
    outcome: dict[str, Any] = {}

    def child() -> None:
        try:
            outcome["value"] = run_isolated(stream_frames, send, sumocfg, vehicles, vtype, end)
        except BaseException as exc:  # handed to the main thread
            outcome["error"] = exc

    th = threading.Thread(target=child, name="sumo-pf-live", daemon=True)
    th.start()
    try:
        while True:
            if recv.poll(0.05):
                msg = pickle.loads(recv.recv_bytes())
                if isinstance(msg, dict):  # the header: SUMO's step length
                    live.dt = float(msg["dt"])
                else:
                    take(msg)
            elif not th.is_alive():
                if recv.poll(0):
                    continue
                break
    finally:
        recv.close()
    th.join()
    err = outcome.get("error")
    if err is not None:
        if isinstance(err, InputError) and live.steps == 0:
            raise err  # SUMO could not start: nothing to write
        msg = str(err).split("; nothing was written")[0]
        raise _fail(live, out, msg) from None
    return live.write(out, final=True, note="done")
