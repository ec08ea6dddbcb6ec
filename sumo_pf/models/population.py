"""The committed population IDM (the ``idm-fit`` model and every fallback driver).

Why here and not with the fits: reading a population file is part of using a model
(controllers, the other vehicles, exported types); writing one is the calibration's job
(:mod:`sumo_pf.estimation.calibration`).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from sumo_pf.errors import InputError
from sumo_pf.models.idm import PARAM_NAMES, IDMParams

#: the committed I-80 population fit (``sumo-pf fit`` on the I-80 development pairs,
#: 17:00-17:30, via ``tools/fit_population.py``; the file lists them under ``inputs``)
POPULATION_FILE = Path(__file__).resolve().parent / "fitted" / "population_i80.json"


def load_population(path: str | Path = POPULATION_FILE) -> IDMParams:
    """Read a population file written by ``sumo-pf fit`` into :class:`IDMParams`."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("no such population file", file=path) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"not a JSON population file: {exc}", file=path) from None
    params = data.get("params") if isinstance(data, dict) else None
    if not isinstance(params, dict):
        raise InputError("population file has no 'params' object", file=path)
    for k in PARAM_NAMES:
        v = params.get(k)
        if not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
            raise InputError(f"parameter {k} must be a positive number, got {v!r}", file=path,
                             column=k)
    return IDMParams.from_mapping(params)
