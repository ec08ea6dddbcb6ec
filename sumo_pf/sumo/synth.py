"""Recordings with known drivers: a SUMO simulation of a straight multi-lane road in which
every vehicle has its own stochastic IDM (``sumo-pf synth``).

Why SUMO and not the numpy twin alone: lane changes (LC2013), insertion and the traffic a
vehicle meets come from SUMO; the car following is the project's one IDM
(:mod:`sumo_pf.models.idm`) with the stochastic IDM's noise. SUMO's IDM has no noise term,
so every step, for every vehicle on the road, the acceleration is computed here from
SUMO's state (speed, ``getLeader`` gap + minGap = bumper-to-bumper gap, the leader's
speed at the start of the step): ``a = clamp(a_IDM(theta_i) + sigma_i z)``, ``z ~ N(0, 1)``
drawn in the order of SUMO's vehicle list, ``clamp`` = SUMO's own clamps
(:func:`sumo_pf.models.idm.clamp_accel`), and realised exactly with ``setSpeed(v + a dt)``
in speed mode 0 (ballistic update). Each vehicle's vType carries its true IDM parameters
(written by :func:`sumo_pf.sumo.vtypes.vtype_element`), so LC2013's lane-change decisions
use the same driver; lane changes are instantaneous (no sublane model). LC2013's own
parameters are lcSpeedGain 5, lcKeepRight 0.5 for every vehicle (:data:`LC_FIXED`) unless
``SynthSpec.lc_params`` draws some of them per driver (more, and more varied, lane changes). Vehicles enter
``LEAD_IN`` m upstream of the recorded section [0, length] and are recorded while their
front bumper is in it, after a warm-up that fills the road. Measurement noise (Gaussian,
``meas_std`` on s, ``meas_std_d`` on d) is added to the recorded positions; speeds and
accelerations are written as simulated.

The population (one independent draw per vehicle, from ``seed``) is :data:`POPULATION`;
the truth table lists every recorded vehicle with its parameters.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sumo_pf.data.tracks import NO_LEADER, Tracks, TracksMeta, lane_road, normalise
from sumo_pf.models import idm

#: the drivers' population: uniform ranges per parameter (SI), independent draws
POPULATION: dict[str, tuple[float, float]] = {
    "v_des": (24.0, 34.0), "tau": (0.8, 1.8), "d_min": (1.5, 3.5),
    "a_max": (0.8, 2.0), "b_pref": (1.2, 2.5), "sigma": (0.1, 0.4)}
#: share of trucks (length 10-14 m, width 2.5 m; the same driver population)
TRUCK_SHARE = 0.05
#: metres of road before the recorded section where vehicles are inserted (and after it)
LEAD_IN = 150.0
#: a vehicle's maxSpeed is its v_des + this (m/s): insertion at the highest safe speed
#: ("max") then never starts far above the driver's desired speed
MAX_SPEED_MARGIN = 3.0
#: 12 ft lanes, as NGSIM's freeways
LANE_WIDTH = 3.6576
#: the LC2013 parameters every vehicle has unless ``SynthSpec.lc_params`` draws them
LC_FIXED: dict[str, float] = {"lcSpeedGain": 5.0, "lcKeepRight": 0.5}
#: LC2013 parameters ``SynthSpec.lc_params`` may draw (SUMO's names)
LC_NAMES = ("lcStrategic", "lcCooperative", "lcSpeedGain", "lcKeepRight", "lcAssertive",
            "lcSpeedGainLookahead", "lcImpatience", "lcTimeToImpatience")


@dataclass(frozen=True)
class SynthSpec:
    """What decides a synthetic recording (with the seed, its bytes)."""

    lanes: int = 5
    length: float = 640.0  # m of recorded road
    duration: float = 900.0  # s recorded
    flow: float = 1800.0  # veh/h per lane offered at the entrance
    dt: float = 0.1
    seed: int = 0
    meas_std: float = 0.3  # m, noise on the recorded s
    meas_std_d: float = 0.15  # m, noise on the recorded d
    lead_out: float = 0.0  # m of road after the recorded section (traffic not in the file)
    #: driver memory: each vehicle's deviation e' = r e + sqrt(1 - r^2) sigma z, r = rho^dt,
    #: rho ~ U(lo, hi) per vehicle (correlation over 1 s); (0, 0) = i.i.d. noise, the same bits
    rho: tuple[float, float] = (0.0, 0.0)
    #: per-driver LC2013 parameters: ((name, lo, hi), ...), each U(lo, hi) per vehicle from
    #: its own stream; a name not listed keeps :data:`LC_FIXED`. () = every vehicle has
    #: LC_FIXED (the same bits as before the option)
    lc_params: tuple[tuple[str, float, float], ...] = ()

    @property
    def warmup(self) -> float:
        """s simulated before recording starts: the time to drive the road at 20 m/s."""
        return math.ceil((LEAD_IN + self.length) / 20.0)


def road(spec: SynthSpec) -> Any:
    """The recorded section as a Road (lane 0 rightmost, d = 0 at the left edge)."""
    w = LANE_WIDTH
    n = spec.lanes
    return lane_road([(i, -(n - i) * w, -(n - 1 - i) * w) for i in range(n)], 0.0,
                     float(spec.length), name="synthetic straight road")


def draw_vehicles(spec: SynthSpec) -> pd.DataFrame:
    """Departure times (Poisson arrivals at ``lanes x flow``), sizes and IDM parameters."""
    rng = np.random.default_rng([spec.seed, 1])
    horizon = spec.warmup + spec.duration
    rate = spec.lanes * spec.flow / 3600.0
    n = int(rng.poisson(rate * horizon * 1.2)) + 10
    depart = np.cumsum(rng.exponential(1.0 / rate, n))
    depart = depart[depart < horizon]
    depart = np.round(depart / spec.dt) * spec.dt
    n = len(depart)
    out = pd.DataFrame({"vehicle_id": np.arange(1, n + 1, dtype=np.int64), "depart": depart})
    for p, (lo, hi) in POPULATION.items():
        out[p] = rng.uniform(lo, hi, n)
    truck = rng.random(n) < TRUCK_SHARE
    out["vclass"] = np.where(truck, "truck", "passenger")
    out["length"] = np.where(truck, rng.uniform(10.0, 14.0, n), rng.uniform(4.0, 5.2, n))
    out["width"] = np.where(truck, 2.5, rng.uniform(1.7, 2.0, n))
    lo, hi = spec.rho
    if hi > 0:  # its own stream, and no column without memory: the same bytes as before
        out["rho"] = np.random.default_rng([spec.seed, 4]).uniform(lo, hi, n)
    if spec.lc_params:  # its own stream again
        lc_rng = np.random.default_rng([spec.seed, 5])
        for name, a, b in spec.lc_params:
            out[name] = lc_rng.uniform(a, b, n)
    return out


def check_spec(spec: SynthSpec) -> None:
    """Refuse lane-change options SUMO would not take (one line, naming the option)."""
    from sumo_pf.errors import InputError

    for item in spec.lc_params:
        if len(item) != 3 or item[0] not in LC_NAMES or not (0.0 <= item[1] <= item[2]):
            raise InputError(f"lc_params: expected (name, lo, hi) with name one of "
                             f"{', '.join(LC_NAMES)} and 0 <= lo <= hi, got {item!r}")


def _files(spec: SynthSpec, veh: pd.DataFrame, folder: Path) -> tuple[Path, Path]:
    """The network and a routes file with the route and a vType per vehicle (the vehicles
    themselves are inserted by :func:`_insert`)."""
    from lxml import etree

    from sumo_pf.sumo.network import write_network
    from sumo_pf.sumo.vtypes import vtype_element

    net = folder / "synth.net.xml"
    whole = road(spec)
    whole = lane_road([(l.index, l.d_right, l.d_left) for l in whole.lanes], -LEAD_IN,
                      spec.length + spec.lead_out, name=whole.name)
    write_network(whole, net, lead=0.0)
    root = etree.Element("routes")
    etree.SubElement(root, "route", {"id": "r0", "edges": "road"})
    drawn = [name for name, _, _ in spec.lc_params]
    for r in veh.itertuples(index=False):
        lc = {k: f"{v:g}" for k, v in LC_FIXED.items()}
        lc.update({k: f"{getattr(r, k):.6f}" for k in drawn})
        vtype_element(root, f"t{r.vehicle_id}", {p: getattr(r, p) for p in idm.PARAM_NAMES},
                      spec.dt, r.length, r.width, vclass=r.vclass,
                      extra={"laneChangeModel": "LC2013", **lc,
                             "maxSpeed": f"{r.v_des + MAX_SPEED_MARGIN:.6f}"})
    rou = folder / "synth.rou.xml"
    rou.write_text(etree.tostring(root, pretty_print=True, encoding="unicode"), encoding="utf-8")
    return net, rou


def _simulate(spec: SynthSpec, veh: pd.DataFrame, folder: str) -> dict[str, np.ndarray]:
    """The SUMO run (in the isolated child): recorded true states as flat arrays."""
    import libsumo as ls

    from sumo_pf.sumo.session import base_options, start_captured

    net, rou = _files(spec, veh, Path(folder))
    start_captured(ls, ["sumo", "-n", str(net), "-r", str(rou), "--no-warnings", "true",
                        "--error-log", str(Path(folder) / "sumo.log"),
                        "--insertion-checks", "collision", *base_options(spec.dt, seed=spec.seed)])
    try:
        return _loop(spec, veh, ls)
    finally:
        ls.close()


def _insert(ls: Any, queue: list[tuple[int, float]], t: float, lanes: int,
            par: dict[str, np.ndarray]) -> None:
    """Insert the vehicles whose departure time has come, first come first served, each at
    the start of the lane with the most room, at its leader's speed (at most its v_des),
    if the room exceeds the driver's own equilibrium gap ``d_min + tau v`` (else it waits,
    as at a real entrance). Why not SUMO's own insertion: its safe-speed insertion inserts
    slowly into the gaps and caps the flow at ~1000 veh/h per lane, far below the IDM
    drivers' capacity."""
    V = ls.vehicle
    while queue and queue[-1][1] <= t + 1e-9:
        vid, _ = queue[-1]
        best = None
        for lane in range(lanes):
            on = ls.lane.getLastStepVehicleIDs(f"road_{lane}")
            if on:
                last = on[0]
                back = V.getLanePosition(last) - V.getLength(last)
                v_in = min(V.getSpeed(last), par["v_des"][vid])
            else:
                back, v_in = np.inf, par["v_des"][vid]
            room = back - (par["d_min"][vid] + par["tau"][vid] * v_in) - ls.vehicletype.getLength(f"t{vid}")
            if room >= 0 and (best is None or room > best[0]):
                best = (room, lane, v_in)
        if best is None:
            return
        queue.pop()
        length = ls.vehicletype.getLength(f"t{vid}")
        V.add(str(vid), "r0", typeID=f"t{vid}", depart="now", departLane=str(best[1]),
              departPos=repr(float(length)), departSpeed=repr(float(best[2])))


