"""A :class:`~sumo_pf.data.tracks.Road` as a SUMO network: one straight edge, x = s, y = d.

Why one edge: lane positions restart on every edge and each junction adds an internal
lane, so a single edge whose line is ``y = 0`` (netconvert's default spreadType "right"
puts the lanes at negative y, lane 0 rightmost) makes the data <-> SUMO mapping the
identity: SUMO x == Tracks s, SUMO y == Tracks d, lane position == s - ``x_start``.
Auxiliary lanes and ramps keep full length; their true extent is recorded by the
caller (``partial_lanes``) so off-road checks can use it.
"""
from __future__ import annotations

import math
import os
import subprocess
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

from sumo_pf.errors import InputError
from sumo_pf.data.tracks import MAX_SPEED, Road

#: the lane speed limit: high enough that any plausible recorded speed can be inserted;
#: a driver's desired speed belongs in its vType (see sumo-facts "departSpeed too high").
LANE_SPEED = MAX_SPEED
#: lead-in before s_min / lead-out after s_max: 100 m + 5 s at the lane speed, so vehicles
#: can be inserted upstream and predicted 5 s beyond the recorded area.
LEAD = 100.0 + 5.0 * LANE_SPEED
EDGE_ID = "road"


@dataclass(frozen=True)
class NetworkInfo:
    """Where the edge lies: ``x_start`` is the x of lane position 0 (= s at pos 0)."""

    edge: str
    x_start: float
    x_end: float
    lane_speed: float
    partial_lanes: tuple[dict, ...]

    @property
    def length(self) -> float:
        return self.x_end - self.x_start

    def to_dict(self) -> dict:
        return {"edge": self.edge, "x_start": self.x_start, "x_end": self.x_end,
                "lane_speed": self.lane_speed, "partial_lanes": list(self.partial_lanes)}

    @classmethod
    def from_dict(cls, d: dict) -> "NetworkInfo":
        return cls(edge=d["edge"], x_start=float(d["x_start"]), x_end=float(d["x_end"]),
                   lane_speed=float(d["lane_speed"]),
                   partial_lanes=tuple(d.get("partial_lanes", ())))


def sumo_binary(name: str) -> str:
    """Path of a SUMO binary from the eclipse-sumo package (never PATH alone: a system
    SUMO of another version would silently build different networks)."""
    try:
        import sumo  # the eclipse-sumo package
        cand = Path(sumo.SUMO_HOME) / "bin" / name
        if cand.exists():
            return str(cand)
    except ImportError:  # pragma: no cover - eclipse-sumo is a dependency
        pass
    home = os.environ.get("SUMO_HOME")
    if home and (Path(home) / "bin" / name).exists():
        return str(Path(home) / "bin" / name)
    raise RuntimeError(f"SUMO binary {name!r} not found (install eclipse-sumo)")


#: largest overlap between neighbouring lanes (or offset of the top lane's left border
#: from d = 0) that is absorbed by moving the SUMO border; larger means a road SUMO's
#: contiguous lanes cannot stand for. GAPS of any size are split in the middle (a lane
#: the data source did not describe); the mismatch is recorded in the manifest.
MAX_BORDER_MISMATCH = 0.5
#: a lane that starts / ends this far inside the section is partial (aux lane, ramp).
PARTIAL_TOL = 5.0


def sumo_borders(road: Road) -> list[tuple[float, float]]:
    """(d_right, d_left) of each SUMO lane, lane 0 first. SUMO lanes touch and the top
    one's left border is y = 0; data lanes may leave gaps or cm-sized overlaps, which are
    split in the middle (positions stay exact: only which lane a border point belongs to
    moves, by at most half the mismatch)."""
    lanes = sorted(road.lanes, key=lambda l: l.index)
    if not lanes:
        raise InputError("the road has no lanes")
    if [l.index for l in lanes] != list(range(len(lanes))):
        raise InputError(f"lane indices must be 0..{len(lanes) - 1}, got {[l.index for l in lanes]}")
    if abs(lanes[-1].d_left) > MAX_BORDER_MISMATCH:
        raise InputError(f"the leftmost lane's left border is at d = {lanes[-1].d_left:.3f}, not 0")
    inner = []
    for a, b in zip(lanes, lanes[1:]):
        if a.d_left - b.d_right > MAX_BORDER_MISMATCH:
            raise InputError(f"lanes {a.index} and {b.index} overlap by {a.d_left - b.d_right:.3f} m")
        inner.append(0.5 * (a.d_left + b.d_right))
    rights = [lanes[0].d_right] + inner
    lefts = inner + [0.0]
    out = list(zip(rights, lefts))
    for l, (r, le) in zip(lanes, out):
        if not le - r > 0.1:
            raise InputError(f"lane {l.index} is narrower than 0.1 m ({le - r:.3f} m)")
    return out


