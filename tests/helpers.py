"""What several test modules share: paths, synthetic drivers with known parameters, a
synthetic highD recording, a bare libsumo run of one IDM follower, and constructed scenes.

Why one module: test modules importing each other (a helper defined in one test file and
imported by another) tie unrelated tests together; everything shared lives here.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from sumo_pf.data.tracks import COLUMNS, Road, Tracks, TracksMeta, infer_leaders, lane_road, normalise
from sumo_pf.estimation.pf import observations
from sumo_pf.models import idm
from sumo_pf.scenario.folder import Scenario
from sumo_pf.sumo.network import EDGE_ID, write_network

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures"
#: the real data beside the project root (see ../shared/data/SOURCES.md); overridable.
SHARED_DATA = Path(os.environ.get("SUMO_PF_SHARED_DATA", ROOT.parent / "shared" / "data"))
#: the converted real sample that ships with the repository
SAMPLE = ROOT / "scenarios" / "i80-sample"


# --------------------------------------------------------------------------- synthetic drivers
# Drivers with KNOWN parameters behind REAL recorded leaders (NGSIM I-80 pairs). The follower
# is generated with the stochastic IDM of sumo_pf.models.idm (SUMO's ballistic update and
# SUMO's clamps of the noisy acceleration: a <= a_max, the v_des cap, emergency braking, no
# reversing), starting from the recorded follower's initial gap and speed; NGSIM-like position
# noise is then added and the speed re-derived from the noisy positions, as NGSIM's are.
FT = 0.3048
PAIRS = Path("cf_pairs") / "i80_teryzh" / "train"

#: the box the true parameters are drawn from (inside the default mode's prior bounds)
TRUTH_BOX: dict[str, tuple[float, float]] = {
    "v_des": (14.0, 30.0), "tau": (0.8, 2.0), "d_min": (1.0, 4.0),
    "a_max": (0.8, 2.5), "b_pref": (1.0, 3.0), "sigma": (0.1, 0.5),
}


def load_leaders(shared_data: Path, n: int, n_frames: int) -> list[dict[str, np.ndarray]]:
    """``n`` distinct real leader trajectories (m, m/s) of ``n_frames`` frames at 10 Hz,
    with the recorded follower's initial state. Duplicated files are skipped."""
    out, seen = [], set()
    for f in sorted((shared_data / PAIRS).glob("*.csv")):
        d = pd.read_csv(f)
        if len(d) < n_frames:
            continue
        key = (round(float(d["x_leader"].iloc[0]), 3), round(float(d["t"].iloc[0]), 1))
        if key in seen:
            continue
        seen.add(key)
        d = d.iloc[:n_frames]
        out.append({"s": d["x_leader"].to_numpy() * FT, "v": d["v_leader"].to_numpy() * FT,
                    "length": float(d["leader_length"].iloc[0]) * FT,
                    "s0": float(d["x_follower"].iloc[0]) * FT,
                    "v0": float(d["v_follower"].iloc[0]) * FT, "name": f.name})
        if len(out) == n:
            break
    return out


