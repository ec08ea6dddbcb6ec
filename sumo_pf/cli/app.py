"""The ``sumo-pf`` command: a thin layer over the Python API.

Each sub-command lives in ``sumo_pf/cli/<name>.py`` with two functions,
``add_arguments(parser)`` and ``main(args) -> int``; a command module imports numpy and
the rest inside ``main``, so building the parser (``sumo-pf --help``) stays fast. Bad input raises
:class:`sumo_pf.errors.InputError`; this module turns it into one line on stderr and exit
code 2, never a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

from sumo_pf.errors import InputError

#: sub-command -> (module in sumo_pf.cli, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "convert": ("convert", "turn NGSIM / highD / CommonRoad / car-following files into a SUMO scenario"),
    "replay": ("replay", "replay a converted scenario in libsumo and report the replay error"),
    "estimate": ("estimate", "estimate each driver's IDM parameters online with a particle filter"),
    "fit": ("fit", "offline least-squares IDM fit on car-following pairs (per driver and population)"),
    "export-vtypes": ("export_vtypes", "write estimated drivers as SUMO <vType> definitions"),
    "run": ("run", "closed-loop prediction of target vehicles in libsumo with a driver model"),
    "bench": ("bench", "the paper's benchmark: all models on many scenarios, tables and figures"),
}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse exits 2 already; keep it one line
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")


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


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``sumo-pf`` with ``argv`` (default: the process's arguments); the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = argv  # what was typed, for the records (bench writes it into its report)
    if not getattr(args, "_main", None):
        parser.print_help()
        return 2
    try:
        return int(args._main(args) or 0)
    except InputError as exc:
        print(f"sumo-pf {args.command}: error: {exc.one_line()}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"sumo-pf {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: say so in one line unless --debug
        if args.debug:
            raise
        print(f"sumo-pf {args.command}: internal error: {type(exc).__name__}: {exc} "
              "(re-run with --debug for the traceback and please report it)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
