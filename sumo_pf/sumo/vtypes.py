"""SUMO IDM ``<vType>`` definitions: the one writer (:func:`vtype_element`), and estimated
drivers -> an additional file of them (``sumo-pf export-vtypes``).

Why XML and not TraCI: ``vehicle.setAccel``/``setDecel`` at run time change IDM's prefactor
but NOT its ``2 sqrt(a b)`` term (sumo-facts.md, TRAP), so a per-driver IDM must be a vType
loaded from XML (``-a drivers.add.xml``) or ``vehicle.setType`` to such a type.

Input: the drivers table of ``sumo-pf estimate`` / ``sumo-pf fit --per-driver``: columns
``vehicle_id, n_obs, ess, log_evidence, estimable`` and, per parameter P of
``v_des, sigma, tau, d_min, a_max, b_pref``, ``P_mean, P_std, P_q05, P_q95`` (optional
``P_identified``, ``P_fixed``). A parameter not identified or absent takes the population's
value or its own posterior mean (``unidentified``, default the posterior: see "Source"
below; sigma: 0). Non-estimable drivers are skipped and reported.
Every value of an estimable row is checked before anything is written (one line naming
file, row and column): parameters finite and > 0 (sigma >= 0), v_des at most the Tracks
schema's top speed, ``length``/``width`` (when the columns exist) within the schema's
bounds; step length, default length and width within the ranges of ``sumo_pf.cli.args``.
Every vType is written with the attributes under which SUMO's IDM equals
``sumo_pf.models.idm``; ``sigma`` (SUMO's IDM has no noise term: :class:`IDMNoise` is the
hook that adds it), the posterior spread and the study settings go into ``<param>``
children (docs/sumo-types.md lists them). The ``<vTypeDistribution>`` weights members equally by default
(``weights="n_obs"``: proportional to the observations behind each estimate).

Desired speed (``speed``): ``relative`` (default) writes ``speedFactor = v_des / L`` with L
the recorded road's speed limit, so that on a road with another limit L' a driver aims at
``L' v_des / L`` and the drivers keep their spread (SUMO caps a vehicle at
``min(maxSpeed, laneSpeed x speedFactor, desiredMaxSpeed x speedFactor)``); ``absolute``
writes ``desiredMaxSpeed = v_des`` and speedFactor 1 (exact on the recorded road, capped by
any lower limit). ``speedDev`` is always 0: the spread between drivers is the distribution
of types; a random per-vehicle factor would add a second, unestimated spread.

Step length: the types are exact (SUMO's IDM = ``sumo_pf.models.idm`` to round-off) at the
step the drivers were estimated at (``data_step``). Written for another ``step_length``
they act every ``step_length`` (actionStepLength) and SUMO's IDM sub-steps at
``stepping = data_step``; that is a different model, reported as a
:class:`StepLengthWarning`; a step above a driver's tau is refused.

Source of each value (``<param key="ATTR.source">``): ``estimate`` (identified; its 90 %
interval in ``ATTR.q05``/``ATTR.q95``), ``fixed`` (the value the filter held it at),
``population`` (not identified or not in the table: the committed ``idm-fit`` population,
:mod:`sumo_pf.models.population`), ``posterior`` (not identified, with
``unidentified="posterior"``: the driver's own posterior mean, the value its identified
parameters were estimated jointly with; a population v_des of 45 m/s beside a tau
estimated with v_des ~15 m/s makes a driver who keeps its recorded gaps close them) or
``default`` (no population value: sigma 0) or ``equilibrium`` (tau, d_min: refitted to
the recorded steady-state gaps, see "Time gap" above). ``unidentified="recorded-max"``: as
``posterior``, except an unidentified v_des, which takes the driver's fastest recorded
speed + :data:`RECORDED_MARGIN` (source ``recorded-max``; needs ``recorded_max``): a short
view seldom shows a driver's desired speed, and the posterior mean of a v_des the data did
not inform is the prior's, above what the driver was seen to drive.

Time gap against the recorded gaps (``equilibrium``, with ``steady``: each driver's rows of
steady car following in the scenario, :func:`steady_rows`). The recommended filter holds
a_max at 1 and b_pref at 1.5 m/s^2, and its tau absorbs what those miss: on the
development pairs the exported drivers kept time headways ~14 % shorter than the
recorded ones (tools/validate_dev.txt). ``tau`` (the default, :data:`EQUILIBRIUM_DEFAULT`;
without ``steady`` the filter's values are kept) refits tau so that the type's IDM
equilibrium gap ``(d_min + v tau) / sqrt(1 - (v / v_des)^4)`` matches the driver's own
steady-state gaps (least squares over those rows, d_min and v_des as exported);
``tau-dmin`` refits both (d_min >= D_MIN_RANGE[0]); ``filter`` keeps the filter's values.
The equilibrium gap depends on no other parameter, so this is the one place the recorded
gaps pin tau regardless of a_max and b_pref. A driver with fewer than
:data:`STEADY_MIN_ROWS` steady rows keeps the filter's value. Source ``equilibrium``, with
``tau.filter`` (the filter's value) and ``tau.steady_rows``.

Desired speed against the recorded speeds (``recorded_max``: vehicle id -> the fastest
speed it was recorded driving over the whole scenario, ``export-vtypes --scenario``). An
IDM driver never drives faster than its v_des, and SUMO brakes a vehicle departing above
its desired speed at once (on I-80 that started collisions and a queue). So, per driver
(:func:`checked_desired_speed`): an estimated v_des whose 90 % interval lies wholly below
the recorded maximum (``q95 x (1 + RECORDED_MARGIN) < v_max``: fitted where something the
data did not show held the driver back: a jam whose leader is outside the recording) or
that the recorded speeds cannot inform (the IDM's free-road term ``(v_max / q05)^4`` below
``NEVER_FREE_TERM`` at every recorded speed) takes the population's value
(source ``population``); any value then still below ``v_max x (1 + RECORDED_MARGIN)`` is
raised to it (source ``recorded-max``). Each change says why in ``ATTR.reason`` and keeps
the filter's value in ``ATTR.estimate``; ``sumo_pf.recorded_max_speed`` is v_max.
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
from sumo_pf.models.population import load_population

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
SPEED_MODES = ("relative", "absolute")
#: what a parameter the filter did not identify takes: the population's value, or the
#: driver's own posterior mean (the value its identified parameters are conditional on)
UNIDENTIFIED = ("population", "posterior", "recorded-max")
#: chosen by tools/validate_dev.py on synthetic development scenes (tools/validate_dev.txt):
#: the per-driver study's mean goal ratio (ours / SUMO default, speed and headway, KS and
#: Wasserstein) 0.26 with the posterior, 0.62 with the population (45 m/s v_des)
UNIDENTIFIED_DEFAULT = "posterior"
#: a road speed limit a study may have, m/s (3.6 km/h .. MAX_SPEED)
SPEED_LIMIT_RANGE = (1.0, MAX_SPEED)
#: the default id of the ``<vTypeDistribution>`` (``--distribution-id``)
DISTRIBUTION_ID = "drivers"
#: the default step the drivers were estimated at when no scenario says it (NGSIM's 0.1 s)
DATA_STEP = 0.1
#: keys of the study settings every exported vType carries as ``<param>`` (machine-readable)
#: relative margin above a driver's recorded maximum speed that its desired speed keeps
#: (an IDM driver at v_des still accelerates a little; recorded speeds are noisy)
RECORDED_MARGIN = 0.02
#: the IDM's free-road term (v/v_des)^delta at the fastest recorded speed and the interval's
#: lower bound under which the recorded speeds say little about v_des (estimate's ~10 % rule)
NEVER_FREE_TERM = 0.1
#: how tau (and d_min) are set (``equilibrium``; see the module doc)
EQUILIBRIUM_MODES = ("filter", "tau", "tau-dmin")
#: chosen by ``tools/validate_dev.py --devsynth`` on the development scenes devsynth
#: (tools/validate_devsynth.txt): the per-driver study's mean goal ratio (ours / SUMO
#: default, speed and headway, KS and Wasserstein; short windows and whole scenes) 0.364
#: with "tau" against 0.419 with the filter's tau; on the development I-80 pairs "tau"
#: halves the follower's headway distance behind its recorded leader (tools/validate_dev.txt)
EQUILIBRIUM_DEFAULT = "tau"
#: steady car following: a leader, |v - v_leader| and |a| below these (m/s, m/s^2), the
#: follower above MIN_STEADY_SPEED and its free-road term (v / v_des)^4 below STEADY_FREE
STEADY_DV, STEADY_A, MIN_STEADY_SPEED, STEADY_FREE = 1.0, 0.5, 1.0, 0.5
#: steady rows (2 s at 10 Hz) below which a driver keeps the filter's tau
STEADY_MIN_ROWS = 20
#: the refit's bounds, s and m (a tau below the study's step is refused later anyway)
TAU_RANGE, D_MIN_RANGE = (0.3, 3.0), (0.5, 8.0)
SETTING_KEYS = ("sumo_pf.step_length", "sumo_pf.exact_step_length", "sumo_pf.step_method",
                "sumo_pf.lanechange.overtake_right", "sumo_pf.speed", "sumo_pf.speed_limit")


class StepLengthWarning(UserWarning):
    """The types were written for a step other than the one the drivers were estimated at."""


@dataclass(frozen=True)
class Export:
    """What was written: the vType ids and the drivers left out (with why)."""

    type_ids: tuple[str, ...]
    skipped: tuple[tuple[str, str], ...]
    warnings: tuple[str, ...] = ()
    #: (vehicle id, new source, reason kind) of every desired speed changed by the check
    #: against the recorded speeds (kinds: jam, never-free, below-recorded-max)
    v_des_changes: tuple[tuple[str, str, str], ...] = ()
    #: whether that check ran (it needs the scenario's recorded speeds)
    v_des_checked: bool = False
    #: exported drivers the recorded speeds do not have (their v_des is not checked)
    v_des_unchecked: tuple[str, ...] = ()
    #: drivers whose tau was refitted to their steady-state gaps, and those that kept the
    #: filter's (too few steady rows); both 0 without ``steady``
    equilibrium_refits: int = 0
    equilibrium_kept: int = 0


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


def population_values(path: str | Path | None = None) -> dict[str, float]:
    """The value an unidentified parameter takes: the committed ``idm-fit`` population
    (``path``: another population file), and :data:`DEFAULTS` for what it has not (sigma)."""
    pop = load_population() if path is None else load_population(path)
    return {p: float(getattr(pop, p)) if p != "sigma" else DEFAULTS[p] for p in ESTIMATED}


def driver_values(row: pd.Series, file: str | Path, line: int,
                  population: Mapping[str, float],
                  unidentified: str = "population") -> dict[str, tuple[float, str]]:
    """(value, source) of every parameter of one row (sources: see the module doc):
    ``P_mean`` when identified (no ``P_identified`` column: a least-squares fit, identified),
    ``P_fixed`` when the filter held it, else (not identified) the population's value, or
    with ``unidentified="posterior"`` the row's own ``P_mean`` (source ``posterior``)."""
    out: dict[str, tuple[float, str]] = {}
    for p in ESTIMATED:
        pos = p != "sigma"
        bounds = (0.0, V_DES_MAX) if p == "v_des" else None
        if f"{p}_mean" in row.index:
            v = _check_value(row[f"{p}_mean"], file, line, f"{p}_mean", positive=pos,
                             bounds=bounds, unit="m/s")
            ident = (_bool(row[f"{p}_identified"], file, line, f"{p}_identified")
                     if f"{p}_identified" in row.index else True)
            if ident:
                out[p] = (v, "estimate")
                continue
            if unidentified == "posterior":
                out[p] = (v, "posterior")
                continue
        elif f"{p}_fixed" in row.index:
            out[p] = (_check_value(row[f"{p}_fixed"], file, line, f"{p}_fixed", positive=pos,
                                   bounds=bounds, unit="m/s"), "fixed")
            continue
        out[p] = (float(population[p]), "population" if p != "sigma" else "default")
    return out


