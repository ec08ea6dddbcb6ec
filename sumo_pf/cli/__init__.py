"""The ``sumo-pf`` command: argument parsing and printing over the Python API.

One module per sub-command (``add_arguments(parser)`` and ``main(args) -> int``); each
imports what it needs inside ``main`` so that ``sumo-pf --help`` stays fast.
"""
from sumo_pf.cli.app import main

__all__ = ["main"]