def _loop(spec: SynthSpec, veh: pd.DataFrame, ls: Any) -> dict[str, np.ndarray]:
    rng = np.random.default_rng([spec.seed, 2])
    n = int(veh["vehicle_id"].max()) + 1
    par = {p: np.zeros(n) for p in (*idm.PARAM_NAMES, "sigma", "rho")}
    for p in par:
        if p in veh:
            par[p][veh["vehicle_id"].to_numpy()] = veh[p].to_numpy()
    V = ls.vehicle
    dt = spec.dt
    n_steps = int(round((spec.warmup + spec.duration) / dt))
    first_rec = int(round(spec.warmup / dt))
    rec: dict[str, list[np.ndarray]] = {k: [] for k in ("vehicle_id", "frame", "s", "d", "lane",
                                                        "v", "a", "leader_id")}
    controlled: set[str] = set()
    r_all = par["rho"] ** dt  # 0 ** dt = 0: i.i.d.
    q_all = np.sqrt(1.0 - r_all ** 2)
    dev = np.zeros(n)  # each driver's deviation from its IDM (AR(1) memory)
    queue = list(zip(veh["vehicle_id"].tolist(), veh["depart"].tolist()))[::-1]
    for k in range(n_steps):
        _insert(ls, queue, k * dt, spec.lanes, par)
        ls.simulationStep()
        ids = V.getIDList()
        if not ids:
            continue
        for vid in ls.simulation.getDepartedIDList():
            V.setSpeedMode(vid, 0)
            controlled.add(vid)
        m = len(ids)
        num = np.fromiter((int(x) for x in ids), np.int64, m)
        v = np.fromiter((V.getSpeed(x) for x in ids), float, m)
        speed = dict(zip(ids, v.tolist()))
        gap = np.full(m, np.inf)
        v_lead = np.zeros(m)
        lead = np.full(m, NO_LEADER, dtype=np.int64)
        for i, x in enumerate(ids):
            ld = V.getLeader(x, 250.0)
            if ld is not None and ld[0] in speed:
                gap[i] = ld[1] + par["d_min"][num[i]]
                v_lead[i] = speed[ld[0]]
                lead[i] = int(ld[0])
        if k + 1 >= first_rec:  # record the state at the end of step k
            pos = [V.getPosition(x) for x in ids]
            s = np.fromiter((p[0] for p in pos), float, m)
            inside = (s >= 0.0) & (s <= spec.length)
            if inside.any():
                sel = np.flatnonzero(inside)
                rec["vehicle_id"].append(num[sel])
                rec["frame"].append(np.full(len(sel), k + 1 - first_rec + 1, dtype=np.int64))
                rec["s"].append(s[sel])
                rec["d"].append(np.array([pos[i][1] for i in sel]))
                rec["lane"].append(np.array([V.getLaneIndex(ids[i]) for i in sel], dtype=np.int64))
                rec["v"].append(v[sel])
                rec["a"].append(np.array([V.getAcceleration(ids[i]) for i in sel]))
                rec["leader_id"].append(lead[sel])
        p = idm.IDMParams(**{q: par[q][num] for q in idm.PARAM_NAMES})
        dev[num] = r_all[num] * dev[num] + q_all[num] * (par["sigma"][num] * rng.standard_normal(m))
        a = idm.idm_accel(v, gap, v_lead, p) + dev[num]
        a = idm.clamp_accel(a, v, dt, p)
        v_next = np.maximum(0.0, v + a * dt)
        for x, vn in zip(ids, v_next.tolist()):
            if x in controlled:
                V.setSpeed(x, vn)
    return {k: (np.concatenate(x) if x else np.zeros(0)) for k, x in rec.items()}


