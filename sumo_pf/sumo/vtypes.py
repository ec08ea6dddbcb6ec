"""SUMO IDM ``<vType>`` definitions: the one writer (:func:`vtype_element`), and estimated
drivers -> an additional file of them (``sumo-pf export-vtypes``).

Why XML and not TraCI: ``vehicle.setAccel``/``setDecel`` at run time change IDM's prefactor
but NOT its ``2 sqrt(a b)`` term (sumo-facts.md, TRAP), so a per-driver IDM must be a vType
loaded from XML (``-a drivers.add.xml``) or ``vehicle.setType`` to such a type.

Input: the drivers table of ``sumo-pf estimate`` / ``sumo-pf fit --per-driver``: columns
``vehicle_id, n_obs, ess, log_evidence, estimable`` and, per parameter P of
``v_des, sigma, tau, d_min, a_max, b_pref``, ``P_mean, P_std, P_q05, P_q95``. A parameter
whose columns are absent takes the default in :data:`DEFAULTS` (IDMParams' defaults =
the ``default`` preset; sigma 0). Non-estimable drivers are skipped and reported.
Every value of an estimable row is checked before anything is written (one line naming
file, row and column): parameters finite and > 0 (sigma >= 0), v_des at most the Tracks
schema's top speed, ``length``/``width`` (when the columns exist) within the schema's
bounds; step length, default length and width within the ranges of ``sumo_pf.cli.args``.
Every vType is written with the attributes under which SUMO's IDM equals
``sumo_pf.models.idm``; ``sigma`` (SUMO's IDM has no noise term) and the posterior spread
go into ``<param>`` children. The ``<vTypeDistribution>`` weights members equally by default
(``weights="n_obs"``: proportional to the observations behind each estimate).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np
import pandas as pd
from lxml import etree

from sumo_pf.atomic import atomic_file
from sumo_pf.data.schema import BOUNDS, DT_RANGE
from sumo_pf.errors import InputError
from sumo_pf.models.idm import EMERGENCY_DECEL, IDMParams

ESTIMATED = ("v_des", "sigma", "tau", "d_min", "a_max", "b_pref")
STATS = ("mean", "std", "q05", "q95")
REQUIRED = ("vehicle_id", "n_obs", "ess", "log_evidence", "estimable")
_D = IDMParams()
DEFAULTS: dict[str, float] = {"v_des": _D.v_des, "sigma": 0.0, "tau": _D.tau,
                              "d_min": _D.d_min, "a_max": _D.a_max, "b_pref": _D.b_pref}
#: SUMO attribute of each IDM parameter
SUMO_ATTR = {"a_max": "accel", "b_pref": "decel", "tau": "tau", "d_min": "minGap"}
#: physical top speed written as maxSpeed: above any desired speed, so that SUMO accepts a
#: departSpeed up to it and the desired speed alone (desiredMaxSpeed) governs the IDM.
MAX_SPEED = 70.0
#: a desired speed above the Tracks schema's top speed is no driver (and would raise maxSpeed)
V_DES_MAX = BOUNDS["v"].hi


@dataclass(frozen=True)
class Export:
    """What was written: the vType ids and the drivers left out (with why)."""

    type_ids: tuple[str, ...]
    skipped: tuple[tuple[str, str], ...]


def _num(x: float) -> str:
    """Shortest exact text of a float: the round trip must be bit-exact."""
    return repr(float(x))


def _bool(value, file, row, column) -> bool:
    s = str(value).strip().lower()
    if s in ("true", "1", "1.0", "yes"):
        return True
    if s in ("false", "0", "0.0", "no"):
        return False
    raise InputError(f"{value!r} is not a boolean", file=file, row=row, column=column)


def read_drivers(path: str | Path) -> pd.DataFrame:
    """Read and check a drivers table; returns it with every expected column present."""
    path = Path(path)
    if not path.exists():
        raise InputError("no such file", file=path)
    try:
        df = pd.read_csv(path)
    except Exception as exc:  # pandas' many parse errors -> one line
        raise InputError(f"cannot read as CSV: {exc}", file=path) from None
    missing = [c for c in REQUIRED if c not in df.columns]
    if missing:
        raise InputError(f"missing column(s) {', '.join(missing)}", file=path)
    if len(df) == 0:
        raise InputError("the drivers table has no rows", file=path)
    for p in ESTIMATED:
        present = [f"{p}_{s}" for s in STATS if f"{p}_{s}" in df.columns]
        if present and f"{p}_mean" not in df.columns:
            raise InputError(f"has {present[0]} but no {p}_mean", file=path)
    dup = df["vehicle_id"].astype(str).duplicated().to_numpy()
    if dup.any():
        i = int(np.flatnonzero(dup)[0])
        raise InputError(f"duplicated vehicle_id {df['vehicle_id'].iloc[i]!r}", file=path,
                         row=i + 2, column="vehicle_id")
    return df


def _check_value(x, file, row, column, positive: bool = True,
                 bounds: tuple[float, float] | None = None, unit: str = "") -> float:
    """One cell of the table as a finite float, > 0 (``positive``) or >= 0, and with
    ``bounds`` within ``lo <= v <= hi``; else a one-line error naming file, row and column."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise InputError(f"{x!r} is not a number", file=file, row=row, column=column) from None
    if not np.isfinite(v):
        raise InputError(f"{x!r} is not a finite number", file=file, row=row, column=column)
    if positive and v <= 0:
        raise InputError(f"{v!r} must be positive", file=file, row=row, column=column)
    if not positive and v < 0:
        raise InputError(f"{v!r} must not be negative", file=file, row=row, column=column)
    if bounds is not None and not bounds[0] <= v <= bounds[1]:
        raise InputError(f"{v!r} is outside the plausible {bounds[0]:g}..{bounds[1]:g}{' ' + unit if unit else ''}",
                         file=file, row=row, column=column)
    return v