def checked_desired_speed(value: float, source: str, q05: float | None, q95: float | None,
                          v_max: float, population: float) -> tuple[float, str, str, str]:
    """(v_des, source, reason kind, reason text) of a driver given its fastest recorded speed
    ``v_max`` (see the module doc); kind "" when ``value`` stands."""
    floor = v_max * (1.0 + RECORDED_MARGIN)
    kind = text = ""
    if source == "estimate" and q95 is not None and q95 * (1.0 + RECORDED_MARGIN) < v_max:
        kind, text = "jam", (f"90 % interval {q05:.3g}..{q95:.3g} m/s wholly below the recorded "
                             f"maximum {v_max:.3g} m/s: estimated where the driver was held back")
    elif (source == "estimate" and q05 is not None and q05 > 0
          and (v_max / q05) ** 4 < NEVER_FREE_TERM):
        kind, text = "never-free", (f"recorded maximum {v_max:.3g} m/s far below the interval's "
                                    f"lower bound {q05:.3g} m/s (free-road term "
                                    f"{(v_max / q05) ** 4:.2g} < {NEVER_FREE_TERM:g})")
    if kind:
        value, source = float(population), "population"
        text += f"; the population's {value:.4g} m/s"
    if value < floor:
        kind = kind or "below-recorded-max"
        text = (text + "; " if text else f"{source} {value:.4g} m/s ") + \
            (f"raised to the recorded maximum {v_max:.4g} m/s + {RECORDED_MARGIN:.0%}")
        value, source = floor, "recorded-max"
    return value, source, kind, text


