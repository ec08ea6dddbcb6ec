"""The ``sumo-pf`` command: a thin layer over the Python API.

Each sub-command lives in ``sumo_pf/cli/<name>.py`` with two functions,
``add_arguments(parser)`` and ``main(args) -> int``; a command module imports numpy and
the rest inside ``main``, so building the parser (``sumo-pf --help``) stays fast. Bad input raises
:class:`sumo_pf.errors.InputError`; this module turns it into one line on stderr and exit
code 2, never a traceback. SIGTERM and SIGHUP raise :class:`Terminated`, so every atomic
output and temporary folder is cleaned up on the way out, as on Ctrl-C.
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import re
import signal
import sys
import threading
from typing import Iterator, Sequence

from sumo_pf.errors import InputError

#: sub-command -> (module in sumo_pf.cli, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "convert": ("convert", "turn NGSIM / highD / CommonRoad / car-following files into a SUMO scenario"),
    "replay": ("replay", "replay a converted scenario in libsumo and report the replay error"),
    "estimate": ("estimate", "estimate each driver's IDM parameters online with a particle filter"),
    "fit": ("fit", "offline least-squares IDM fit on car-following pairs (per driver and population)"),
    "export-vtypes": ("export_vtypes", "write estimated drivers as SUMO <vType> definitions"),
    "validate": ("validate", "does a calibrated SUMO study reproduce the recording? (distances, plots)"),
    "live": ("live", "estimate the drivers of a running SUMO simulation while it runs (libsumo or TraCI)"),
    "run": ("run", "closed-loop prediction of target vehicles in libsumo with a driver model"),
    "compare": ("compare", "several runs of the same targets on one figure and one table"),
    "bench": ("bench", "the paper's benchmark: all models on many scenarios, tables and figures"),
    "synth": ("synth", "a SUMO recording with known drivers in NGSIM or highD layout, plus truth.csv"),
}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse exits 2 already; keep it one line
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class Terminated(BaseException):
    """SIGTERM / SIGHUP, raised like KeyboardInterrupt so that with-blocks clean up."""


@contextlib.contextmanager
def _signals_raise() -> Iterator[None]:
    """While the body runs, SIGTERM and SIGHUP raise :class:`Terminated` (once: a second
    signal during the clean-up is ignored, so the clean-up completes)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    from sumo_pf.atomic import held_signal

    def handler(signum: int, frame: object) -> None:
        if held_signal(signum):  # outputs being committed: raised when that ends
            return
        for s in (signal.SIGTERM, signal.SIGHUP):
            signal.signal(s, signal.SIG_IGN)
        raise Terminated(signum)

    old = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def build_parser() -> argparse.ArgumentParser:
    from sumo_pf._version import __version__

    parser = _Parser(prog="sumo-pf", description="Learn individual human drivers from real "
                     "trajectory data with a particle filter and replay them in SUMO.")
    parser.add_argument("--version", action="version", version=f"sumo-pf {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show tracebacks of internal errors (default: one line)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, (module, help_text) in COMMANDS.items():
        mod = importlib.import_module(f"sumo_pf.cli.{module}")
        p = sub.add_parser(name, help=help_text, description=help_text)
        mod.add_arguments(p)
        p.set_defaults(_main=mod.main)
    return parser


_NUMPY_SCALAR = re.compile(r"np\.(?:float|int|uint|bool|str)_?\d*\(([^()]*)\)")


def plain(text: str) -> str:
    """``np.float64(1.5)`` -> ``1.5`` in a message: numpy 2's repr is noise to a user."""
    return _NUMPY_SCALAR.sub(r"\1", text)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``sumo-pf`` with ``argv`` (default: the process's arguments); the exit code."""
    raw = sys.argv[1:] if argv is None else list(argv)
    label = "sumo-pf " + next((a for a in raw if a in COMMANDS), "")
    try:
        from sumo_pf.cli.args import join_negative

        with _signals_raise():
            return _run(join_negative(raw), label.strip())
    except KeyboardInterrupt:
        print(f"{label.strip()}: interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print(f"{label.strip()}: terminated", file=sys.stderr)
        return 143


def _run(argv: list[str], label: str) -> int:
    from sumo_pf.paths import process_tempdir

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, a refused argument: already printed
        return exc.code if isinstance(exc.code, int) else 2
    args.argv = argv  # what was typed, for the records (bench writes it into its report)
    if not getattr(args, "_main", None):
        parser.print_help()
        return 2
    try:
        with process_tempdir():
            return int(args._main(args) or 0)
    except InputError as exc:
        return _fail(label, f"error: {exc.one_line()}", 2)
    except OSError as exc:  # a file the system refused: read-only, full disk, permissions
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        return _fail(label, f"error: {where}{exc.strerror or exc}", 2)
    except MemoryError:
        return _fail(label, "error: out of memory (the input asks for more than fits)", 2)
    except SystemExit as exc:  # none of sumo-pf's code exits: a plug-in did
        return _fail(label, f"error: exit({exc.code!r}) was called inside the command "
                            "(by a plug-in model?)", 2)
    except Exception as exc:  # a bug: say so in one line unless --debug
        if args.debug:
            raise
        return _fail(label, f"internal error: {type(exc).__name__}: {exc} (re-run with "
                            "--debug for the traceback and please report it)", 1)


def _fail(label: str, message: str, code: int) -> int:
    print(f"{label}: {' '.join(plain(message).split())}", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
