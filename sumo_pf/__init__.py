"""sumo-pf: learn individual drivers from real trajectories and replay them in SUMO.

The data flows one way: read -> Tracks -> Scenario (network, routes) -> estimate ->
predict -> metrics -> report. The names below are the Python API; the ``sumo-pf``
command is a thin layer over them.

Every name is imported on first use (module ``__getattr__``): ``import sumo_pf`` and
``sumo-pf --help`` stay cheap and load neither numpy, pandas, numba nor libsumo.
"""
from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # typing.Any only for the checker: the console script imports this first
    from typing import Any

from sumo_pf._version import __version__

#: public name -> the module that defines it
_API: dict[str, str] = {
    "read": "sumo_pf.data.readers",
    "Tracks": "sumo_pf.data.tracks",
    "TracksMeta": "sumo_pf.data.tracks",
    "Lane": "sumo_pf.data.tracks",
    "Road": "sumo_pf.data.tracks",
    "Scenario": "sumo_pf.scenario.folder",
    "estimate": "sumo_pf.estimation.pf.estimate",
    "OnlineEstimator": "sumo_pf.estimation.online",
    "LiveEstimator": "sumo_pf.evaluation.live",
    "default_config": "sumo_pf.estimation.config",
    "FilterConfig": "sumo_pf.estimation.config",
    "predict": "sumo_pf.evaluation.prediction",
    "InputError": "sumo_pf.errors",
    "IDMParams": "sumo_pf.models.idm",
    "PRESETS": "sumo_pf.models.idm",
}

__all__ = [*_API, "__version__"]


def __getattr__(name: str) -> Any:
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'sumo_pf' has no attribute {name!r}")
    value = getattr(import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_API])