def steady_rows(df: pd.DataFrame) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Vehicle id (text) -> (speeds, bumper-to-bumper gaps) of its rows of steady car
    following (:data:`STEADY_DV`, :data:`STEADY_A`, :data:`MIN_STEADY_SPEED`) in a Tracks
    table; the free-road cut needs v_des and is :func:`equilibrium_fit`'s."""
    from sumo_pf.data.schema import NO_LEADER
    from sumo_pf.data.tracks import gaps

    lead = df["leader_id"].to_numpy()
    gap = gaps(df)
    key = pd.MultiIndex.from_arrays([df["vehicle_id"].to_numpy(), df["frame"].to_numpy()])
    v_of = pd.Series(df["v"].to_numpy(float), index=key)
    v_lead = v_of.reindex(pd.MultiIndex.from_arrays([lead, df["frame"].to_numpy()])).to_numpy()
    v, a = df["v"].to_numpy(float), df["a"].to_numpy(float)
    with np.errstate(invalid="ignore"):
        ok = ((lead != NO_LEADER) & np.isfinite(gap) & (gap > 0) & np.isfinite(v_lead)
              & (np.abs(v - v_lead) < STEADY_DV) & (np.abs(a) < STEADY_A) & (v > MIN_STEADY_SPEED))
    d = pd.DataFrame({"vid": df["vehicle_id"].to_numpy()[ok], "v": v[ok], "gap": gap[ok]})
    return {str(k): (g["v"].to_numpy(), g["gap"].to_numpy()) for k, g in d.groupby("vid", sort=True)}