def driver_params(row: pd.Series, file: str | Path, line: int) -> dict[str, float]:
    """The point estimate of every parameter of one row: ``P_mean`` (estimated), else
    ``P_fixed`` (the value the filter held it at), else the default."""
    out = {}
    for p in ESTIMATED:
        col = next((c for c in (f"{p}_mean", f"{p}_fixed") if c in row.index), None)
        out[p] = (_check_value(row[col], file, line, col, positive=(p != "sigma"),
                               bounds=(0.0, V_DES_MAX) if p == "v_des" else None, unit="m/s")
                  if col is not None else DEFAULTS[p])
    return out


def vtype_element(parent: etree._Element, type_id: str, params: Mapping[str, float],
                  step_length: float, length: float, width: float,
                  vclass: str | None = None, gui_shape: str | None = None,
                  extra: Mapping[str, str] | None = None) -> etree._Element:
    """One IDM ``<vType>`` under ``parent`` from a params dict (keys of :data:`ESTIMATED`,
    optional ``delta``), with the attributes under which SUMO's IDM equals
    ``sumo_pf.models.idm`` (speedFactor 1, speedDev 0, actionStepLength = stepping = step,
    emergencyDecel as ``idm.clamp_accel`` assumes). The one vType writer: export-vtypes,
    the scenario's vtypes file and the closed loop's other vehicles all build their types
    here; ``extra`` attributes (already text) come last."""
    p = params
    attrs = {"id": type_id, "carFollowModel": "IDM"}
    if vclass is not None:
        attrs["vClass"] = vclass
    if gui_shape is not None:
        attrs["guiShape"] = gui_shape
    attrs.update({"accel": _num(p["a_max"]),
                  "decel": _num(p["b_pref"]), "tau": _num(p["tau"]), "minGap": _num(p["d_min"]),
                  "delta": _num(p.get("delta", 4.0)), "stepping": _num(step_length),
                  "desiredMaxSpeed": _num(p["v_des"]), "maxSpeed": _num(max(MAX_SPEED, p["v_des"])),
                  "speedFactor": "1", "speedDev": "0", "actionStepLength": _num(step_length),
                  "length": _num(length), "width": _num(width),
                  "emergencyDecel": _num(max(EMERGENCY_DECEL, p["b_pref"]))})
    attrs.update(extra or {})
    return etree.SubElement(parent, "vType", attrs)


def additional_xml(root: etree._Element) -> str:
    """An additional file's text as SUMO reads it (no declaration, one element a line)."""
    return etree.tostring(root, pretty_print=True, encoding="unicode")