def border_mismatch(road: Road) -> float:
    """Largest distance between a Road lane border and the SUMO one (m)."""
    lanes = sorted(road.lanes, key=lambda l: l.index)
    return max(max(abs(l.d_right - r), abs(l.d_left - le))
               for l, (r, le) in zip(lanes, sumo_borders(road)))


def check_road(road: Road) -> None:
    """Refuse a road SUMO cannot represent (see :func:`sumo_borders`)."""
    sumo_borders(road)


def network_info(road: Road, lead: float = LEAD) -> NetworkInfo:
    partial = tuple({"index": l.index, "kind": l.kind, "s_start": l.s_start, "s_end": l.s_end}
                    for l in road.lanes
                    if l.kind != "main" or l.s_start > road.s_min + PARTIAL_TOL
                    or l.s_end < road.s_max - PARTIAL_TOL)
    # round the ends to whole metres: short, stable XML and the same net for the same road
    return NetworkInfo(edge=EDGE_ID, x_start=float(math.floor(road.s_min - lead)),
                       x_end=float(math.ceil(road.s_max + lead)), lane_speed=LANE_SPEED,
                       partial_lanes=partial)


def plain_xml(road: Road, info: NetworkInfo) -> tuple[str, str]:
    """(nodes, edges) plain XML for netconvert."""
    nodes = ('<nodes>\n'
             f'    <node id="start" x="{info.x_start!r}" y="0.0" type="priority"/>\n'
             f'    <node id="end" x="{info.x_end!r}" y="0.0" type="priority"/>\n'
             '</nodes>\n')
    lanes = "".join(f'        <lane index="{i}" width="{round(le - r, 6)!r}" speed="{info.lane_speed!r}"/>\n'
                    for i, (r, le) in enumerate(sumo_borders(road)))
    edges = ('<edges>\n'
             f'    <edge id="{info.edge}" from="start" to="end" numLanes="{road.n_lanes}" '
             f'speed="{info.lane_speed!r}" priority="1" spreadType="right" '
             f'name={quoteattr(road.name)}>\n{lanes}    </edge>\n</edges>\n')
    return nodes, edges


def write_network(road: Road, net_file: str | Path, lead: float = LEAD) -> NetworkInfo:
    """Write ``net_file`` for ``road`` with netconvert (plain XML kept beside it only in a
    temporary folder). The caller writes into an atomic directory."""
    check_road(road)
    info = network_info(road, lead)
    net_file = Path(net_file)
    nodes, edges = plain_xml(road, info)
    nod = net_file.with_name(net_file.name + ".nod.xml")
    edg = net_file.with_name(net_file.name + ".edg.xml")
    nod.write_text(nodes, encoding="utf-8")
    edg.write_text(edges, encoding="utf-8")
    try:
        cmd = [sumo_binary("netconvert"), "--node-files", str(nod), "--edge-files", str(edg),
               "--offset.disable-normalization", "true", "--no-turnarounds", "true",
               "--precision", "6",  # lane borders from data are not cm-round
               "--output.street-names", "true", "--no-warnings", "true",
               "--output-file", str(net_file)]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise RuntimeError(f"netconvert failed: {res.stderr.strip()}")
        _strip_header(net_file)
    finally:
        nod.unlink(missing_ok=True)
        edg.unlink(missing_ok=True)
    return info