def equilibrium_fit(v: np.ndarray, gap: np.ndarray, v_des: float, d_min: float,
                    mode: str) -> tuple[float, float, int] | None:
    """(tau, d_min, rows used) whose IDM equilibrium gap fits the steady rows ``(v, gap)``
    in least squares (``mode`` "tau": d_min kept; "tau-dmin": both), or None with fewer
    than :data:`STEADY_MIN_ROWS` rows below the free-road cut. Why linear: at equilibrium
    ``gap sqrt(1 - (v / v_des)^4) = d_min + tau v``."""
    free = (np.asarray(v, float) / v_des) ** 4
    m = free < STEADY_FREE
    n = int(m.sum())
    if n < STEADY_MIN_ROWS:
        return None
    x, y = np.asarray(v, float)[m], np.asarray(gap, float)[m] * np.sqrt(1.0 - free[m])
    if mode == "tau-dmin":
        xc = x - x.mean()
        sxx = float(np.sum(xc * xc))
        tau = float(np.sum(xc * (y - y.mean())) / sxx) if sxx > 0 else np.nan
        d0 = float(y.mean() - tau * x.mean()) if np.isfinite(tau) else d_min
        if not (np.isfinite(tau) and D_MIN_RANGE[0] <= d0 <= D_MIN_RANGE[1]):
            d0 = float(np.clip(d0 if np.isfinite(d0) else d_min, *D_MIN_RANGE))
            tau = float(np.sum((y - d0) * x) / np.sum(x * x))
        d_min = d0
    else:
        tau = float(np.sum((y - d_min) * x) / np.sum(x * x))
    return float(np.clip(tau, *TAU_RANGE)), float(d_min), n