def vtypes_tree(df: pd.DataFrame, file: str | Path, step_length: float = 0.1,
                length: float = 4.5, width: float = 1.8, weights: str = "equal",
                prefix: str = "driver_", distribution_id: str = "drivers",
                source: str = "") -> tuple[etree._ElementTree, Export]:
    """Build the additional-file tree (see the module doc)."""
    if weights not in ("equal", "n_obs"):
        raise InputError(f"unknown weights {weights!r} (equal or n_obs)")
    for name, v, (lo, hi), unit in (("--step-length", step_length, DT_RANGE, "s"),
                                    ("--length", length, (BOUNDS["length"].lo, BOUNDS["length"].hi), "m"),
                                    ("--width", width, (BOUNDS["width"].lo, BOUNDS["width"].hi), "m")):
        if not (np.isfinite(v) and lo <= v <= hi):  # the ranges of sumo_pf.cli.args (same source)
            raise InputError(f"{name} must be from {lo:g} to {hi:g} {unit}, got {v!r}")
    root = etree.Element("additional")
    text = (f" IDM drivers from {Path(str(file)).name}{': ' + source if source else ''}. Written "
            f"by sumo-pf export-vtypes: one vType per estimable driver (point estimate = "
            f"posterior mean or least-squares fit); distribution weights: {weights}. Load with "
            f"-a; run with step-length {step_length!r}, step-method.ballistic true, "
            f"lanechange.overtake-right true. ")
    root.append(etree.Comment(text.replace("--", "- -")))  # XML comments cannot hold '--'
    ids, skipped, probs = [], [], []
    for i, (_, row) in enumerate(df.iterrows()):
        line = i + 2  # header is line 1
        vid = str(row["vehicle_id"])
        if not _bool(row["estimable"], file, line, "estimable"):
            skipped.append((vid, "not estimable"))
            continue
        p = driver_params(row, file, line)
        n_obs = _check_value(row["n_obs"], file, line, "n_obs")
        # the vehicle's own recorded size when the table has it (sumo-pf estimate writes it)
        # (a column present must hold a size within the Tracks schema's bounds in every row:
        # an empty or NaN cell is refused, never replaced by --length/--width)
        v_len = (_check_value(row["length"], file, line, "length", unit="m",
                              bounds=(BOUNDS["length"].lo, BOUNDS["length"].hi))
                 if "length" in row.index else length)
        v_wid = (_check_value(row["width"], file, line, "width", unit="m",
                              bounds=(BOUNDS["width"].lo, BOUNDS["width"].hi))
                 if "width" in row.index else width)
        tid = f"{prefix}{vid}"
        vt = vtype_element(root, tid, p, step_length, v_len, v_wid)
        etree.SubElement(vt, "param", key="sigma_idm", value=_num(p["sigma"]))
        for k in ("n_obs", "ess", "log_evidence"):
            etree.SubElement(vt, "param", key=k, value=str(row[k]))
        for par in ESTIMATED:
            for st in STATS[1:]:
                col = f"{par}_{st}"
                if col in row.index and pd.notna(row[col]):
                    etree.SubElement(vt, "param", key=col, value=_num(row[col]))
        ids.append(tid)
        probs.append(1.0 if weights == "equal" else n_obs)
    if not ids:
        raise InputError("no estimable driver in the table; nothing to export", file=file)
    dist = etree.SubElement(root, "vTypeDistribution", id=distribution_id)
    total = float(sum(probs))
    for tid, pr in zip(ids, probs):
        etree.SubElement(dist, "vType", refId=tid, probability=_num(pr / total))
    return etree.ElementTree(root), Export(tuple(ids), tuple(skipped))


def export_vtypes(drivers_csv: str | Path, out: str | Path, **kw) -> Export:
    """Read ``drivers_csv``, write ``out`` atomically (all checks happen before writing)."""
    df = read_drivers(drivers_csv)
    tree, info = vtypes_tree(df, drivers_csv, **kw)
    with atomic_file(out) as tmp:
        tree.write(str(tmp), pretty_print=True, xml_declaration=True, encoding="UTF-8")
    return info