def draw_truth(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {k: rng.uniform(lo, hi, n) for k, (lo, hi) in TRUTH_BOX.items()}


def simulate(leaders: list[dict[str, np.ndarray]], truth: dict[str, np.ndarray], dt: float,
             rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """True follower positions and speeds (V, T), all drivers at once."""
    ls = np.stack([l["s"] for l in leaders])
    lv = np.stack([l["v"] for l in leaders])
    ll = np.array([l["length"] for l in leaders])
    V, T = ls.shape
    p = idm.IDMParams(**{k: truth[k] for k in idm.PARAM_NAMES})
    x = np.empty((V, T))
    v = np.empty((V, T))
    x[:, 0] = [l["s0"] for l in leaders]
    v[:, 0] = [l["v0"] for l in leaders]
    for t in range(T - 1):
        gap = ls[:, t] - ll - x[:, t]
        a = idm.idm_accel(v[:, t], gap, lv[:, t], p) + truth["sigma"] * rng.standard_normal(V)
        a = idm.clamp_accel(a, v[:, t], dt, p)  # SUMO's clamps: a_max, v_des cap, -9, v' >= 0
        x[:, t + 1], v[:, t + 1] = idm.step(x[:, t], v[:, t], a, dt)
    return x, v


def observe(leaders: list[dict[str, np.ndarray]], x: np.ndarray, noise: np.ndarray | float,
            dt: float, rng: np.random.Generator) -> observations.Observations:
    """Noisy observations: positions + N(0, noise^2) (noise per driver), speed from the
    backward difference of the noisy positions, leader as recorded."""
    V, T = x.shape
    r = np.broadcast_to(np.asarray(noise, dtype=float), (V,))[:, None]
    s = x + r * rng.standard_normal(x.shape)
    v = np.empty_like(s)
    v[:, 1:] = np.diff(s, axis=1) / dt
    v[:, 0] = v[:, 1]
    v = np.maximum(v, 0.0)
    return observations.from_arrays(
        s, v, dt, lead_s=np.stack([l["s"] for l in leaders]),
        lead_v=np.stack([l["v"] for l in leaders]),
        lead_length=np.array([l["length"] for l in leaders])[:, None])


def recommended_drivers(leaders: list[dict[str, np.ndarray]], seed: int, dt: float,
                        v_des_prior: tuple[float, float], fixed: dict[str, float],
                        bounds: dict[str, tuple[float, float]],
                        noise: tuple[float, float] = (0.1, 0.3)):
    """Drivers drawn from the recommended configuration's OWN prior: tau, d_min, sigma
    uniform on their bounds, a_max and b_pref at their fixed values, and v_des uniform on
    [v_ref + lo, v_ref + hi] CLIPPED to its bounds (the model's prior box; a clipped draw
    would put a point mass on the bound that no 90% interval can cover) where v_ref is the vehicle's mean OBSERVED speed over its first
    second. v_ref depends (weakly) on v_des, so the draw is iterated to a fixed point with
    the same random numbers (converges in a few rounds). Returns (truth, observations)."""
    g = np.random.default_rng(seed)
    u, truth, r = draw_recommended_truth(g, len(leaders), fixed, bounds, noise)
    sim_seed = int(g.integers(2**31))

    def observed(truth: dict[str, np.ndarray]):
        rs = np.random.default_rng(sim_seed)
        x, _ = simulate(leaders, truth, dt, rs)
        return observe(leaders, x, r, dt, rs)

    return truth, solve_v_des(leaders, truth, u, v_des_prior, bounds["v_des"], dt, observed)


def draw_recommended_truth(g: np.random.Generator, V: int, fixed: dict[str, float],
                           bounds: dict[str, tuple[float, float]], noise: tuple[float, float]):
    """(u, truth without v_des, position noise std per driver), drawn from ``g`` in a fixed
    order: u for v_des, then tau, d_min, sigma, then the noise std."""
    u = g.random(V)
    truth = {"tau": g.uniform(*bounds["tau"], V), "d_min": g.uniform(*bounds["d_min"], V),
             "sigma": g.uniform(*bounds["sigma"], V),
             "a_max": np.full(V, float(fixed["a_max"])), "b_pref": np.full(V, float(fixed["b_pref"]))}
    return u, truth, g.uniform(*noise, V)


def solve_v_des(leaders, truth: dict[str, np.ndarray], u: np.ndarray, v_des_prior: tuple[float, float],
                v_des_bounds: tuple[float, float], dt: float, observed):
    """Set ``truth["v_des"]`` = uniform ``u`` on [v_ref + lo, v_ref + hi] clipped to its
    bounds, where v_ref is the mean OBSERVED speed over the first second, iterating to a
    fixed point (``observed(truth)`` must reuse the same random numbers). Returns the
    observations of the final truth."""
    v_ref = np.array([l["v0"] for l in leaders])
    lo, hi = v_des_prior
    for _ in range(10):
        a, b = (np.clip(v_ref + e, *v_des_bounds) for e in (lo, hi))
        truth["v_des"] = a + u * (b - a)
        obs = observed(truth)
        new = np.nanmean(obs.v[:, : int(round(1.0 / dt))], axis=1)
        if np.allclose(new, v_ref, atol=1e-9, rtol=0.0):
            break
        v_ref = new
    return obs


# --------------------------------------------------------------------------- synthetic highD
# A small SYNTHETIC recording in the highD file layout (never real highD data: its licence
# forbids redistribution), written into a tmp folder at test time. Per lane a platoon follows
# Newell's rule (each follower repeats its leader's path TAU s later and DELTA m behind), so
# there is car following but never an overlap; the leader's speed oscillates gently. One car
# in direction 2 changes from the middle lane to the left lane. Both directions, 3 lanes each.
RATE = 25
ROAD_LENGTH = 400.0
UPPER = (8.5, 12.2, 15.9, 19.6)     # direction 1 (toward -x); leftmost lane at y 15.9..19.6
LOWER = (22.0, 25.7, 29.4, 33.1)    # direction 2 (toward +x); leftmost lane at y 22.0..25.7
UPPER_LANE_IDS = (2, 3, 4)          # highD numbers lanes from the top of the image
LOWER_LANE_IDS = (6, 7, 8)
TAU, DELTA = 1.2, 8.0
DURATION = 24.0
LC_START, LC_DURATION = 8.0, 4.0    # the lane change (direction 2, vehicle LC_VEHICLE)

TRACK_COLUMNS = ["frame", "id", "x", "y", "width", "height", "xVelocity", "yVelocity",
                 "xAcceleration", "yAcceleration", "frontSightDistance", "backSightDistance",
                 "dhw", "thw", "ttc", "precedingXVelocity", "precedingId", "followingId",
                 "leftPrecedingId", "leftAlongsideId", "leftFollowingId", "rightPrecedingId",
                 "rightAlongsideId", "rightFollowingId", "laneId"]


def _vehicles(n_vehicles: int, rng: np.random.Generator) -> list[dict]:
    """Vehicle plan: direction, lane (0 = top of that half), position in platoon, size."""
    plan = []
    for i in range(n_vehicles):
        direction = 1 + (i % 2)
        lane = (i // 2) % 3
        rank = i // 6
        truck = lane == (2 if direction == 2 else 0) and rank % 2 == 1  # trucks keep right
        plan.append(dict(direction=direction, lane=lane, rank=rank, truck=truck,
                         length=float(rng.uniform(14, 17) if truck else rng.uniform(4.2, 5.0)),
                         width=float(2.5 if truck else rng.uniform(1.7, 2.0))))
    return plan


def write_highd_recording(folder: str | Path, recording_id: int = 1, n_vehicles: int = 18,
                          seed: int = 0) -> Path:
    """Write ``NN_tracks.csv``, ``NN_tracksMeta.csv``, ``NN_recordingMeta.csv`` into
    ``folder``; return the tracks file. Vehicle ``LC_VEHICLE`` (if generated) changes lane."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    t = np.arange(int(DURATION * RATE)) / RATE
    plan = _vehicles(n_vehicles, rng)
    # lane leaders' driving-direction position u(t) (u = 0 at the entry of the image)
    base = {}
    for direction in (1, 2):
        for lane in range(3):
            v0 = (28.0 - 3.0 * lane if direction == 2 else 22.0 + 3.0 * lane) + rng.uniform(-1, 1)
            amp, om = rng.uniform(0.5, 1.5), rng.uniform(0.3, 0.6)
            v = v0 + amp * np.sin(om * t)
            a = amp * om * np.cos(om * t)
            u = 60.0 + v0 * t - amp / om * (np.cos(om * t) - 1)
            base[direction, lane] = (u, v, a)
    rows = []
    meta = []
    for vid, p in enumerate(plan, start=1):
        u0, v0, a0 = base[p["direction"], p["lane"]]
        lag = int(round(p["rank"] * TAU * RATE))
        changer = p["direction"] == 2 and p["lane"] == 1 and p["rank"] == 0
        if changer:  # drives like the left lane, half-way between its first two vehicles
            u0, v0, a0 = base[2, 0]
            lag = int(round(TAU / 2 * RATE))
        # follower repeats the leader's trajectory lag frames later, DELTA m (+ lengths) behind
        k = np.arange(len(t)) - lag
        idx = np.clip(k, 0, None)
        before = k < 0  # before the leader's first sample: constant speed backwards
        u = u0[idx] + np.where(before, v0[0] * k / RATE, 0.0) - (p["rank"] + 0.5 * changer) * (DELTA + 16.0)
        v, a = v0[idx], np.where(before, 0.0, a0[idx])
        marks = LOWER if p["direction"] == 2 else UPPER
        centre = (marks[p["lane"]] + marks[p["lane"] + 1]) / 2
        yc = np.full(len(t), centre)
        if changer:
            # lane change from the middle lane to the left lane (smaller y) with a cosine blend
            target = (marks[0] + marks[1]) / 2
            f = np.clip((t - LC_START) / LC_DURATION, 0, 1)
            yc = centre + (target - centre) * (1 - np.cos(np.pi * f)) / 2
        L, W = p["length"], p["width"]
        if p["direction"] == 2:
            x = u - L            # upper-left corner = rear edge
            xv, xa = v, a
        else:
            x = ROAD_LENGTH - u  # front edge is the left edge
            xv, xa = -v, -a
        y = yc - W / 2
        yv = np.gradient(yc, 1 / RATE)
        inside = (x >= 0) & (x + L <= ROAD_LENGTH)
        frames = np.flatnonzero(inside) + 1
        if len(frames) < 2:
            continue
        sel = inside
        lanes_ids = LOWER_LANE_IDS if p["direction"] == 2 else UPPER_LANE_IDS
        # laneId from the values as written (2 decimals), like highD's own labels
        yc_written = np.round(y[sel], 2) + round(W, 2) / 2
        # a centre exactly on a marking belongs to the lane on its right (as the reader does)
        lane_now = np.searchsorted(np.asarray(marks), yc_written,
                                   side="right" if p["direction"] == 2 else "left") - 1
        rows.append(pd.DataFrame({"frame": frames, "id": vid, "x": x[sel], "y": y[sel], "width": L,
                                  "height": W, "xVelocity": xv[sel], "yVelocity": yv[sel],
                                  "xAcceleration": xa[sel], "yAcceleration": 0.0,
                                  "laneId": np.asarray(lanes_ids)[np.clip(lane_now, 0, 2)],
                                  "direction": p["direction"], "u": u[sel]}))
        meta.append(dict(id=vid, width=L, height=W, initialFrame=frames[0], finalFrame=frames[-1],
                         numFrames=len(frames), **{"class": "Truck" if p["truck"] else "Car"},
                         drivingDirection=p["direction"],
                         traveledDistance=float(u[sel][-1] - u[sel][0]),
                         minXVelocity=float(np.abs(xv[sel]).min()), maxXVelocity=float(np.abs(xv[sel]).max()),
                         meanXVelocity=float(np.abs(xv[sel]).mean()), minDHW=-1, minTHW=-1, minTTC=-1,
                         numLaneChanges=int(len(np.unique(lane_now)) - 1)))
    tr = pd.concat(rows, ignore_index=True).sort_values(["frame", "id"], kind="stable")
    # precedingId: nearest vehicle ahead (larger u) in the same direction and laneId
    tr = tr.sort_values(["frame", "direction", "laneId", "u"], kind="stable").reset_index(drop=True)
    same = ((tr["frame"].shift(-1) == tr["frame"]) & (tr["laneId"].shift(-1) == tr["laneId"])).to_numpy()
    tr["precedingId"] = np.where(same, tr["id"].shift(-1).fillna(0), 0).astype(int)
    tr["followingId"] = np.where(np.roll(same, 1) & (np.arange(len(tr)) > 0), tr["id"].shift(1).fillna(0), 0).astype(int)
    tr["dhw"] = np.where(same, (tr["u"].shift(-1) - tr["u"]), 0.0)
    tr["thw"] = np.where(same, tr["dhw"] / np.abs(tr["xVelocity"]), 0.0)
    tr["ttc"] = -1.0
    tr["precedingXVelocity"] = np.where(same, tr["xVelocity"].shift(-1), 0.0)
    tr["frontSightDistance"] = np.where(tr["direction"] == 2, ROAD_LENGTH - tr["x"], tr["x"])
    tr["backSightDistance"] = ROAD_LENGTH - tr["frontSightDistance"] - tr["width"]
    for c in ("leftPrecedingId", "leftAlongsideId", "leftFollowingId", "rightPrecedingId",
              "rightAlongsideId", "rightFollowingId"):
        tr[c] = 0
    tr = tr.sort_values(["id", "frame"], kind="stable")
    nn = f"{recording_id:02d}"
    tracks_path = folder / f"{nn}_tracks.csv"
    tr[TRACK_COLUMNS].to_csv(tracks_path, index=False, float_format="%.2f")
    pd.DataFrame(meta).to_csv(folder / f"{nn}_tracksMeta.csv", index=False, float_format="%.2f")
    m = pd.DataFrame(meta)
    pd.DataFrame([dict(id=recording_id, frameRate=RATE, locationId=1, speedLimit=-1.0, month="09.2017",
                       weekDay="Tue", startTime="08:38", duration=DURATION,
                       totalDrivenDistance=float(m["traveledDistance"].sum()),
                       totalDrivenTime=float(m["numFrames"].sum() / RATE), numVehicles=len(m),
                       numCars=int((m["class"] == "Car").sum()), numTrucks=int((m["class"] == "Truck").sum()),
                       upperLaneMarkings=";".join(f"{v:.2f}" for v in UPPER),
                       lowerLaneMarkings=";".join(f"{v:.2f}" for v in LOWER))]).to_csv(
        folder / f"{nn}_recordingMeta.csv", index=False)
    return tracks_path


#: the vehicle id that changes lane (direction 2, middle lane, first of its platoon).
LC_VEHICLE = 4


# --------------------------------------------------------------------------- bare libsumo
LANE_WIDTH = 3.2
Y = -LANE_WIDTH / 2  # centre of the only lane (d < 0, see DESIGN.md)


def run_sumo(tmp_path: Path, dt: float, add_xml: str | Path, type_id: str, s0: float, v0: float,
             T: int, leader: tuple[np.ndarray, np.ndarray] | None = None,
             leader_length: float = 4.5, v_cap: float = np.inf) -> dict[str, np.ndarray]:
    """Drive ``type_id`` from (s0, v0) for T frames, behind ``leader`` = (s, v) replayed
    exactly, or on a free road. Returns SUMO's states per frame (index k = sim step k+1,
    since a vehicle added 'now' appears exactly at departPos after the next step). A start
    faster than the type's desiredMaxSpeed ``v_cap`` is inserted at ``v_cap`` and then set
    with setPreviousSpeed (SUMO refuses such a departSpeed)."""
    s_min = float(s0) if leader is None else float(min(s0, leader[0].min()))
    s_max = float(s0 + 80.0 * T * dt) if leader is None else float(leader[0].max())
    net = tmp_path / "one.net.xml"
    info = write_network(lane_road([(0, -LANE_WIDTH, 0.0)], s_min, s_max + 50.0), net)
    lead_type = tmp_path / "replayed.add.xml"
    lead_type.write_text(f"<additional>\n<vType id=\"replayed\" length=\"{leader_length!r}\" "
                         f"width=\"1.8\" maxSpeed=\"70\" speedFactor=\"1\" speedDev=\"0\" "
                         f"accel=\"30\" decel=\"30\" emergencyDecel=\"30\" "
                         f"actionStepLength=\"{dt!r}\"/>\n</additional>\n")
    if isinstance(add_xml, Path):  # e.g. an exported drivers.add.xml
        add = add_xml
    else:
        add = tmp_path / "types.add.xml"
        add.write_text(f"<additional>\n{add_xml}\n</additional>\n")
    import libsumo

    libsumo.start(["sumo", "-n", str(net), "-a", f"{add},{lead_type}", "--step-length", repr(dt),
                   "--step-method.ballistic", "true", "--lanechange.overtake-right", "true",
                   "--collision.action", "warn", "--collision.mingap-factor", "0",
                   "--time-to-teleport", "-1", "--insertion-checks", "none", "--no-step-log", "true", "--no-warnings", "true",
                   "--seed", "1"])
    try:
        libsumo.route.add("r", [EDGE_ID])
        out = {k: np.full(T, np.nan) for k in ("fs", "fv", "ls", "lv")}
        if leader is not None:
            libsumo.vehicle.add("L", "r", typeID="replayed", depart="now", departLane="0",
                                departPos=repr(float(leader[0][0] - info.x_start)),
                                departSpeed=repr(float(leader[1][0])))
            libsumo.vehicle.setSpeedMode("L", 0)
            libsumo.vehicle.setLaneChangeMode("L", 0)
        libsumo.vehicle.add("F", "r", typeID=type_id, depart="now", departLane="0",
                            departPos=repr(float(s0 - info.x_start)), departSpeed=repr(float(min(v0, v_cap))))
        libsumo.vehicle.setLaneChangeMode("F", 0)
        for k in range(T):
            if k > 0 and leader is not None:
                libsumo.vehicle.moveToXY("L", EDGE_ID, 0, float(leader[0][k]), Y, keepRoute=2)
                libsumo.vehicle.setSpeed("L", float(leader[1][k]))
            libsumo.simulationStep()
            if k == 0 and v0 > v_cap:  # SUMO refuses to insert faster than desiredMaxSpeed
                libsumo.vehicle.setPreviousSpeed("F", float(v0))
            out["fs"][k] = libsumo.vehicle.getPosition("F")[0]
            out["fv"][k] = libsumo.vehicle.getSpeed("F")
            if leader is not None:
                out["ls"][k] = libsumo.vehicle.getPosition("L")[0]
                out["lv"][k] = libsumo.vehicle.getSpeed("L")
    finally:
        libsumo.close()
    return out


# --------------------------------------------------------------------------- constructed scenes
def scenario_from_rows(tmp_path, rows: pd.DataFrame, road: Road, dt: float = 0.1) -> Scenario:
    """A Scenario from a constructed Tracks table (network written as convert does)."""
    df = rows.copy()
    df["time"] = df["frame"] * dt
    df["leader_id"] = infer_leaders(df)
    df = normalise(df)
    tracks = Tracks(df=df, meta=TracksMeta(dt=dt, dataset="constructed"), road=road)
    info = write_network(road, tmp_path / "c.net.xml")
    manifest = {"name": "constructed", "dt": dt, "network": info.to_dict(),
                "files": {"net": "c.net.xml"}}
    return Scenario(dir=tmp_path, manifest=manifest, tracks=tracks)


def vehicle_rows(vid: int, frames: np.ndarray, s: np.ndarray, v: np.ndarray, lane: int, road: Road,
             length: float = 4.5, width: float = 1.8, d_offset: float = 0.0) -> pd.DataFrame:
    """One constructed vehicle's rows (Tracks columns) in ``lane`` of ``road``."""
    ln = road.lane(lane)
    return pd.DataFrame({"vehicle_id": vid, "frame": frames, "time": 0.0, "s": s,
                         "d": 0.5 * (ln.d_left + ln.d_right) + d_offset, "lane": lane, "v": v,
                         "a": np.r_[np.diff(v) / 0.1, 0.0], "length": length, "width": width,
                         "vclass": "car", "leader_id": -1, "source_id": vid,
                         "source_lane": lane})[list(COLUMNS)]
