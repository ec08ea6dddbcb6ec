"""Does a calibrated SUMO study reproduce the recording? (``sumo-pf validate``)

The study is built the way a SUMO user builds one: a route file in which every recorded
vehicle departs at its first recorded frame, lane, position and speed
(``insertionChecks="none"``, so no departure is postponed), the driver-type file loaded as
an additional file, and SUMO alone drives every vehicle from then on (its own
car-following and lane-change models; no sublane model). Five studies are run on the
scenario's network, differing only in the type each vehicle gets (:data:`MODELS`).

Why only the ids of the type file are read: the file belongs to ``sumo-pf export-vtypes``
(its attributes change as that command gains options) and SUMO is the judge of what they
mean; a vehicle's type is ``<prefix><vehicle_id>`` when the file has it, else the file's
``<vTypeDistribution>``, from which SUMO draws with the run's seed.

Downstream of the section (``downstream``): free road (``open``, the default, as a plain
``sumo`` run of the study's files), or ``recorded``: a vehicle past the section's end is
held at the recorded speed of the vehicles leaving the section in its lane at that frame,
so the study's front meets the congestion the camera saw (chosen between on synthetic
development scenes by ``tools/validate_dev.py``; they have no congestion downstream).

Every quantity is measured the same way on the recording and on each study, inside the
recorded section ``[road.s_min, road.s_max]`` and the recorded frames: speeds of all
vehicle-frames; per lane, the time headway (front-to-front distance / follower speed,
follower above :data:`MIN_HEADWAY_SPEED`) and the space gap (leader's rear to follower's
front) to the next vehicle ahead in the lane; flow and density per time bin (Edie's
definitions over the section, all lanes); travel times over the inner 80 % of the
section; lane changes per vehicle. Each is compared with the recording as the
Kolmogorov-Smirnov statistic and the Wasserstein-1 distance of the two samples.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from sumo_pf.errors import InputError

#: the studies, in the order of every table: the type file per driver (the distribution
#: for drivers it lacks), the distribution for everyone, the committed population IDM,
#: SUMO's default vType (Krauss, its own speedFactor spread), the textbook default IDM.
MODELS: tuple[str, ...] = ("per-driver", "distribution", "population", "sumo-default", "idm-default")
MODEL_TEXT = {
    "per-driver": "our per-driver types (drivers without one: a draw from our distribution)",
    "distribution": "a draw from our vTypeDistribution for every vehicle",
    "population": "the population IDM fit (idm-fit, sumo_pf/models/fitted/population_i80.json)",
    "sumo-default": "SUMO's default vType (Krauss, sigma 0.5, speedFactor normc(1,0.1,0.2,2))",
    "idm-default": "the default IDM (v_des 30, T 1 s, s0 2 m, a 3, b 2; the scenario's own types)",
}
#: the distributions compared (metric key -> text, unit)
METRICS: dict[str, tuple[str, str]] = {
    "speed": ("speed", "m/s"), "headway": ("time headway", "s"), "gap": ("space gap", "m"),
    "flow": ("flow per time bin", "veh/h"), "density": ("density per time bin", "veh/km"),
    "travel_time": ("travel time", "s"), "lane_changes": ("lane changes per vehicle", "1"),
}
#: the issue's goal: our per-driver types at most this fraction of SUMO default's distance
GOAL_RATIO = 0.5
#: the studies' route (sumo_pf.sumo.session adds its own "r0" at every start)
ROUTE_ID = "study"
GOAL_METRICS = ("headway", "speed")
#: the downstream boundary of the studies (see :func:`_simulate_loud`): ``recorded`` (the
#: recorded exit speeds beyond the section's end) or ``open`` (free road beyond it)
DOWNSTREAMS = ("recorded", "open")
#: chosen by tools/validate_dev.py on synthetic development scenes: with the generator's own
#: drivers the open study is the nearer to the recording (mean speed/headway KS 0.021
#: against 0.026; on devsynth's 15 s windows and whole scenes 0.055 against 0.062,
#: tools/validate_devsynth.txt); those scenes have no congestion downstream, which US-101's has
DOWNSTREAM_DEFAULT = "open"
#: time headways are taken only behind followers faster than this (a standing queue's
#: headway is infinite and says nothing about car following)
MIN_HEADWAY_SPEED = 1.0
#: SUMO's default speedFactor for passenger cars, written explicitly on the sumo-default
#: type because sumo-pf's sessions switch the default spread off (--default.speeddev 0)
SUMO_DEFAULT_SPEED_FACTOR = "normc(1,0.1,0.2,2)"


# ----------------------------------------------------------------------------- type file
@dataclass(frozen=True)
class TypeFile:
    """The ids of a driver-type file: its vTypes, the distribution vehicles draw from (its
    members and probabilities) and each type's top speed on a lane (for the draw)."""

    path: Path
    type_ids: tuple[str, ...]
    distribution: str | None
    members: tuple[str, ...]
    probabilities: tuple[float, ...]
    top_speed: Mapping[str, Callable[[float], float]] = field(default_factory=dict)
    #: the road limits relative types were written for (``sumo_pf.speed_limit`` params of
    #: the vTypes whose ``sumo_pf.speed`` is relative; empty: no relative type)
    relative_limits: tuple[float, ...] = ()


def _number(text: str | None, default: float) -> float:
    """An attribute's value; a distribution such as ``normc(1,0.1,0.2,2)`` gives its mean."""
    if text is None:
        return default
    s = text.strip()
    if "(" in s:
        s = s[s.index("(") + 1:].split(",")[0]
    try:
        return float(s)
    except ValueError:
        return default


def _top_speed(e: Any) -> Callable[[float], float]:
    """SUMO's top speed of a type on a lane of limit L: min(maxSpeed, desiredMaxSpeed x
    speedFactor, L x speedFactor), SUMO's defaults for absent attributes (passenger car)."""
    vmax = _number(e.get("maxSpeed"), 55.55)
    vdes = _number(e.get("desiredMaxSpeed"), 2778.0)
    f = _number(e.get("speedFactor"), 1.0)
    return lambda lane_speed: min(vmax, vdes * f, lane_speed * f)


