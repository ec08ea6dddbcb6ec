"""CommonRoad XML (2020a) scenarios -> Tracks, via a smooth reference line along the road.

The US-101 scenes are nearly straight but neither aligned with x nor exactly straight, and
their OpenStreetMap lanelet borders wiggle by ~0.2 m. So the reference line is a cubic
fitted (in the road's principal-axis frame) to the left border of the leftmost lanelet
chain, oriented in the vehicles' driving direction: ``s`` is arc length along it, ``d`` the
signed normal distance (positive left). The map is exactly invertible
(:meth:`ReferenceLine.point`), so nothing is lost. Lanes are lanelet chains (successor
links), ordered by lateral position; each state gets the lane whose projected borders
contain it at its ``s`` (= lanelet membership), ``source_lane`` = the lanelet id.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from lxml import etree

from sumo_pf.data.readers.ngsim.common import FREEWAY_LIMIT
from sumo_pf.data.schema import MAX_FRAME_SPAN, MAX_ID, check_dt
from sumo_pf.data.tracks import (Tracks, TracksMeta, drop_short_vehicles, infer_leaders,
                                 lane_road, normalise, validate)
from sumo_pf.errors import InputError

#: CommonRoad obstacle type -> SUMO vClass.
VCLASS = {"car": "passenger", "truck": "truck", "bus": "bus", "motorcycle": "motorcycle",
          "bicycle": "bicycle", "priorityVehicle": "emergency", "taxi": "taxi"}

_GL_X, _GL_W = np.polynomial.legendre.leggauss(16)


def sniff(path: Path, head: str, fmt: str) -> bool:
    """A CommonRoad file is XML whose root element is ``<commonRoad``."""
    return "<commonRoad" in head[:4096]


@dataclass(frozen=True)
class ReferenceLine:
    """The road's reference curve: ``v = p(u)`` in a frame rotated so ``u`` runs along the
    driving direction from ``origin``; ``s = 0`` at ``u = u0``. ``coef`` is for np.polyval."""

    origin: np.ndarray
    axis: np.ndarray
    coef: np.ndarray
    u0: float

    @classmethod
    def fit(cls, xy: np.ndarray, heading: np.ndarray, u_start_xy: np.ndarray,
            degree: int = 3) -> "ReferenceLine":
        """Fit to border points ``xy``; ``heading`` (unit vector) orients it; ``s = 0`` at
        the smallest projection of ``u_start_xy`` (all road points)."""
        origin = xy.mean(axis=0)
        axis = np.linalg.svd(xy - origin, full_matrices=False)[2][0]
        if axis @ heading < 0:
            axis = -axis
        left = np.array([-axis[1], axis[0]])
        u, v = (xy - origin) @ axis, (xy - origin) @ left
        coef = np.polyfit(u, v, min(degree, max(1, len(u) - 1)))
        u0 = float(((u_start_xy - origin) @ axis).min())
        return cls(origin=origin, axis=axis, coef=coef, u0=u0)

    def _local(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        left = np.array([-self.axis[1], self.axis[0]])
        q = np.asarray(xy, dtype=float) - self.origin
        return q @ self.axis, q @ left

    def _arc(self, u: np.ndarray) -> np.ndarray:
        """Arc length from u0 to u (16-point Gauss-Legendre: exact for this smooth cubic)."""
        dp = np.polyder(self.coef)
        half = (np.asarray(u, dtype=float) - self.u0) / 2.0
        w = (self.u0 + half)[..., None] + half[..., None] * _GL_X
        return half * (np.sqrt(1.0 + np.polyval(dp, w) ** 2) @ _GL_W)

    def project(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(s, d) of points ``xy`` (n, 2): foot of the perpendicular by Newton, vectorised."""
        qu, qv = self._local(xy)
        p, dp, ddp = self.coef, np.polyder(self.coef), np.polyder(self.coef, 2)
        u = qu.copy()
        for _ in range(30):
            r = qv - np.polyval(p, u)
            g = (qu - u) + r * np.polyval(dp, u)
            h = -1.0 - np.polyval(dp, u) ** 2 + r * np.polyval(ddp, u)
            step = g / h
            u = u - step
            if np.all(np.abs(step) < 1e-12):
                break
        slope = np.polyval(dp, u)
        norm = np.sqrt(1.0 + slope ** 2)
        d = (-(qu - u) * slope + (qv - np.polyval(p, u))) / norm
        return self._arc(u), d

    def point(self, s: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`project`: (x, y) of road coordinates (s, d)."""
        s = np.asarray(s, dtype=float)
        dp = np.polyder(self.coef)
        u = self.u0 + s
        for _ in range(30):
            step = (self._arc(u) - s) / np.sqrt(1.0 + np.polyval(dp, u) ** 2)
            u = u - step
            if np.all(np.abs(step) < 1e-12):
                break
        slope = np.polyval(dp, u)
        norm = np.sqrt(1.0 + slope ** 2)
        lu = u - np.asarray(d) * slope / norm
        lv = np.polyval(self.coef, u) + np.asarray(d) / norm
        left = np.array([-self.axis[1], self.axis[0]])
        return self.origin + lu[..., None] * self.axis + lv[..., None] * left


# ----------------------------------------------------------------------------- parsing

def _num(el: etree._Element, path: str, file: Path, what: str) -> float:
    node = el.find(path)
    if node is None or node.text is None:
        raise InputError(f"missing <{path}>", file=file, row=el.sourceline, column=what)
    try:
        value = float(node.text)
    except ValueError:
        raise InputError(f"{node.text.strip()!r} is not a number", file=file,
                         row=node.sourceline, column=what) from None
    if not np.isfinite(value):  # a NaN border point breaks the reference-line fit
        raise InputError(f"{node.text.strip()!r} is not a finite number", file=file,
                         row=node.sourceline, column=what)
    return value


def _points(bound: etree._Element | None, file: Path, where: etree._Element, name: str) -> np.ndarray:
    if bound is None:
        raise InputError(f"lanelet {where.get('id')} has no <{name}>", file=file,
                         row=where.sourceline, column=name)
    pts = [(_num(p, "x", file, f"{name}/point/x"), _num(p, "y", file, f"{name}/point/y"))
           for p in bound.findall("point")]
    if len(pts) < 2:
        raise InputError(f"lanelet {where.get('id')}: <{name}> needs at least 2 points",
                         file=file, row=bound.sourceline, column=name)
    return np.asarray(pts)


def _int_attr(el: etree._Element, name: str, file: Path) -> int:
    raw = el.get(name)
    try:
        value = int(raw)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InputError(f"<{el.tag}> attribute {name}={raw!r} is not an integer", file=file,
                         row=el.sourceline, column=name) from None
    if not -MAX_ID - 1 <= value <= MAX_ID:  # ids are int64 in the Tracks table
        raise InputError(f"<{el.tag}> attribute {name}={raw} does not fit in 64 bits (>= 2^63)",
                         file=file, row=el.sourceline, column=name)
    return value


def _parse(path: Path) -> tuple[etree._Element, dict[int, dict[str, Any]], pd.DataFrame]:
    try:
        root = etree.parse(str(path), etree.XMLParser(huge_tree=True)).getroot()
    except etree.XMLSyntaxError as exc:
        raise InputError(f"not well-formed XML: {exc.msg}", file=path,
                         row=exc.position[0] if exc.position else None) from None
    except (UnicodeDecodeError, ValueError, OSError) as exc:  # lxml: bad bytes, unreadable
        raise InputError(f"not a readable XML file ({exc})", file=path) from None
    if root.tag != "commonRoad":
        raise InputError(f"root element is <{root.tag}>, not <commonRoad>", file=path, row=root.sourceline)
    lanelets: dict[int, dict[str, Any]] = {}
    for ll in root.findall("lanelet"):
        lid = _int_attr(ll, "id", path)
        refs = {tag: [_int_attr(e, "ref", path) for e in ll.findall(tag)]
                for tag in ("adjacentLeft", "adjacentRight", "predecessor", "successor")}
        opposite = [e for e in ll.findall("adjacentLeft") + ll.findall("adjacentRight")
                    if e.get("drivingDir", "same") != "same"]
        lanelets[lid] = dict(left=_points(ll.find("leftBound"), path, ll, "leftBound"),
                             right=_points(ll.find("rightBound"), path, ll, "rightBound"),
                             line=ll.sourceline, opposite=bool(opposite), **refs)
    if not lanelets:
        raise InputError("no <lanelet> in the scenario", file=path, row=root.sourceline)
    cols: dict[str, list] = {k: [] for k in ("vehicle_id", "frame", "x", "y", "orientation",
                                             "v", "a", "length", "width", "type", "row")}
    for ob in root.findall("dynamicObstacle"):
        oid = _int_attr(ob, "id", path)
        kind = (ob.findtext("type") or "").strip()
        rect = ob.find("shape/rectangle")
        if rect is None:
            raise InputError(f"dynamicObstacle {oid} has no <shape><rectangle>", file=path,
                             row=ob.sourceline, column="shape")
        length = _num(rect, "length", path, "shape/rectangle/length")
        width = _num(rect, "width", path, "shape/rectangle/width")
        states = ob.findall("initialState") + ob.findall("trajectory/state")
        previous = None
        for st in states:
            cols["vehicle_id"].append(oid)
            t = _num(st, "time/exact", path, "time")
            if t != int(t):
                raise InputError(f"time step {t} is not an integer", file=path, row=st.sourceline, column="time")
            if abs(t) > MAX_FRAME_SPAN:
                raise InputError(f"time step {t:g} is beyond {MAX_FRAME_SPAN} steps", file=path,
                                 row=st.sourceline, column="time")
            if previous is not None and not t > previous:  # document order is time order
                raise InputError(f"time step {int(t)} of obstacle {oid} does not follow its "
                                 f"previous state's {int(previous)}", file=path,
                                 row=st.sourceline, column="time")
            previous = t
            cols["frame"].append(int(t))
            cols["x"].append(_num(st, "position/point/x", path, "position/point/x"))
            cols["y"].append(_num(st, "position/point/y", path, "position/point/y"))
            cols["orientation"].append(_num(st, "orientation/exact", path, "orientation"))
            cols["v"].append(_num(st, "velocity/exact", path, "velocity"))
            cols["a"].append(_num(st, "acceleration/exact", path, "acceleration")
                             if st.find("acceleration") is not None else np.nan)
            cols["length"].append(length)
            cols["width"].append(width)
            cols["type"].append(kind)
            cols["row"].append(st.sourceline)
    states_df = pd.DataFrame(cols)
    if states_df.empty:
        raise InputError("no <dynamicObstacle> with states in the scenario", file=path)
    return root, lanelets, states_df


def _chains(lanelets: dict[int, dict[str, Any]], path: Path) -> list[list[int]]:
    """Lanes = lanelet chains linked by successor; a branching road is not supported."""
    chains: list[list[int]] = []
    seen: set[int] = set()
    for lid, ll in lanelets.items():
        if any(p in lanelets for p in ll["predecessor"]):
            continue
        chain = [lid]
        while True:
            nxt = [s for s in lanelets[chain[-1]]["successor"] if s in lanelets]
            if len(nxt) > 1:
                raise InputError(f"lanelet {chain[-1]} branches into {nxt}; only straight "
                                 "multi-lane sections are supported", file=path,
                                 row=lanelets[chain[-1]]["line"], column="successor")
            if not nxt or nxt[0] in chain:
                break
            chain.append(nxt[0])
        chains.append(chain)
        seen.update(chain)
    missing = set(lanelets) - seen
    if missing:
        lid = min(missing)
        raise InputError(f"lanelet {lid} is part of a successor cycle or merge", file=path,
                         row=lanelets[lid]["line"], column="predecessor")
    return chains


def _time_step(root: etree._Element, path: Path) -> float:
    try:
        dt = float(root.get("timeStepSize", ""))
    except ValueError:
        raise InputError("missing or non-numeric timeStepSize", file=path, row=root.sourceline,
                         column="timeStepSize") from None
    try:  # positive, finite and within the schema's range (a 1e12 s step is not a recording)
        return check_dt(dt, path, "timeStepSize")
    except InputError as exc:
        raise InputError(exc.message, file=path, row=root.sourceline, column="timeStepSize") from None


def _reference_line(lanelets: dict[int, dict[str, Any]], chains: list[list[int]],
                    st: pd.DataFrame, path: Path) -> ReferenceLine:
    """Fitted to the longest leftmost chain's left border, oriented by the mean heading."""
    leftmost = [c for c in chains if all(not lanelets[l]["adjacentLeft"] for l in c)]
    if not leftmost:
        raise InputError("no leftmost lanelet chain (every lanelet has an adjacentLeft)", file=path)
    all_pts = np.vstack([np.vstack([ll["left"], ll["right"]]) for ll in lanelets.values()])
    border = {tuple(c): np.vstack([lanelets[l]["left"] for l in c]) for c in leftmost}
    left_pts = max(border.values(), key=lambda p: np.ptp(p, axis=0).max())
    ori = st["orientation"].to_numpy()
    heading = np.array([np.cos(ori).sum(), np.sin(ori).sum()])
    return ReferenceLine.fit(left_pts, heading / np.linalg.norm(heading), all_pts)


def _lane_geometry(ref: ReferenceLine, lanelets: dict[int, dict[str, Any]],
                   chains: list[list[int]], path: Path) -> tuple[list[dict[str, Any]], float]:
    """Each chain's borders projected on ``ref``, leftmost first, with its SUMO ``index``,
    ``triple`` (index, d_right, d_left), ``kind`` and first lanelet; and the road's s_max."""
    lane_geo = []
    for chain in chains:
        ls, ld = ref.project(np.vstack([lanelets[l]["left"] for l in chain]))
        rs, rd = ref.project(np.vstack([lanelets[l]["right"] for l in chain]))
        spans = [(l, *ref.project(np.vstack([lanelets[l]["left"], lanelets[l]["right"]]))[0][[0, -1]])
                 for l in chain]
        lo, hi = np.argsort(ls), np.argsort(rs)
        lane_geo.append(dict(chain=chain, ls=ls[lo], ld=ld[lo], rs=rs[hi], rd=rd[hi],
                             s0=float(max(ls.min(), rs.min())), s1=float(min(ls.max(), rs.max())),
                             spans=spans, centre=float(np.median(ld) + np.median(rd)) / 2))
    lane_geo.sort(key=lambda g: -g["centre"])
    n = len(lane_geo)
    s_min, s_max = 0.0, float(max(g["s1"] for g in lane_geo))
    for rank, g in enumerate(lane_geo):
        g["index"] = n - 1 - rank
        g["triple"] = (g["index"], float(np.median(g["rd"])), float(np.median(g["ld"])))
        g["kind"] = "main" if (g["s1"] - g["s0"]) >= 0.9 * (s_max - s_min) else "aux"
    if any(dr >= dl for _, dr, dl in (g["triple"] for g in lane_geo)):
        raise InputError("a lanelet's left bound lies right of its right bound (reversed lanelet)",
                         file=path)
    return lane_geo, s_max


def _lanes_of_states(ref: ReferenceLine, st: pd.DataFrame, lane_geo: list[dict[str, Any]],
                     notes: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(s of the centre, d, lane, source lanelet) of every state: the lane whose projected
    borders contain it, else the nearest lane centre."""
    n = len(lane_geo)
    triples = [g["triple"] for g in lane_geo]
    s_c, d = ref.project(st[["x", "y"]].to_numpy())
    inside = np.zeros((len(st), n), dtype=bool)
    centre_off = np.full((len(st), n), np.inf)
    for j, g in enumerate(lane_geo):
        dl = np.interp(s_c, g["ls"], g["ld"])
        dr = np.interp(s_c, g["rs"], g["rd"])
        covered = (s_c >= g["s0"]) & (s_c <= g["s1"])
        inside[:, j] = covered & (d >= dr) & (d < dl)
        centre_off[:, j] = np.where(covered, np.abs(d - (dl + dr) / 2), np.inf)
    outside = ~inside.any(axis=1)
    pick = np.where(inside, centre_off, np.inf)
    pick[outside] = centre_off[outside]
    nowhere = ~np.isfinite(pick).any(axis=1)
    pick[nowhere] = 0.0  # off every lanelet's s-range: nearest lane by constant borders
    j_of = np.argmin(pick, axis=1)
    if nowhere.any():
        centres = np.array([(dr + dl) / 2 for _, dr, dl in sorted(triples, reverse=True)])
        j_of[nowhere] = np.argmin(np.abs(d[nowhere, None] - centres[None, :]), axis=1)
    if outside.any():
        notes.append(f"{int(outside.sum())} state(s) lie outside every lanelet; assigned to the "
                     "nearest lane centre")
    lane = np.array([lane_geo[j]["index"] for j in range(n)])[j_of]
    source_lane = np.empty(len(st), dtype=np.int64)
    for j, g in enumerate(lane_geo):
        rows = j_of == j
        ends = np.array([max(a, b) for _, a, b in g["spans"]])
        k = np.minimum(np.searchsorted(ends, s_c[rows]), len(ends) - 1)
        source_lane[rows] = np.array([l for l, _, _ in g["spans"]])[k]
    return s_c, d, lane, source_lane


def _accelerations(st: pd.DataFrame, ref: ReferenceLine, dt: float,
                   notes: list[str]) -> np.ndarray:
    """The states' own accelerations, those missing derived from speed; notes on states
    heading against the road."""
    ori = st["orientation"].to_numpy()
    tangent_ok = np.cos(ori - np.arctan2(ref.axis[1], ref.axis[0])) > 0
    wrong_way = st.loc[~tangent_ok, "vehicle_id"].nunique()
    if wrong_way:
        notes.append(f"{wrong_way} vehicle(s) have states heading against the road direction")
    a = st["a"].to_numpy()
    if np.isnan(a).any():
        notes.append(f"{int(np.isnan(a).sum())} state(s) without acceleration: derived from speed")
        dv = st.groupby("vehicle_id")["v"].transform(lambda x: np.gradient(x) / dt if len(x) > 1 else 0 * x)
        a = np.where(np.isnan(a), dv.to_numpy(), a)
    return a


def read(path: Path, fmt: str = "commonroad", time_range: tuple[float, float] | None = None,
         allow_implausible: bool = False, **_: Any) -> Tracks:
    """Read one CommonRoad scenario (all dynamic obstacles) into Tracks."""
    path = Path(path)
    root, lanelets, st = _parse(path)
    dt = _time_step(root, path)
    if any(ll["opposite"] for ll in lanelets.values()):
        raise InputError("lanelets with opposite driving direction; only one-way roads are "
                         "supported", file=path)
    chains = _chains(lanelets, path)
    ref = _reference_line(lanelets, chains, st, path)
    notes: list[str] = []
    lane_geo, s_max = _lane_geometry(ref, lanelets, chains, path)
    s_min, n = 0.0, len(lane_geo)
    s_c, d, lane, source_lane = _lanes_of_states(ref, st, lane_geo, notes)
    a = _accelerations(st, ref, dt, notes)
    df = pd.DataFrame({
        "vehicle_id": st["vehicle_id"], "frame": st["frame"], "time": st["frame"] * dt,
        "s": s_c + st["length"].to_numpy() / 2, "d": d, "lane": lane, "v": st["v"], "a": a,
        "length": st["length"], "width": st["width"],
        "vclass": st["type"].map(lambda t: VCLASS.get(t, "passenger")),
        "leader_id": -1, "source_id": st["vehicle_id"], "source_lane": source_lane,
    })
    validate(df, path, rows=st["row"].to_numpy(), source_columns={
        "s": "position", "d": "position", "v": "velocity", "a": "acceleration",
        "length": "shape/rectangle/length", "width": "shape/rectangle/width", "time": "time"},
        allow_implausible=allow_implausible)
    if time_range is not None:
        t0, t1 = time_range
        df = df[(df["time"] >= t0) & (df["time"] <= t1)]
    df, short = drop_short_vehicles(df.reset_index(drop=True))
    notes += short
    df["leader_id"] = infer_leaders(df)
    name = root.get("benchmarkID", path.stem)
    notes.append("reference line: cubic fit to the left border of the leftmost lanelet chain; "
                 f"s = arc length + length/2 (front bumper), {n} lanes from lanelet chains")
    # CommonRoad's NGSIM scenes carry no speed-limit sign; US-101's posted limit is known
    limit = FREEWAY_LIMIT if name.startswith("USA_US101") else None
    if limit:
        notes.append(f"speed limit {limit} m/s (65 mph, US-101's posted limit; the file has none)")
    road = lane_road([g["triple"] for g in lane_geo], s_min, s_max, name=name, speed_limit=limit,
                     kinds={g["index"]: g["kind"] for g in lane_geo},
                     source_lanes={g["index"]: g["chain"][0] for g in lane_geo})
    extent = {g["index"]: (max(s_min, g["s0"]), min(s_max, g["s1"])) for g in lane_geo}
    road = replace(road, lanes=tuple(replace(l, s_start=extent[l.index][0], s_end=extent[l.index][1])
                                     for l in road.lanes))
    meta = TracksMeta(dt=dt, dataset="commonroad", location=name,
                      direction=f"heading {np.degrees(np.arctan2(ref.axis[1], ref.axis[0])):.1f} deg",
                      source_files=(str(path),), notes=tuple(notes))
    return Tracks(df=normalise(df), meta=meta, road=road, extra={"reference_line": ref})