def driver_params(row: pd.Series, file: str | Path, line: int,
                  population: Mapping[str, float] | None = None) -> dict[str, float]:
    """The value of every parameter of one row (:func:`driver_values` without the sources)."""
    pop = population_values() if population is None else population
    return {p: v for p, (v, _) in driver_values(row, file, line, pop).items()}


def vtype_element(parent: etree._Element, type_id: str, params: Mapping[str, float],
                  step_length: float, length: float, width: float,
                  vclass: str | None = None, gui_shape: str | None = None,
                  extra: Mapping[str, str] | None = None, speed_factor: float | None = None,
                  stepping: float | None = None) -> etree._Element:
    """One IDM ``<vType>`` under ``parent`` from a params dict (keys of :data:`ESTIMATED`,
    optional ``delta``), with the attributes under which SUMO's IDM equals
    ``sumo_pf.models.idm`` (speedFactor 1, speedDev 0, actionStepLength = stepping = step,
    emergencyDecel as ``idm.clamp_accel`` assumes). The one vType writer: export-vtypes,
    the scenario's vtypes file and the closed loop's other vehicles all build their types
    here; ``extra`` attributes (already text) come last.

    ``speed_factor`` (export-vtypes' relative speed): the driver's desired speed as a
    multiple of the lane's limit; desiredMaxSpeed then equals maxSpeed and binds only on
    lanes faster than MAX_SPEED. ``stepping``: SUMO's IDM sub-step (default the step)."""
    p = params
    attrs = {"id": type_id, "carFollowModel": "IDM"}
    if vclass is not None:
        attrs["vClass"] = vclass
    if gui_shape is not None:
        attrs["guiShape"] = gui_shape
    top = max(MAX_SPEED, p["v_des"])
    attrs.update({"accel": _num(p["a_max"]),
                  "decel": _num(p["b_pref"]), "tau": _num(p["tau"]), "minGap": _num(p["d_min"]),
                  "delta": _num(p.get("delta", 4.0)),
                  "stepping": _num(step_length if stepping is None else stepping),
                  "desiredMaxSpeed": _num(p["v_des"] if speed_factor is None else top),
                  "maxSpeed": _num(top),
                  "speedFactor": "1" if speed_factor is None else _num(speed_factor),
                  "speedDev": "0", "actionStepLength": _num(step_length),
                  "length": _num(length), "width": _num(width),
                  "emergencyDecel": _num(max(EMERGENCY_DECEL, p["b_pref"]))})
    attrs.update(extra or {})
    return etree.SubElement(parent, "vType", attrs)


def additional_xml(root: etree._Element) -> str:
    """An additional file's text as SUMO reads it (no declaration, one element a line)."""
    return etree.tostring(root, pretty_print=True, encoding="unicode")


_ID_OK = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_.-:#")


def _check_id(text: str, option: str) -> str:
    """A SUMO id: non-empty, no blanks or characters SUMO's id lists split on."""
    if not text or not set(text) <= _ID_OK:
        raise InputError(f"{option} must be a non-empty SUMO id of letters, digits and _.-:#, "
                         f"got {text!r}")
    return text


def _ranged(name: str, v: float | None, lo: float, hi: float, unit: str) -> float:
    if v is None or not (np.isfinite(v) and lo <= v <= hi):
        raise InputError(f"{name} must be from {lo:g} to {hi:g} {unit}, got {v!r}")
    return float(v)


