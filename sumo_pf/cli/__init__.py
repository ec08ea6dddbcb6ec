"""The ``sumo-pf`` command: argument parsing and printing over the Python API.

One module per sub-command (``add_arguments(parser)`` and ``main(args) -> int``); each
imports what it needs inside ``main`` so that ``sumo-pf --help`` stays fast.
"""
from __future__ import annotations

import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    """The console script's entry point: :func:`sumo_pf.cli.app.main`, imported here so that
    an interrupt (Ctrl-C) during the import is one line and exit status 130, as it is once
    the command runs, not a traceback."""
    try:
        from sumo_pf.cli.app import main as run
    except KeyboardInterrupt:
        print("sumo-pf: interrupted", file=sys.stderr)
        return 130
    return run(argv)


__all__ = ["main"]
