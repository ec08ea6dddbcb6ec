"""SUMO's time, shared with the parent process of an isolated run.

Why a module of its own: :class:`~sumo_pf.sumo.session.SumoSession` writes the time after
every step and :mod:`sumo_pf.sumo.isolation` (which needs the session) sets the shared
value up in the child; both import this, neither imports the other's way round.
"""
from __future__ import annotations

from typing import Any

#: the child's shared clock (a multiprocessing RawValue('d')); None in any other process
CLOCK: Any = None


def note_time(t: float) -> None:
    """Record SUMO's time for the parent (a no-op outside an isolated child)."""
    if CLOCK is not None:
        CLOCK.value = t


def in_child() -> bool:
    """True inside an isolated child (nested isolation is pointless)."""
    return CLOCK is not None