def read_type_file(path: str | Path, distribution: str | None = None) -> TypeFile:
    """Read a type file's vType and vTypeDistribution ids (and what the draw needs)."""
    from lxml import etree

    path = Path(path)
    if not path.is_file():
        raise InputError("no such type file", file=path)
    try:
        root = etree.parse(str(path), etree.XMLParser(resolve_entities=False, no_network=True)).getroot()
    except (etree.XMLSyntaxError, OSError) as exc:
        raise InputError(f"not an XML type file: {' '.join(str(exc).split())}", file=path) from None
    if root.tag != "additional":
        raise InputError(f"root element is <{root.tag}>, expected <additional> (sumo-pf "
                         "export-vtypes)", file=path)
    types = {e.get("id"): e for e in root.iter("vType") if e.get("id")}
    if not types:
        raise InputError("the type file defines no vType", file=path)
    dists = {e.get("id"): e for e in root.iter("vTypeDistribution") if e.get("id")}
    if distribution is not None and distribution not in dists:
        raise InputError(f"no vTypeDistribution {distribution!r} (the file has: "
                         f"{', '.join(dists) or 'none'})", file=path)
    name = distribution or next(iter(dists), None)
    if name is None:  # no distribution: every type, equally likely
        members, probs = list(types), [1.0] * len(types)
    else:
        d = dists[name]
        members = (d.get("vTypes") or "").split()
        probs = [_number(p, 1.0) for p in (d.get("probabilities") or "").split()] or [1.0] * len(members)
        for c in d.iter("vType"):
            tid = c.get("refId") or c.get("id")
            if tid:
                members.append(tid)
                probs.append(_number(c.get("probability"), 1.0))
        unknown = [m for m in members if m not in types]
        if not members or unknown or len(probs) != len(members) or min(probs) < 0 or sum(probs) <= 0:
            raise InputError(f"vTypeDistribution {name!r} has no usable members "
                             f"({'unknown ' + unknown[0] if unknown else 'no members or bad probabilities'})",
                             file=path)
    limits = set()
    for e in types.values():
        par = {c.get("key"): c.get("value") for c in e.iter("param")}
        if par.get("sumo_pf.speed") == "relative" and par.get("sumo_pf.speed_limit"):
            limits.add(_number(par["sumo_pf.speed_limit"], float("nan")))
    return TypeFile(path, tuple(types), name, tuple(members), tuple(probs),
                    {k: _top_speed(e) for k, e in types.items()},
                    tuple(sorted(x for x in limits if np.isfinite(x))))


def draw_types(tf: TypeFile, first: pd.DataFrame, lane_speed: float,
               rng: np.random.Generator) -> tuple[dict[int, str], int]:
    """One draw from the distribution per vehicle, among the members whose top speed admits
    its recorded departure speed (what SUMO itself does with a speedFactor draw; a type
    slower than the vehicle would brake it at once to its desired speed, an emergency brake
    into its follower); with none, the fastest member. Returns the types and how many had
    no admissible member."""
    members = np.array(tf.members)
    p = np.asarray(tf.probabilities, float)
    top = np.array([tf.top_speed[m](lane_speed) for m in tf.members])
    out, none = {}, 0
    for vid, v in first[["vehicle_id", "v"]].itertuples(index=False):
        ok = top >= float(v) - 1e-9
        if not ok.any() or p[ok].sum() <= 0:
            none += 1
            out[int(vid)] = str(members[int(np.argmax(top))])
            continue
        w = np.where(ok, p, 0.0)
        out[int(vid)] = str(members[rng.choice(len(members), p=w / w.sum())])
    return out, none


def driver_types(tf: TypeFile, vehicle_ids: Sequence[int], prefix: str) -> dict[int, str]:
    """Recorded vehicle id -> its own type id (``prefix + id``), for those the file has.
    No match at all is a mismatch (a type file of another recording, or another prefix)."""
    have = set(tf.type_ids)
    out = {int(v): f"{prefix}{int(v)}" for v in vehicle_ids if f"{prefix}{int(v)}" in have}
    if not out:
        sample = ", ".join(list(tf.type_ids)[:3])
        vs = ", ".join(str(int(v)) for v in list(vehicle_ids)[:3])
        raise InputError(f"no vType id names a vehicle of the scenario (expected "
                         f"{prefix}<vehicle_id>; the file has {sample} ...; the scenario's "
                         f"vehicles are {vs} ...): a type file of another recording? "
                         "(--type-prefix sets the prefix)", file=tf.path)
    return out


# ----------------------------------------------------------------------------- the study
@dataclass
class Study:
    """One SUMO study: its route file per seed and its additional files."""

    model: str
    rou: dict[int, Path]  # seed -> route file (one file for a study no seed changes)
    additional: list[Path]
    random: bool  # does a seed change it (a distribution draw or Krauss' dawdling)?
    no_admissible: dict[int, int] = field(default_factory=dict)  # seed -> vehicles drawn the fastest


def _first_rows(df: pd.DataFrame) -> pd.DataFrame:
    from sumo_pf.sumo.files import first_rows

    return first_rows(df)


def routes_text(first: pd.DataFrame, types: Mapping[int, str], x_start: float, frame0: int,
                dt: float) -> str:
    """A route file: each vehicle at its recorded entry state with the type ``types[id]``
    (the scenario's rou.xml states, without the lateral offset: no sublane model here)."""
    from xml.sax.saxutils import quoteattr

    from sumo_pf.sumo.network import EDGE_ID

    lines = [f'<routes>\n    <route id="{ROUTE_ID}" edges="{EDGE_ID}"/>\n']
    for r in first[["vehicle_id", "frame", "lane", "s", "v"]].itertuples(index=False):
        vid = int(r.vehicle_id)
        lines.append(f'    <vehicle id="{vid}" type={quoteattr(types[vid])} route="{ROUTE_ID}" '
                     f'depart="{(int(r.frame) - frame0) * dt:.3f}" departLane="{int(r.lane)}" '
                     f'departPos="{float(r.s) - x_start:.4f}" '
                     f'departSpeed="{max(float(r.v), 0.0):.4f}" insertionChecks="none"/>\n')
    lines.append("</routes>\n")
    return "".join(lines)