def simulate(spec: SynthSpec) -> tuple[Tracks, pd.DataFrame]:
    """(the recording as a Tracks table with measurement noise, the truth table: one row
    per recorded vehicle). SUMO runs in a child process (:func:`run_isolated`)."""
    import tempfile

    from sumo_pf.sumo.isolation import run_isolated

    check_spec(spec)
    veh = draw_vehicles(spec)
    with tempfile.TemporaryDirectory(prefix="sumo-pf-synth-") as tmp:
        arrays = run_isolated(_simulate, spec, veh, tmp)
    df = pd.DataFrame(arrays)
    info = veh.set_index("vehicle_id")
    df["length"] = info["length"].reindex(df["vehicle_id"]).to_numpy()
    df["width"] = info["width"].reindex(df["vehicle_id"]).to_numpy()
    df["vclass"] = info["vclass"].reindex(df["vehicle_id"]).to_numpy()
    df["time"] = df["frame"] * spec.dt
    df["source_id"] = df["vehicle_id"]
    df["source_lane"] = df["lane"]
    # a leader counts only while it is recorded too (as in a camera's view)
    key = pd.MultiIndex.from_arrays([df["vehicle_id"].to_numpy(), df["frame"].to_numpy()])
    seen = pd.MultiIndex.from_arrays([df["leader_id"].to_numpy(), df["frame"].to_numpy()]).isin(key)
    df.loc[~seen, "leader_id"] = NO_LEADER
    rng = np.random.default_rng([spec.seed, 3])
    df = df.sort_values(["vehicle_id", "frame"], kind="stable").reset_index(drop=True)
    df["s"] = df["s"] + spec.meas_std * rng.standard_normal(len(df))
    df["d"] = df["d"] + spec.meas_std_d * rng.standard_normal(len(df))
    meta = TracksMeta(dt=spec.dt, dataset="synthetic", location="synthetic",
                      notes=(f"sumo-pf synth {asdict(spec)}",))
    tracks = Tracks(df=normalise(df), meta=meta, road=road(spec))
    span = df.groupby("vehicle_id").agg(first_frame=("frame", "min"), last_frame=("frame", "max"),
                                       n_frames=("frame", "size"),
                                       lane_changes=("lane", lambda x: int((np.diff(x.to_numpy()) != 0).sum())))
    truth = veh.set_index("vehicle_id").join(span, how="inner").reset_index()
    truth["meas_std"] = spec.meas_std
    return tracks, truth


def truth_header(spec: SynthSpec, fmt: str, quirks: bool) -> str:
    """The ``# ...`` lines at the top of truth.csv: the population and the settings."""
    pop = ", ".join(f"{p} ~ U({lo:g}, {hi:g})" for p, (lo, hi) in POPULATION.items())
    return (f"# sumo-pf synth: {asdict(spec)} format={fmt} quirks={quirks}\n"
            f"# population (independent per vehicle): {pop}; delta 4; trucks {TRUCK_SHARE:g} "
            "(length U(10, 14) m, width 2.5 m), cars length U(4, 5.2) m, width U(1.7, 2) m\n"
            "# acceleration: a = SUMO clamps of (a_IDM + sigma z), z ~ N(0,1) per vehicle and "
            f"step; measurement noise N(0, {spec.meas_std:g} m) on s, N(0, {spec.meas_std_d:g} m) on d; "
            "v and a as simulated\n"
            "# read_id: the vehicle_id sumo-pf's reader gives this vehicle; file_id: its id in "
            "the file (they differ where ids are reused)\n")
