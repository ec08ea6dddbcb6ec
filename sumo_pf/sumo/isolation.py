"""Run libsumo work in a child process, so a crash inside SUMO cannot take the caller down.

Why a child: libsumo runs SUMO inside the Python process, and a bad input can crash SUMO
(a segfault in ``simulationStep``): the whole process dies without a message, with the
user's unsaved results and its temp folders. :func:`run_isolated` runs ``fn(*args)`` in a
child, hands back its pickled result (or re-raises its exception) and turns a death by a
signal into :class:`SumoCrash` (an :class:`~sumo_pf.errors.InputError`: exit 2, one line).

Why fork (on Linux): the child inherits the prepared scenario, the compiled numba kernels
and any plug-in controller as they are, nothing is pickled on the way in and the results
are those of an in-process run, bit for bit; fork costs milliseconds where a spawned
interpreter costs a second of imports. It is safe because the parent never runs SUMO
itself while it forks (libsumo is a per-process singleton; with a session open in this
process, or off Linux, the child is spawned instead and the arguments must pickle).

What the child changes, and only in itself: ``tempfile.tempdir`` points into a scratch
folder the parent removes whatever happens (so a crash leaves no temp folder), and file
descriptor 2 goes into a file there, so SUMO's raw multi-line messages never reach the
user's terminal: on success they are passed on to the parent's stderr unchanged, on
failure they are condensed into the error (``sys.stderr`` of the child still is the real
terminal, for progress bars). The child records SUMO's clock in shared memory after every
step (:func:`sumo_pf.sumo.clock.note_time`, called by :class:`~sumo_pf.sumo.session.SumoSession`), so the
parent can say when SUMO crashed.
"""
from __future__ import annotations

import faulthandler
import os
import pickle
import shutil
import signal
import sys
import tempfile
import traceback
from pathlib import Path
from typing import Any, Callable, TypeVar

from sumo_pf.errors import InputError
from sumo_pf.sumo import clock as _clock
from sumo_pf.sumo.clock import in_child, note_time  # noqa: F401  (the child's side)
from sumo_pf.sumo.errors import condense

T = TypeVar("T")

#: name of the child's captured file descriptor 2 inside the scratch folder
_STDERR = "stderr.txt"
#: prefix of the scratch folders (one per isolated call, removed by the parent)
SCRATCH_PREFIX = "sumo-pf-child-"


class SumoCrash(InputError):
    """SUMO killed the process that ran it (a signal, or an exit without a result)."""


def should_isolate(isolate: bool | None) -> bool:
    """``isolate`` resolved: None means yes, unless this process already is a child (an
    isolated one, or a benchmark / Dask worker: one isolation is enough)."""
    if isolate is not None:
        return bool(isolate)
    import multiprocessing as mp

    return not in_child() and mp.parent_process() is None


def _start_method() -> str:
    from sumo_pf.sumo import session

    if sys.platform.startswith("linux") and session.active() is None:
        return "fork"
    return "spawn"


def run_isolated(fn: Callable[..., T], *args: Any,
                 diagnose: Callable[[], str | None] | None = None, **kwargs: Any) -> T:
    """``fn(*args, **kwargs)`` in a child process; its result, or its exception re-raised.

    A child killed by a signal (or ending without a result) raises :class:`SumoCrash`
    naming SUMO's last time and the signal, plus ``diagnose()`` (a hint checked against
    the input, or None when nothing explains the crash)."""
    import multiprocessing as mp

    method = _start_method()
    if method == "fork":
        # loaded once here and inherited, not once per child (0.3 s each); loading it starts
        # no SUMO (it sets SUMO_HOME, as an in-process run always did)
        import libsumo  # noqa: F401
    ctx = mp.get_context(method)
    scratch = Path(tempfile.mkdtemp(prefix=SCRATCH_PREFIX))
    clock = ctx.RawValue("d", float("nan"))
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(send, clock, str(scratch), fn, args, kwargs),
                       daemon=True, name="sumo-pf-sumo")
    try:
        proc.start()
        send.close()
        try:
            data = recv.recv_bytes()
        except EOFError:
            data = None
        if data is None:
            proc.join()
            raise _crash(proc.exitcode, clock.value, _read(scratch / _STDERR), diagnose)
        # with a result the child only exits: not waited for (saves ~6 ms a call here);
        # multiprocessing reaps it at the next start or at exit
        captured = _read(scratch / _STDERR)
        status, value, tb_text = pickle.loads(data)
        if status == "ok":
            if captured:
                sys.stderr.write(captured)
            return value
        if tb_text and not isinstance(value, InputError):
            value.add_note(f"in the SUMO child process:\n{tb_text}")
        raise value
    except BaseException:
        if proc.is_alive():  # e.g. Ctrl-C in the parent: never leave the child running
            proc.kill()
            proc.join()
        raise
    finally:
        recv.close()
        shutil.rmtree(scratch, ignore_errors=True)


def _crash(exitcode: int | None, t: float, captured: str,
           diagnose: Callable[[], str | None] | None) -> SumoCrash:
    when = f"at t={t:g} s (SUMO time)" if t == t else "while starting"
    if exitcode is not None and exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = "unknown signal"
        what = f"SUMO crashed {when} (signal {-exitcode}, {name})"
    else:
        what = f"SUMO ended the process {when} (exit status {exitcode}) without a result"
    sumo_said, file = condense(captured)
    parts = [what]
    if sumo_said:
        parts.append(f"SUMO said: {sumo_said}")
    hint = diagnose() if diagnose is not None else None
    if hint:
        parts.append(hint)
    parts.append("nothing was written")
    return SumoCrash("; ".join(parts), file=file)


def _read(path: Path) -> str:
    try:
        return path.read_text(errors="replace")
    except OSError:
        return ""


def _child(send: Any, clock: Any, scratch: str, fn: Callable[..., Any], args: tuple,
           kwargs: dict) -> None:
    """The child's side: isolate temp files and fd 2, run ``fn``, send the outcome."""
    _die_with_parent()
    _clock.CLOCK = clock
    tempfile.tempdir = scratch
    sys.stderr.flush()
    terminal = os.dup(2)
    fd = os.open(os.path.join(scratch, _STDERR), os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    os.dup2(fd, 2)
    os.close(fd)
    faulthandler.enable(file=2)  # a crash's Python stack goes to the capture, not the user
    sys.stderr = open(terminal, "w", buffering=1, encoding=getattr(sys.stderr, "encoding", None)
                      or "utf-8", errors="backslashreplace")
    try:
        payload = ("ok", fn(*args, **kwargs), "")
    except BaseException as exc:  # everything goes back to the parent, nothing is printed
        payload = ("err", exc, traceback.format_exc())
    try:
        data = pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as exc:  # an unpicklable result or exception (e.g. a SWIG object)
        err = RuntimeError(f"{type(payload[1]).__name__}: {payload[1]} (could not be passed "
                           f"back from the SUMO child process: {exc})")
        data = pickle.dumps(("err", err, payload[2]), protocol=pickle.HIGHEST_PROTOCOL)
    send.send_bytes(data)
    send.close()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)  # nothing of the parent's (atexit, finalizers) runs twice


def _die_with_parent() -> None:
    """Linux: the child gets SIGKILL when the parent dies, so it never runs orphaned."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