def _size_types(first: pd.DataFrame, prefix: str, params: Mapping[str, float] | None,
                dt: float) -> str:
    """An additional file of one type per vehicle with its recorded size and class: an IDM
    with ``params`` (the one vType writer), or SUMO's default vType when None."""
    from lxml import etree

    from sumo_pf.sumo.files import GUI_SHAPE, sumo_vclass
    from sumo_pf.sumo.vtypes import additional_xml, vtype_element

    root = etree.Element("additional")
    for vid, length, width, vclass in first[["vehicle_id", "length", "width", "vclass"]].itertuples(index=False):
        cls = sumo_vclass(vclass)
        tid, ln, wd = f"{prefix}{int(vid)}", round(float(length), 3), round(float(width), 3)
        if params is None:
            etree.SubElement(root, "vType", id=tid, vClass=cls, length=repr(ln), width=repr(wd),
                             speedFactor=SUMO_DEFAULT_SPEED_FACTOR)
        else:
            vtype_element(root, tid, params, dt, ln, wd, vclass=cls,
                          gui_shape=GUI_SHAPE.get(cls, "passenger"),
                          extra={"sigma": "0", "lcCooperativeSpeed": "0"})
    return additional_xml(root)


def write_studies(sc: Any, tf: TypeFile, own: Mapping[int, str], out: Path, seeds: Sequence[int],
                  lane_speed: float | None = None, models: Sequence[str] = MODELS) -> list[Study]:
    """The route and additional files of every study, in ``out``; they run with plain
    ``sumo`` too (see the page). The distribution is drawn here, with
    ``numpy.random.default_rng(seed)``, so a route file names every vehicle's type."""
    from sumo_pf.models.idm import PRESETS
    from sumo_pf.models.population import load_population

    out.mkdir(parents=True, exist_ok=True)
    dt = sc.dt
    first = _first_rows(sc.tracks.df)
    frame0 = int(sc.tracks.frames[0])
    x0 = sc.network.x_start
    ids = [int(v) for v in first["vehicle_id"]]
    limit = sc.network.lane_speed if lane_speed is None else float(lane_speed)
    studies = []
    for m in models:
        if m in ("per-driver", "distribution"):
            drawn_from = first if m == "distribution" else first[~first["vehicle_id"].isin(list(own))]
            random = len(drawn_from) > 0
            rous, none = {}, {}
            for sd in (seeds if random else seeds[:1]):
                drawn, none[sd] = draw_types(tf, drawn_from, limit, np.random.default_rng(sd))
                types = {v: own.get(v) or drawn[v] for v in ids} if m == "per-driver" else drawn
                rous[sd] = out / (f"{m}.seed{sd}.rou.xml" if random else f"{m}.rou.xml")
                rous[sd].write_text(routes_text(first, types, x0, frame0, dt), encoding="utf-8")
            studies.append(Study(m, rous, [tf.path.resolve()], random, none))
            continue
        pre = {"population": "pop_", "sumo-default": "krauss_", "idm-default": "idm_"}[m]
        params = {"population": load_population().to_dict(), "sumo-default": None,
                  "idm-default": PRESETS["default"].to_dict()}[m]
        add = out / f"{m}.add.xml"
        add.write_text(_size_types(first, pre, params, dt), encoding="utf-8")
        rou = out / f"{m}.rou.xml"
        rou.write_text(routes_text(first, {v: f"{pre}{v}" for v in ids}, x0, frame0, dt),
                       encoding="utf-8")
        random = m == "sumo-default"
        studies.append(Study(m, {sd: rou for sd in (seeds if random else seeds[:1])}, [add], random))
    return studies


def exit_speeds(df: pd.DataFrame, road: Any, frames: tuple[int, int], n_lanes: int) -> np.ndarray:
    """(frames, lanes) the recorded speed of the most downstream vehicle of each lane inside
    the section at each frame (NaN where the lane is empty): the speed of the traffic the
    camera saw leaving, which the study imposes beyond the section's end (see
    :func:`_simulate_loud`)."""
    lo, hi = section(road)
    f0, f1 = frames
    d = df[(df["s"] >= lo) & (df["s"] <= hi) & (df["frame"] >= f0) & (df["frame"] <= f1)]
    front = d.sort_values("s", kind="stable").groupby(["frame", "lane"], sort=False).tail(1)
    out = np.full((f1 - f0 + 1, n_lanes), np.nan)
    ok = (front["lane"] >= 0) & (front["lane"] < n_lanes)
    out[front["frame"].to_numpy()[ok] - f0, front["lane"].to_numpy()[ok]] = front["v"].to_numpy(float)[ok]
    return out


def _simulate(net: str, dt: float, rou: str, additional: list[str], n_steps: int, seed: int,
              lane_speed: float | None, n_lanes: int, exit_v: np.ndarray | None = None,
              section_end: float = np.inf) -> dict[str, Any]:
    """Run one study for ``n_steps`` steps; every vehicle's (step, id, x, lane, v). SUMO
    prints every warning (hundreds of emergency brakings in a study) to file descriptor 2
    as well as to the error log: the log is what is counted, the terminal stays readable."""
    from sumo_pf.sumo.session import captured_fd2

    with captured_fd2():
        return _simulate_loud(net, dt, rou, additional, n_steps, seed, lane_speed, n_lanes,
                              exit_v, section_end)