def step_check(step_length: float, data_step: float, taus: Mapping[str, tuple[float, int]],
               file: str | Path) -> str | None:
    """The warning text for a step other than ``data_step`` (None when equal); a step
    longer than a driver's tau (``taus``: type id -> (tau, table row)) is refused: SUMO's
    IDM would react less often than the driver's desired time gap."""
    worst = min(taus.items(), key=lambda kv: kv[1][0]) if taus else None
    if worst is not None and step_length > worst[1][0] + 1e-12:
        raise InputError(f"--step-length {step_length:g} s is longer than the time gap tau "
                         f"{worst[1][0]:g} s of {worst[0]}: these types need a step of at most "
                         f"{worst[1][0]:g} s (exact at {data_step:g} s)", file=file,
                         row=worst[1][1])
    if abs(step_length - data_step) <= 1e-9 * data_step:
        return None
    return (f"StepLengthWarning: --step-length {step_length:g} s is not the {data_step:g} s "
            f"the drivers were estimated at: SUMO acts every {step_length:g} s and sub-steps "
            f"the IDM at stepping={data_step:g}, which is not the estimated model (exact "
            f"only with --step-length {data_step:g}; see docs/sumo-types.md)")


def vtypes_tree(df: pd.DataFrame, file: str | Path, step_length: float = DATA_STEP,
                length: float = 4.5, width: float = 1.8, weights: str = "equal",
                prefix: str = "driver_", distribution_id: str = DISTRIBUTION_ID,
                source: str = "", speed: str = "relative", speed_limit: float | None = None,
                data_step: float | None = None, population: str | Path | None = None,
                recorded_max: Mapping[str, float] | None = None,
                unidentified: str = UNIDENTIFIED_DEFAULT,
                steady: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
                equilibrium: str = EQUILIBRIUM_DEFAULT,
                ) -> tuple[etree._ElementTree, Export]:
    """Build the additional-file tree (see the module doc). ``data_step`` (default
    ``step_length``): the step the drivers were estimated at; ``speed_limit``: the recorded
    road's limit, needed by ``speed="relative"``; ``recorded_max`` (vehicle id as text ->
    fastest recorded speed): check v_des against it (None: no check; a driver it lacks is
    left unchecked and listed in ``Export.v_des_unchecked``); ``steady`` (:func:`steady_rows`)
    with ``equilibrium`` other than "filter": tau (and d_min) refitted to the recorded
    steady-state gaps (:func:`equilibrium_fit`; None: the filter's values)."""
    if weights not in ("equal", "n_obs"):
        raise InputError(f"unknown weights {weights!r} (equal or n_obs)")
    if unidentified not in UNIDENTIFIED:
        raise InputError(f"unknown --unidentified {unidentified!r} ({' or '.join(UNIDENTIFIED)})")
    if equilibrium not in EQUILIBRIUM_MODES:
        raise InputError(f"unknown --equilibrium {equilibrium!r} ({', '.join(EQUILIBRIUM_MODES)})")
    if unidentified == "recorded-max" and recorded_max is None:
        raise InputError("--unidentified recorded-max needs the recorded speeds: give --scenario")
    if speed not in SPEED_MODES:
        raise InputError(f"unknown --speed {speed!r} ({' or '.join(SPEED_MODES)})")
    for name, v, (lo, hi), unit in (("--step-length", step_length, DT_RANGE, "s"),
                                    ("--length", length, (BOUNDS["length"].lo, BOUNDS["length"].hi), "m"),
                                    ("--width", width, (BOUNDS["width"].lo, BOUNDS["width"].hi), "m")):
        _ranged(name, v, lo, hi, unit)  # the ranges of sumo_pf.cli.args (same source)
    data_step = step_length if data_step is None else _ranged("--data-step", data_step,
                                                              *DT_RANGE, "s")
    if speed == "relative":
        if speed_limit is None:
            raise InputError("--speed relative needs the recorded road's speed limit: give "
                             "--speed-limit M/S (or --scenario with a limit), or --speed absolute")
        speed_limit = _ranged("--speed-limit", speed_limit, *SPEED_LIMIT_RANGE, "m/s")
    _check_id(distribution_id, "--distribution-id")
    _check_id(prefix, "prefix")
    pop = population_values(population)
    root = etree.Element("additional")
    text = (f" IDM drivers from {Path(str(file)).name}{': ' + source if source else ''}. Written "
            f"by sumo-pf export-vtypes: one vType per estimable driver (point estimate = "
            f"posterior mean or least-squares fit; ATTR.source params say estimate, fixed, "
            f"population, posterior, equilibrium or default); distribution {distribution_id!r}, weights: {weights}; "
            f"desired speed {speed}"
            + (f" to the recorded limit {speed_limit!r} m/s (speedFactor = v_des / limit)"
               if speed == "relative" else " (desiredMaxSpeed = v_des)")
            + f". Load with -a; run with step-length {step_length!r}, step-method.ballistic "
            f"true, lanechange.overtake-right true (exact at step-length {data_step!r}; the "
            f"sumo_pf.* params say it too). See docs/sumo-types.md. ")
    root.append(etree.Comment(text.replace("--", "- -")))  # XML comments cannot hold '--'
    settings = {"sumo_pf.step_length": _num(step_length), "sumo_pf.exact_step_length": _num(data_step),
                "sumo_pf.step_method": "ballistic", "sumo_pf.lanechange.overtake_right": "true",
                "sumo_pf.speed": speed,
                "sumo_pf.speed_limit": _num(speed_limit) if speed_limit is not None else ""}
    ids, skipped, probs, taus, changes, unchecked = [], [], [], {}, [], []
    n_refit = n_kept = 0
    for i, (_, row) in enumerate(df.iterrows()):
        line = i + 2  # header is line 1
        vid = str(row["vehicle_id"])
        if not _bool(row["estimable"], file, line, "estimable"):
            skipped.append((vid, "not estimable"))
            continue
        vals = driver_values(row, file, line, pop,
                             "posterior" if unidentified == "recorded-max" else unidentified)
        v_max, why = None, ""
        if recorded_max is not None and vid not in recorded_max:
            unchecked.append(vid)  # not recorded there (another recording?): nothing to check
        elif recorded_max is not None:
            v_max = float(recorded_max[vid])
            q = {st: (float(row[f"v_des_{st}"]) if f"v_des_{st}" in row.index
                      and pd.notna(row[f"v_des_{st}"]) else None) for st in ("q05", "q95")}
            v_new, src, kind, why = checked_desired_speed(*vals["v_des"], q["q05"], q["q95"],
                                                          v_max, pop["v_des"])
            if unidentified == "recorded-max" and vals["v_des"][1] == "posterior":
                v_new, src, kind = v_max * (1.0 + RECORDED_MARGIN), "recorded-max", "not-identified"
                why = (f"not identified (posterior {vals['v_des'][0]:.4g} m/s): the recorded "
                       f"maximum {v_max:.4g} m/s + {RECORDED_MARGIN:.0%}")
            if kind:
                changes.append((vid, src, kind))
                estimate_v = vals["v_des"]
                vals["v_des"] = (v_new, src)
        refit = None
        if equilibrium != "filter" and steady is not None and vid in steady:
            refit = equilibrium_fit(*steady[vid], vals["v_des"][0], vals["d_min"][0], equilibrium)
        before = {k: vals[k] for k in ("tau", "d_min")}
        if equilibrium != "filter" and steady is not None:
            n_refit, n_kept = n_refit + (refit is not None), n_kept + (refit is None)
        if refit is not None:
            vals["tau"] = (refit[0], "equilibrium")
            if equilibrium == "tau-dmin":
                vals["d_min"] = (refit[1], "equilibrium")
        p = {k: v for k, (v, _) in vals.items()}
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
        _check_id(tid, f"vehicle_id (row {line})")
        sf = p["v_des"] / speed_limit if speed == "relative" else None
        vt = vtype_element(root, tid, p, step_length, v_len, v_wid, speed_factor=sf,
                           stepping=data_step)
        etree.SubElement(vt, "param", key="sigma_idm", value=_num(p["sigma"]))
        for k in ("n_obs", "ess", "log_evidence"):
            etree.SubElement(vt, "param", key=k, value=str(row[k]))
        for par in ESTIMATED:
            for st in STATS[1:]:
                col = f"{par}_{st}"
                if col in row.index and pd.notna(row[col]):
                    etree.SubElement(vt, "param", key=col, value=_num(row[col]))
        # per attribute: where its value comes from and, for an estimate, its 90 % interval
        scale = {"v_des": (("speedFactor", 1.0 / speed_limit) if sf is not None
                           else ("desiredMaxSpeed", 1.0))}
        for par, (_, src) in vals.items():
            attr, k = scale.get(par, (SUMO_ATTR.get(par, "sigma_idm"), 1.0))
            etree.SubElement(vt, "param", key=f"{attr}.source", value=src)
            if par == "v_des" and why:
                etree.SubElement(vt, "param", key=f"{attr}.reason", value=why)
                etree.SubElement(vt, "param", key=f"{attr}.{estimate_v[1]}",
                                 value=_num(estimate_v[0] * k))
            if src == "equilibrium":
                etree.SubElement(vt, "param", key=f"{attr}.filter", value=_num(before[par][0]))
                etree.SubElement(vt, "param", key=f"{attr}.steady_rows", value=str(refit[2]))
            if src == "estimate":
                for st in ("q05", "q95"):
                    col = f"{par}_{st}"
                    if col in row.index and pd.notna(row[col]):
                        etree.SubElement(vt, "param", key=f"{attr}.{st}",
                                         value=_num(float(row[col]) * k))
        if v_max is not None:
            etree.SubElement(vt, "param", key="sumo_pf.recorded_max_speed", value=_num(v_max))
        for k, v in settings.items():
            if v:
                etree.SubElement(vt, "param", key=k, value=v)
        ids.append(tid)
        taus[tid] = (p["tau"], line)
        probs.append(1.0 if weights == "equal" else n_obs)
    if not ids:
        raise InputError("no estimable driver in the table; nothing to export", file=file)
    if distribution_id in ids:
        raise InputError(f"--distribution-id {distribution_id!r} is also a driver's type id")
    warning = step_check(step_length, data_step, taus, file)
    dist = etree.SubElement(root, "vTypeDistribution", id=distribution_id)
    total = float(sum(probs))
    for tid, pr in zip(ids, probs):
        etree.SubElement(dist, "vType", refId=tid, probability=_num(pr / total))
    return etree.ElementTree(root), Export(tuple(ids), tuple(skipped),
                                           (warning,) if warning else (), tuple(changes),
                                           recorded_max is not None, tuple(unchecked),
                                           n_refit, n_kept)


