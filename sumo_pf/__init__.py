"""sumo-pf: learn individual drivers from real trajectories and replay them in SUMO.

The data flows one way: read -> Tracks -> Scenario (network, routes) -> estimate ->
simulate -> metrics -> report. The names below are the Python API; the ``sumo-pf``
command is a thin layer over them.
"""
from __future__ import annotations

from sumo_pf.errors import InputError
from sumo_pf.models.idm import PRESETS, IDMParams
from sumo_pf.data.tracks import Lane, Road, Tracks, TracksMeta

__version__ = "0.1.0"

__all__ = ["InputError", "IDMParams", "PRESETS", "Lane", "Road", "Tracks", "TracksMeta",
           "read", "Scenario", "__version__"]


def __getattr__(name: str):
    # Lazy so that `import sumo_pf` stays cheap and does not load libsumo.
    if name == "read":
        from sumo_pf.data.readers import read
        return read
    if name == "Scenario":
        from sumo_pf.scenario.folder import Scenario
        return Scenario
    raise AttributeError(name)