def _simulate_loud(net: str, dt: float, rou: str, additional: list[str], n_steps: int, seed: int,
                   lane_speed: float | None, n_lanes: int, exit_v: np.ndarray | None = None,
                   section_end: float = np.inf) -> dict[str, Any]:
    """See :func:`_simulate`. ``exit_v`` (:func:`exit_speeds`): the downstream boundary. A
    vehicle past ``section_end`` is out of the recording's view and stands in for the
    traffic the camera did not see; it is held (``vehicle.setSpeed``, SUMO's safe-speed
    checks kept) at the recorded speed of the vehicles leaving the section in its lane at
    that frame (the lanes' mean where its lane was empty; released where all were),
    so the front of the study meets the congestion the recording's front did instead of
    open road."""
    from sumo_pf.sumo.network import EDGE_ID
    from sumo_pf.sumo.session import SumoSession

    import tempfile

    rows_k, rows_id, rows_x, rows_l, rows_v = [], [], [], [], []
    collisions: set[tuple[str, str]] = set()
    with tempfile.TemporaryDirectory(prefix="sumo-pf-validate-") as scratch:
        log = Path(scratch) / "sumo.log"
        with SumoSession() as s:
            # --ignore-route-errors: a departure speed above the type's top speed is a
            # warning, and the vehicle departs at its recorded speed all the same (SUMO
            # 1.28); counted below
            s.start(net, dt, extra_options=["-r", rou, "--ignore-route-errors", "true"], seed=seed,
                    lateral_resolution=None, additional_files=additional, log_file=log)
            if lane_speed is not None:
                for i in range(n_lanes):
                    s.libsumo.lane.setMaxSpeed(f"{EDGE_ID}_{i}", float(lane_speed))
            held: set[str] = set()
            for k in range(n_steps):
                s.step()
                ids = s.vehicle_ids()
                collisions |= s.collisions()
                if not ids:
                    continue
                x, lanes = s.positions(ids)[:, 0], s.lanes(ids)
                rows_k.append(np.full(len(ids), k, dtype=np.int64))
                rows_id.append(np.array(ids, dtype=np.int64))
                rows_x.append(x)
                rows_l.append(lanes)
                rows_v.append(s.speeds(ids))
                if exit_v is not None:
                    held = _hold_beyond(s.libsumo.vehicle, ids, x, lanes, exit_v[min(k + 1, len(exit_v) - 1)],
                                        section_end, held)
        # read after the close: SUMO buffers its error log (a few warnings are not in the
        # file while it runs)
        lines = log.read_text(errors="replace").splitlines() if log.exists() else []
    braking = sum("performs emergency braking" in w for w in lines)
    fast = sum("Departure speed for vehicle" in w for w in lines)
    # a vehicle inserted at its recorded place into a simulated queue that has grown past it
    at_insertion = sum("collision with" in w and "stage=insertion" in w for w in lines)
    cat = (lambda a, t: np.concatenate(a) if a else np.zeros(0, dtype=t))
    return {"step": cat(rows_k, np.int64), "vehicle_id": cat(rows_id, np.int64),
            "s": cat(rows_x, float), "lane": cat(rows_l, np.int64), "v": cat(rows_v, float),
            "collisions": len(collisions), "emergency_braking": int(braking),
            "departure_above_desired": int(fast), "collisions_at_insertion": int(at_insertion)}


def _hold_beyond(veh: Any, ids: Sequence[str], x: np.ndarray, lanes: np.ndarray,
                 v_exit: np.ndarray, end: float, held: set[str]) -> set[str]:
    """One step of the downstream boundary (see :func:`_simulate_loud`); returns the
    vehicles held now (a vehicle held before and without a target now is released)."""
    fallback = float(np.nanmean(v_exit)) if np.isfinite(v_exit).any() else np.nan
    now = set()
    for vid, xi, li in zip(ids, x, lanes):
        if xi <= end:
            continue
        v = v_exit[li] if 0 <= li < len(v_exit) and np.isfinite(v_exit[li]) else fallback
        if np.isfinite(v):
            veh.setSpeed(vid, float(v))
            now.add(vid)
    alive = set(ids)
    for vid in held - now:
        if vid in alive:
            veh.setSpeed(vid, -1.0)  # back to its own model
    return now


def run_study(sc: Any, study: Study, seed: int, lane_speed: float | None = None,
              isolate: bool = True, exit_v: np.ndarray | None = None) -> tuple[pd.DataFrame, dict[str, int]]:
    """A study's trajectories on the recording's frames (frame, vehicle_id, s, lane, v)."""
    from sumo_pf.sumo.isolation import run_isolated

    f0, f1 = (int(f) for f in sc.tracks.frames)
    rou = study.rou.get(seed) if study.random else next(iter(study.rou.values()))
    if rou is None:
        raise ValueError(f"study {study.model} has no route file for seed {seed}")
    args = (str(sc.net_file), sc.dt, str(rou), [str(p) for p in study.additional],
            f1 - f0 + 1, seed, lane_speed, sc.tracks.road.n_lanes, exit_v,
            float(section(sc.tracks.road)[1]))
    res = run_isolated(_simulate, *args) if isolate else _simulate(*args)
    # after step k (SUMO time (k+1) dt) the vehicles that depart at k dt are at their
    # departure state: step k is recorded frame f0 + k
    df = pd.DataFrame({"frame": res["step"] + f0, "vehicle_id": res["vehicle_id"], "s": res["s"],
                       "lane": res["lane"], "v": res["v"]})
    return df, {k: res[k] for k in ("collisions", "collisions_at_insertion", "emergency_braking",
                                    "departure_above_desired")}


# ----------------------------------------------------------------------------- measures
@dataclass
class Measures:
    """The samples of every quantity of one trajectory set (recording or study)."""

    samples: dict[str, np.ndarray]
    per_lane: dict[str, dict[int, np.ndarray]] = field(default_factory=dict)
    series: dict[str, np.ndarray] = field(default_factory=dict)  # per time bin
    lane_change_total: int = 0


def section(road: Any) -> tuple[float, float]:
    return float(road.s_min), float(road.s_max)


def measure(df: pd.DataFrame, lengths: Mapping[int, float], road: Any, frames: tuple[int, int],
            dt: float, bin_s: float) -> Measures:
    """Every quantity of the module doc from trajectories (frame, vehicle_id, s, lane, v)."""
    lo, hi = section(road)
    f0, f1 = frames
    d = df[(df["s"] >= lo) & (df["s"] <= hi) & (df["frame"] >= f0) & (df["frame"] <= f1)]
    d = d.sort_values(["frame", "lane", "s"], kind="stable")
    length = d["vehicle_id"].map(lengths).to_numpy(dtype=float)
    s, v = d["s"].to_numpy(float), d["v"].to_numpy(float)
    fr, ln = d["frame"].to_numpy(), d["lane"].to_numpy()
    same = np.zeros(len(d), dtype=bool)
    same[:-1] = (fr[1:] == fr[:-1]) & (ln[1:] == ln[:-1])  # row i+1 leads row i
    i = np.flatnonzero(same)
    spacing = s[i + 1] - s[i]
    gap = spacing - length[i + 1]
    moving = v[i] > MIN_HEADWAY_SPEED
    headway = spacing[moving] / v[i][moving]
    lanes_gap, lanes_hw = ln[i], ln[i][moving]
    per_lane = {"headway": {int(l): headway[lanes_hw == l] for l in np.unique(ln)},
                "gap": {int(l): gap[lanes_gap == l] for l in np.unique(ln)}}
    # flow / density per bin over the section (Edie): vehicle-seconds and vehicle-metres
    n_bins = max(1, int(round((f1 - f0 + 1) * dt / bin_s)))
    b = np.minimum(((fr - f0) * dt / bin_s).astype(np.int64), n_bins - 1)
    area = (hi - lo) * bin_s
    density = np.bincount(b, minlength=n_bins) * dt / area * 1000.0
    flow = np.bincount(b, weights=v * dt, minlength=n_bins) / area * 3600.0
    tt = travel_times(df, road, frames, dt)
    lc, total = lane_changes(d)
    return Measures(samples={"speed": v, "headway": headway, "gap": gap, "flow": flow,
                             "density": density, "travel_time": tt, "lane_changes": lc},
                    per_lane=per_lane, series={"flow": flow, "density": density},
                    lane_change_total=total)