def _strip_header(net_file: Path) -> None:
    """Drop netconvert's leading comment (date and temporary paths) so the same road
    always gives the same bytes."""
    text = net_file.read_text(encoding="utf-8")
    start = text.find("<!-- generated on")
    if start >= 0:
        end = text.find("-->", start)
        text = text[:start] + text[end + 3:].lstrip("\n")
    net_file.write_text(text, encoding="utf-8")


def _net_lanes(net_file: Path) -> list[tuple[float, float, float, float, float]]:
    """(d_right, d_left, x start, x end, speed) of each lane of a sumo-pf network, lane 0
    first; anything else (not a net file, no edge ``road``, a bent lane) is an InputError."""
    import sumolib

    try:
        edge = sumolib.net.readNet(str(net_file)).getEdge(EDGE_ID)
    except Exception as exc:  # sumolib raises several types for a file that is not a net
        raise InputError(f"not a sumo-pf network (one edge {EDGE_ID!r}): {exc}",
                         file=net_file) from None
    out = []
    for lane in sorted(edge.getLanes(), key=lambda l: l.getIndex()):
        shape = lane.getShape()
        if len(shape) != 2 or shape[0][1] != shape[1][1]:
            raise InputError(f"lane {lane.getIndex()} is not straight along x: {shape}",
                             file=net_file)
        y, w = shape[0][1], lane.getWidth()
        out.append((y - w / 2, y + w / 2, shape[0][0], shape[1][0], lane.getSpeed()))
    return out


def fit_network(road: Road, net_file: str | Path, lead: float = LEAD) -> tuple[NetworkInfo, float]:
    """Check that an existing network (e.g. one of networks/) can carry a recording on
    ``road``: the same number of lanes, every lane border within MAX_BORDER_MISMATCH of the
    road's, the lane speed of :func:`write_network`, and at least the lead-in / lead-out it
    would build. Returns the network's :class:`NetworkInfo` (partial lanes from ``road``)
    and the largest border difference (m)."""
    check_road(road)
    net_file = Path(net_file)
    lanes = _net_lanes(net_file)
    ours = sorted(road.lanes, key=lambda l: l.index)
    if len(lanes) != len(ours):
        raise InputError(f"the network has {len(lanes)} lanes, the recording's road "
                         f"{len(ours)}", file=net_file)
    worst = 0.0
    for l, (r, le, _, _, speed) in zip(ours, lanes):
        diff = max(abs(l.d_right - r), abs(l.d_left - le))
        if diff > MAX_BORDER_MISMATCH:
            raise InputError(f"lane {l.index} lies at d {r:.3f}..{le:.3f} in the network, "
                             f"{l.d_right:.3f}..{l.d_left:.3f} in the recording", file=net_file)
        if speed != LANE_SPEED:
            raise InputError(f"lane {l.index} has speed {speed:g} m/s, not the {LANE_SPEED:g} "
                             "m/s of a sumo-pf network", file=net_file)
        worst = max(worst, diff)
    need = network_info(road, lead)
    x0, x1 = lanes[0][2], lanes[0][3]
    if x0 > need.x_start or x1 < need.x_end:
        raise InputError(f"the network spans x {x0:g}..{x1:g} m; the recording needs "
                         f"{need.x_start:g}..{need.x_end:g} m (its road plus the lead-in/out)",
                         file=net_file)
    return NetworkInfo(edge=EDGE_ID, x_start=x0, x_end=x1, lane_speed=LANE_SPEED,
                       partial_lanes=need.partial_lanes), worst


def lane_geometry(net_file: str | Path) -> dict[int, tuple[float, float, float, float]]:
    """lane index -> (y of the lane centre, width, x start, x end) read back with sumolib,
    to prove the network is where the Road says."""
    import sumolib

    net = sumolib.net.readNet(str(net_file))
    out = {}
    for lane in net.getEdge(EDGE_ID).getLanes():
        shape = lane.getShape()
        ys = {round(p[1], 9) for p in shape}
        if len(ys) != 1:
            raise RuntimeError(f"lane {lane.getIndex()} is not straight along x: {shape}")
        out[lane.getIndex()] = (shape[0][1], lane.getWidth(), shape[0][0], shape[-1][0])
    return out