def export_vtypes(drivers_csv: str | Path, out: str | Path, **kw) -> Export:
    """Read ``drivers_csv``, write ``out`` atomically (all checks happen before writing).
    Warnings (a step other than the estimated one) are in ``Export.warnings``."""
    df = read_drivers(drivers_csv)
    tree, info = vtypes_tree(df, drivers_csv, **kw)
    with atomic_file(out) as tmp:
        tree.write(str(tmp), pretty_print=True, xml_declaration=True, encoding="UTF-8")
    return info


class IDMNoise:
    """The controller hook that gives SUMO's IDM sumo-pf's acceleration noise
    ``a = a_IDM + sigma eps`` (SUMO's IDM has none): call :meth:`apply` after every
    ``simulationStep()`` with the ``traci`` or ``libsumo`` module. It adds ``sigma eps dt``
    to each vehicle's speed (``vehicle.setPreviousSpeed``), so SUMO's next IDM step starts
    from the perturbed speed; sigma is the type's ``sigma_idm`` param (0 for other types).
    sigma is per step of ``dt``: at another step use ``sigma sqrt(data_step / dt)`` for the
    same speed diffusion. The equivalence is measured by tools/vtypes_sumo_check.py."""

    def __init__(self, dt: float, seed: int = 0, scale: float = 1.0) -> None:
        self.dt = float(dt)
        self.scale = float(scale)
        self.rng = np.random.default_rng(seed)
        self._sigma: dict[str, float] = {}

    def sigma(self, sumo, type_id: str) -> float:
        if type_id not in self._sigma:
            text = sumo.vehicletype.getParameter(type_id, "sigma_idm")
            self._sigma[type_id] = float(text) * self.scale if text else 0.0
        return self._sigma[type_id]

    def apply(self, sumo) -> None:
        for vid in sorted(sumo.vehicle.getIDList()):  # sorted: same seed, same draws
            s = self.sigma(sumo, sumo.vehicle.getTypeID(vid))
            if s > 0.0:
                v = sumo.vehicle.getSpeed(vid)
                sumo.vehicle.setPreviousSpeed(vid, max(0.0, v + s * self.rng.standard_normal() * self.dt))