def travel_times(df: pd.DataFrame, road: Any, frames: tuple[int, int], dt: float) -> np.ndarray:
    """Time to cross the inner 80 % of the section, for vehicles seen at both ends within
    the frames (crossings interpolated between frames)."""
    lo, hi = section(road)
    a, b = lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo)
    d = df[(df["frame"] >= frames[0]) & (df["frame"] <= frames[1])]
    out = []
    for _, g in d.sort_values(["vehicle_id", "frame"]).groupby("vehicle_id", sort=True):
        s, t = g["s"].to_numpy(float), g["frame"].to_numpy() * dt
        if s[0] > a or s.max() < b:
            continue
        ta, tb = (np.interp(x, np.maximum.accumulate(s), t) for x in (a, b))
        out.append(tb - ta)
    return np.asarray(out, dtype=float)


def lane_changes(d: pd.DataFrame) -> tuple[np.ndarray, int]:
    """Lane changes per vehicle (over its frames in the section) and their total."""
    g = d.sort_values(["vehicle_id", "frame"], kind="stable")
    vid, lane = g["vehicle_id"].to_numpy(), g["lane"].to_numpy()
    change = (vid[1:] == vid[:-1]) & (lane[1:] != lane[:-1])
    ids, inv = np.unique(vid, return_inverse=True)
    counts = np.bincount(inv[1:][change], minlength=len(ids)).astype(float)
    return counts, int(change.sum())


def distances(a: np.ndarray, b: np.ndarray) -> dict[str, float | None]:
    """KS statistic and Wasserstein-1 distance of two samples (None if one is empty)."""
    from scipy.stats import ks_2samp, wasserstein_distance

    a, b = np.asarray(a, float), np.asarray(b, float)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if len(a) == 0 or len(b) == 0:
        return {"ks": None, "wasserstein": None, "n_recorded": int(len(a)), "n_simulated": int(len(b))}
    return {"ks": float(ks_2samp(a, b).statistic), "wasserstein": float(wasserstein_distance(a, b)),
            "n_recorded": int(len(a)), "n_simulated": int(len(b))}


def compare(rec: Measures, sim: Measures) -> dict[str, Any]:
    """Distances of every quantity, pooled and per lane; the flow/density series' RMSE."""
    out: dict[str, Any] = {k: distances(rec.samples[k], sim.samples[k]) for k in METRICS}
    for k in ("headway", "gap"):
        out[f"{k}_per_lane"] = {str(l): distances(x, sim.per_lane[k].get(l, np.zeros(0)))
                                for l, x in rec.per_lane[k].items()}
    for k in ("flow", "density"):
        out[k]["rmse_series"] = float(np.sqrt(np.mean((rec.series[k] - sim.series[k]) ** 2)))
    out["lane_changes"]["total_recorded"] = rec.lane_change_total
    out["lane_changes"]["total_simulated"] = sim.lane_change_total
    return out


# ----------------------------------------------------------------------------- the run
def default_bin(duration: float) -> float:
    """About 12 bins over the recording, at least 1 s and at most 30 s."""
    return float(min(30.0, max(1.0, round(duration / 12.0))))


def validate(scenario: str | Path, types: str | Path, out: str | Path, seed: int = 0,
             repeats: int = 3, prefix: str = "driver_", distribution: str | None = None,
             lane_speed: float | None = None, bin_s: float | None = None, force: bool = False,
             command: str = "", isolate: bool = True,
             progress: Callable[[str], None] | None = None,
             downstream: str = DOWNSTREAM_DEFAULT,
             warn: Callable[[str], None] | None = None,
             models: Sequence[str] = MODELS) -> dict[str, Any]:
    """Build and run the five studies, compare them with the recording and write
    ``out`` (REPORT.md, metrics.json, figures, the studies' files) atomically.
    ``downstream`` (:data:`DOWNSTREAMS`): ``recorded`` holds the vehicles past the section's
    end at the recorded exit speeds (:func:`_simulate_loud`), ``open`` leaves the road
    beyond it free (what a plain ``sumo`` run of the study's files does). ``models``: a
    subset of :data:`MODELS` (the goal needs per-driver and sumo-default)."""
    from sumo_pf.atomic import atomic_dir
    from sumo_pf.scenario.folder import Scenario

    if downstream not in DOWNSTREAMS:
        raise InputError(f"--downstream {downstream!r}: one of {', '.join(DOWNSTREAMS)}")
    if repeats < 1 or not 0 <= seed <= 2**31 - repeats:  # SUMO's --seed is a 32-bit int
        raise InputError(f"--seed {seed} with --repeats {repeats}: seeds must stay within "
                         f"0..{2**31 - 1}")
    sc = Scenario.load(scenario)
    limit_from = "--lane-speed" if lane_speed is not None else "the scenario network's"
    if lane_speed is None and getattr(sc.tracks.road, "speed_limit", None):
        lane_speed, limit_from = float(sc.tracks.road.speed_limit), "the recording's speed limit"
    tf = read_type_file(types, distribution)
    if lane_speed is None and tf.relative_limits:
        # no known limit here (an arterial): relative types (speedFactor x the lane's limit)
        # on the network's made-up 70 m/s would aim at 70 x factor; use the limit they
        # were written for, and say so
        lane_speed = float(tf.relative_limits[0])
        limit_from = ("the type file's sumo_pf.speed_limit: the scenario has no known limit "
                      "(SpeedLimitWarning)")
        if warn is not None:
            warn(f"SpeedLimitWarning: scenario {sc.name} has no known speed limit; the types' "
                 f"desired speeds are relative (speedFactor) to the {lane_speed:g} m/s they were "
                 f"written for, so the study's lanes get that limit (--lane-speed sets another)")
    vehicle_ids = np.unique(sc.tracks.df["vehicle_id"].to_numpy())
    own = driver_types(tf, vehicle_ids, prefix)
    if tf.distribution is None:
        note_dist = "the type file has no vTypeDistribution: every vType of it, equally likely"
    else:
        note_dist = f"vTypeDistribution {tf.distribution!r}, {len(tf.members)} members"
    dt, frames = sc.dt, tuple(int(f) for f in sc.tracks.frames)
    duration = (frames[1] - frames[0] + 1) * dt
    bin_s = default_bin(duration) if bin_s is None else float(bin_s)
    rec_df = sc.tracks.df[["frame", "vehicle_id", "s", "lane", "v"]]
    lengths = sc.tracks.df.groupby("vehicle_id")["length"].first().to_dict()
    rec = measure(rec_df, lengths, sc.tracks.road, frames, dt, bin_s)
    seeds = [seed + r for r in range(repeats)]
    exit_v = (exit_speeds(rec_df, sc.tracks.road, frames, sc.tracks.road.n_lanes)
              if downstream == "recorded" else None)
    with atomic_dir(out, force=force) as tmp:
        studies = write_studies(sc, tf, own, tmp / "study", seeds, lane_speed, models)
        runs: dict[str, list[dict[str, Any]]] = {}
        cdfs: dict[str, Measures] = {}
        for st in studies:
            runs[st.model] = []
            for sd in st.rou:
                if progress:
                    progress(f"{st.model} seed {sd}")
                traj, events = run_study(sc, st, sd, lane_speed, isolate, exit_v)
                m = measure(traj, lengths, sc.tracks.road, frames, dt, bin_s)
                runs[st.model].append({"seed": sd, **events,
                                       "no_admissible_type": st.no_admissible.get(sd, 0),
                                       "distances": compare(rec, m)})
                cdfs.setdefault(st.model, m)  # the figures show the first seed
        metrics = summarise(runs)
        info = {"scenario": sc.name, "scenario_dir": str(Path(scenario)), "types": str(Path(types)),
                "distribution": note_dist, "type_prefix": prefix, "vehicles": int(len(vehicle_ids)),
                "with_own_type": len(own), "from_distribution": int(len(vehicle_ids) - len(own)),
                "types_in_file": len(tf.type_ids),
                "types_not_in_scenario": sum(t.startswith(prefix) for t in set(tf.type_ids)) - len(own),
                "dt": dt, "frames": list(frames), "duration_s": duration,
                "section_m": list(section(sc.tracks.road)), "bin_s": bin_s, "seeds": seeds,
                "lane_speed": lane_speed if lane_speed is not None else sc.network.lane_speed,
                "lane_speed_from": limit_from, "downstream": downstream,
                "command": command}
        result = {"info": info, "models": metrics, "goal": goal(metrics), "runs": runs}
        (tmp / "metrics.json").write_text(json.dumps(result, indent=1, sort_keys=False) + "\n",
                                          encoding="utf-8")
        write_page(tmp, result, rec, cdfs)
    return result


def summarise(runs: Mapping[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """Per model and metric: mean, min and max of KS and Wasserstein over its seeds."""
    out: dict[str, Any] = {}
    for model, rs in runs.items():
        out[model] = {"seeds": len(rs), "collisions": [r["collisions"] for r in rs],
                      "collisions_at_insertion": [r["collisions_at_insertion"] for r in rs],
                      "emergency_braking": [r["emergency_braking"] for r in rs],
                      "departure_above_desired": [r["departure_above_desired"] for r in rs],
                      "no_admissible_type": [r["no_admissible_type"] for r in rs]}
        for k in METRICS:
            row = {}
            for dname in ("ks", "wasserstein"):
                vals = [r["distances"][k][dname] for r in rs if r["distances"][k][dname] is not None]
                row[dname] = ({"mean": float(np.mean(vals)), "min": float(np.min(vals)),
                               "max": float(np.max(vals))} if vals else None)
            out[model][k] = row
        lc = [r["distances"]["lane_changes"]["total_simulated"] for r in rs]
        out[model]["lane_changes_total"] = lc
    return out


def goal(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """The issue's goal, per metric and distance: per-driver <= GOAL_RATIO x sumo-default."""
    res: dict[str, Any] = {"ratio": GOAL_RATIO, "checks": {}}
    ok = True
    for k in GOAL_METRICS:
        for dname in ("ks", "wasserstein"):
            ours = (metrics.get("per-driver", {}).get(k) or {}).get(dname)
            ref = (metrics.get("sumo-default", {}).get(k) or {}).get(dname)
            if not ours or not ref:
                res["checks"][f"{k}.{dname}"] = None
                ok = False
                continue
            r = ours["mean"] / ref["mean"] if ref["mean"] > 0 else float("inf")
            res["checks"][f"{k}.{dname}"] = {"ours": ours["mean"], "sumo_default": ref["mean"],
                                             "ratio": r, "met": bool(r <= GOAL_RATIO)}
            ok &= r <= GOAL_RATIO
    res["met"] = bool(ok)
    return res


# ----------------------------------------------------------------------------- the page
# Generated, never edited by hand; figures on their own Agg canvases
# (:func:`sumo_pf.evaluation.plots.new_figure`), like the benchmark's.
_COLOURS = {"recorded": "black", "per-driver": "tab:blue", "distribution": "tab:cyan",
            "population": "tab:green", "sumo-default": "tab:red", "idm-default": "tab:orange"}


def _plots():
    """matplotlib is imported only when a page is drawn (the module stays light)."""
    from sumo_pf.evaluation import plots

    return plots


def _style(name: str) -> dict[str, Any]:
    return {"color": _COLOURS.get(name, "grey"), "lw": 2.2 if name in ("recorded", "per-driver") else 1.3,
            "ls": "-" if name in ("recorded", "per-driver", "distribution") else "--"}


def _ecdf(ax: Any, x: np.ndarray, label: str, clip: float | None = None) -> None:
    x = np.sort(np.asarray(x, float)[np.isfinite(x)])
    if clip is not None:
        x = x[x <= clip]
    if len(x):
        ax.step(x, np.arange(1, len(x) + 1) / len(x), where="post", label=label, **_style(label))


def fig_distributions(rec: Measures, sims: Mapping[str, Measures], path: Path) -> None:
    """Empirical CDFs of speed, time headway, space gap and travel time."""
    fig = _plots().new_figure(figsize=(11, 7.2), constrained_layout=True)
    axes = fig.subplots(2, 2).ravel()
    clips = {"headway": 8.0, "gap": 80.0}
    for ax, key in zip(axes, ("speed", "headway", "gap", "travel_time")):
        _ecdf(ax, rec.samples[key], "recorded", clips.get(key))
        for m, s in sims.items():
            _ecdf(ax, s.samples[key], m, clips.get(key))
        text, unit = METRICS[key]
        ax.set(xlabel=f"{text} ({unit})" + (f", up to {clips[key]:g}" if key in clips else ""),
               ylabel="cumulative fraction")
        ax.grid(alpha=0.3)
        if not len(rec.samples[key]):
            ax.text(0.5, 0.5, "no vehicle crossed the section", transform=ax.transAxes, ha="center")
    axes[0].legend(fontsize=8)
    fig.savefig(path, dpi=72, metadata=_plots()._META)


def fig_per_lane(rec: Measures, sims: Mapping[str, Measures], path: Path) -> None:
    """Time-headway CDF per lane: recorded, our per-driver types and SUMO's default."""
    lanes = sorted(rec.per_lane["headway"])
    n = max(1, len(lanes))
    cols = min(4, n)
    rows = int(np.ceil(n / cols))
    fig = _plots().new_figure(figsize=(3.0 * cols, 2.6 * rows), constrained_layout=True)
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    for ax, lane in zip(axes, lanes):
        _ecdf(ax, rec.per_lane["headway"][lane], "recorded", 8.0)
        for m in ("per-driver", "sumo-default"):
            if m in sims:
                _ecdf(ax, sims[m].per_lane["headway"].get(lane, np.zeros(0)), m, 8.0)
        ax.set(title=f"lane {lane} (0 = rightmost)", xlabel="time headway (s)")
        ax.grid(alpha=0.3)
    for ax in axes[len(lanes):]:
        ax.set_visible(False)
    seen: dict[str, Any] = {}  # one legend for all lanes (a lane may lack a line)
    for ax in axes[:len(lanes)]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(lab, h)
    fig.legend(list(seen.values()), list(seen), fontsize=7, loc="outside lower center", ncol=3)
    fig.savefig(path, dpi=72, metadata=_plots()._META)


def fig_fundamental(rec: Measures, sims: Mapping[str, Measures], bin_s: float, path: Path) -> None:
    """Flow against density per time bin (the fundamental diagram), and both over time."""
    fig = _plots().new_figure(figsize=(12, 3.8), constrained_layout=True)
    ax0, ax1, ax2 = fig.subplots(1, 3)
    t = (np.arange(len(rec.series["flow"])) + 0.5) * bin_s
    for name, m in [("recorded", rec), *sims.items()]:
        st = _style(name)
        ax0.plot(m.series["density"], m.series["flow"], "o", ms=4 if name == "recorded" else 3,
                 color=st["color"], label=name)
        ax1.plot(t, m.series["flow"], **st, label=name)
        ax2.plot(t, m.series["density"], **st, label=name)
    ax0.set(xlabel="density (veh/km, all lanes)", ylabel="flow (veh/h, all lanes)",
            title=f"fundamental diagram, {bin_s:g} s bins")
    ax1.set(xlabel="time from the scenario start (s)", ylabel="flow (veh/h)")
    ax2.set(xlabel="time from the scenario start (s)", ylabel="density (veh/km)")
    for ax in (ax0, ax1, ax2):
        ax.grid(alpha=0.3)
    ax0.legend(fontsize=7)
    fig.savefig(path, dpi=72, metadata=_plots()._META)


def fig_lane_changes(result: Mapping[str, Any], path: Path) -> None:
    """Total lane changes in the section: recorded and per study (mean over seeds)."""
    models = [m for m in MODELS if m in result["models"]]
    first = result["runs"][models[0]][0]["distances"]["lane_changes"]
    vals = [first["total_recorded"]] + [float(np.mean(result["models"][m]["lane_changes_total"]))
                                        for m in models]
    names = ["recorded", *models]
    fig = _plots().new_figure(figsize=(6.5, 3.2), constrained_layout=True)
    ax = fig.subplots()
    ax.bar(names, vals, color=[_COLOURS.get(n, "grey") for n in names])
    ax.set(ylabel="lane changes in the section")
    ax.tick_params(axis="x", labelsize=8, rotation=15)
    ax.grid(alpha=0.3, axis="y")
    fig.savefig(path, dpi=72, metadata=_plots()._META)


def _cell(d: Mapping[str, Any] | None, nd: int) -> str:
    if not d:
        return "n/a"
    if abs(d["max"] - d["min"]) < 10 ** -(nd + 1):
        return f"{d['mean']:.{nd}f}"
    return f"{d['mean']:.{nd}f} [{d['min']:.{nd}f}, {d['max']:.{nd}f}]"


def distance_table(result: Mapping[str, Any], dname: str) -> str:
    models = [m for m in MODELS if m in result["models"]]
    head = "| quantity | " + " | ".join(models) + " |\n|---|" + "---|" * len(models) + "\n"
    lines = []
    for k, (text, unit) in METRICS.items():
        unit_txt = f" ({unit})" if dname == "wasserstein" and unit != "1" else ""
        cells = [_cell(result["models"][m][k][dname], 3 if dname == "ks" else 2) for m in models]
        lines.append(f"| {text}{unit_txt} | " + " | ".join(cells) + " |")
    return head + "\n".join(lines) + "\n"


def per_lane_table(result: Mapping[str, Any], key: str) -> str:
    """KS per lane (first seed of each model)."""
    models = [m for m in MODELS if m in result["models"]]
    lanes = sorted(result["runs"][models[0]][0]["distances"][f"{key}_per_lane"], key=int)
    head = "| lane | n recorded | " + " | ".join(models) + " |\n|---|---|" + "---|" * len(models) + "\n"
    lines = []
    for lane in lanes:
        d0 = result["runs"][models[0]][0]["distances"][f"{key}_per_lane"][lane]
        cells = []
        for m in models:
            ks = result["runs"][m][0]["distances"][f"{key}_per_lane"][lane]["ks"]
            cells.append("n/a" if ks is None else f"{ks:.3f}")
        lines.append(f"| {lane} | {d0['n_recorded']} | " + " | ".join(cells) + " |")
    return head + "\n".join(lines) + "\n"


def markdown(result: Mapping[str, Any], figs: list[tuple[str, str]]) -> str:
    from sumo_pf._version import __version__

    info, g = result["info"], result["goal"]
    models = [m for m in MODELS if m in result["models"]]
    out = [f"# Does the calibrated SUMO study reproduce the recording? {info['scenario']}\n",
           "Generated by `sumo-pf validate` (sumo-pf " + __version__ + "); do not edit by hand.",
           f"Command: `{info['command']}`\n" if info.get("command") else "",
           f"Every recorded vehicle ({info['vehicles']}) departs at its first recorded frame, "
           "lane, position and speed; SUMO drives it from then on with the type of the study. "
           f"{info['with_own_type']} vehicles have their own type in the type file; "
           f"**{info['from_distribution']} do not and draw from the distribution** "
           f"({info['distribution']}). {info['types_not_in_scenario']} type(s) of the file name "
           "no vehicle of this scenario.\n",
           f"Measured inside the recorded section s = {info['section_m'][0]:.1f} .. "
           f"{info['section_m'][1]:.1f} m over {info['duration_s']:.1f} s (step {info['dt']:g} s, "
           f"lane speed limit {info['lane_speed']:g} m/s, {info['lane_speed_from']}); flow and density in "
           f"{info['bin_s']:g} s bins; random studies over seeds {', '.join(map(str, info['seeds']))} "
           "(mean [min, max]).\n",
           ("Downstream boundary (`--downstream recorded`): a vehicle past the section's end "
            "is out of the camera's view and stands in for the traffic ahead of it; SUMO holds it "
            "(`vehicle.setSpeed`, its safe-speed checks kept) at the recorded speed of the "
            "vehicle that was leaving the section in its lane at that frame, so the front of "
            "every study meets the congestion the recording's front met.\n"
            if info.get("downstream") == "recorded" else
            "Downstream boundary (`--downstream open`): free road beyond the section's end.\n"),
           "## The studies\n"]
    out += [f"- **{m}**: {MODEL_TEXT[m]}" for m in models]
    out.append("\n## Kolmogorov-Smirnov statistic (0 = same distribution, 1 = disjoint)\n")
    out.append(distance_table(result, "ks"))
    out.append("## Wasserstein-1 distance (in the quantity's unit)\n")
    out.append(distance_table(result, "wasserstein"))
    out.append(f"## Goal: our per-driver types at most {GOAL_RATIO:g} x SUMO default's distance\n")
    out.append("| distance | ours | SUMO default | ratio | met |\n|---|---|---|---|---|")
    for name, c in g["checks"].items():
        out.append(f"| {name} | n/a | n/a | n/a | no |" if c is None else
                   f"| {name} | {c['ours']:.3f} | {c['sumo_default']:.3f} | {c['ratio']:.2f} | "
                   f"{'yes' if c['met'] else 'no'} |")
    out.append(f"\nGoal {'met' if g['met'] else 'NOT met'} on this scene.\n")
    out.append("## Per lane (KS, first seed)\n")
    out.append("Time headway:\n")
    out.append(per_lane_table(result, "headway"))
    out.append("Space gap:\n")
    out.append(per_lane_table(result, "gap"))
    out.append("## Events in SUMO\n")
    out.append("Per seed. *Fast departures*: vehicles whose recorded speed is above their type's "
               "top speed (SUMO warns, departs them at the recorded speed and brakes them to it "
               "at once); a draw from the distribution only picks types that admit the vehicle's "
               "recorded speed, *no admissible type*: vehicles for which none did (given the "
               "fastest).\n")
    out.append("*At insertion*: collisions SUMO reports when a vehicle is inserted at its recorded "
               "place into simulated traffic that has moved over it (a queue grown past it).\n")
    out.append("| study | collisions (distinct pairs) | of them at insertion | emergency braking warnings | fast departures | no admissible type | lane changes |\n|---|---|---|---|---|---|---|")
    for m in models:
        r = result["models"][m]
        out.append(f"| {m} | {', '.join(map(str, r['collisions']))} | "
                   f"{', '.join(map(str, r['collisions_at_insertion']))} | "
                   f"{', '.join(map(str, r['emergency_braking']))} | "
                   f"{', '.join(map(str, r['departure_above_desired']))} | "
                   f"{', '.join(map(str, r['no_admissible_type']))} | "
                   f"{', '.join(map(str, r['lane_changes_total']))} |")
    out.append("")
    for title, name in figs:
        out.append(f"## {title}\n\n![{title}]({name})\n")
    out.append("## Re-running a study in plain SUMO\n")
    out.append("The studies' files are in `study/` (one route file per seed where the "
               "distribution is drawn): `sumo -n NET -a TYPES -r study/MODEL.rou.xml "
               f"--step-length {info['dt']:g} --step-method.ballistic true --lanechange.overtake-right "
               "true --default.speeddev 0 --collision.action warn --collision.mingap-factor 0 "
               "--time-to-teleport -1 --ignore-route-errors true` with TYPES "
               "the type file (per-driver, distribution) or `study/MODEL.add.xml`"
               + ("." if info["lane_speed_from"] == "the scenario network's" else
                  f"; the lanes' limit was set to {info['lane_speed']:g} m/s at the start "
                  "(libsumo `lane.setMaxSpeed`): set it in the network for a plain-sumo run.")
               + (" The recorded downstream boundary needs TraCI (`vehicle.setSpeed` each step); "
                  "a plain-sumo run of these files is the `--downstream open` study."
                  if info.get("downstream") == "recorded" else "")
               + "\n")
    return "\n".join(out)


def write_page(tmp: Path, result: Mapping[str, Any], rec: Measures,
               sims: Mapping[str, Measures]) -> None:
    """REPORT.md and its figures into ``tmp`` (the caller's atomic folder)."""
    figs = [("Distributions (speed, time headway, space gap, travel time)", "fig_distributions.png"),
            ("Time headway per lane", "fig_headway_lanes.png"),
            ("Fundamental diagram, flow and density over time", "fig_fundamental.png"),
            ("Lane changes", "fig_lane_changes.png")]
    fig_distributions(rec, sims, tmp / figs[0][1])
    fig_per_lane(rec, sims, tmp / figs[1][1])
    fig_fundamental(rec, sims, result["info"]["bin_s"], tmp / figs[2][1])
    fig_lane_changes(result, tmp / figs[3][1])
    (tmp / "REPORT.md").write_text(markdown(result, figs), encoding="utf-8")
