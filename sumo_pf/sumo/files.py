"""The recording as SUMO files: vTypes, routes (rou.xml), FCD trajectories and a sumocfg.

Why the vTypes live in their own file: SUMO's fcd-replay device reads the FCD file before
route files, so the types it names must come from an ADDITIONAL file; the rou.xml (every
vehicle at its recorded entry state, for a model-driven run) then references them.
Use ``sumo -n NET -a VTYPES -r ROU`` for a model run, ``sumo -c CFG`` for the replay.
The vTypes come from the project's one vType writer (:mod:`sumo_pf.sumo.vtypes`); the
per-row files (rou.xml, FCD: one line per vehicle / per recorded row) are formatted with
vectorised numpy string ops (about 1.6 times faster than an lxml tree on the FCD of a
scenario, and no tree of every recorded row in memory). The output is deterministic.
"""
from __future__ import annotations

import math
from typing import Callable, Iterator
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
import pandas as pd
from lxml import etree

from sumo_pf.data.tracks import Road
from sumo_pf.models.idm import PRESETS
from sumo_pf.sumo.network import EDGE_ID, NetworkInfo, lane_geometry, sumo_borders
from sumo_pf.sumo.session import ROUTE_ID
from sumo_pf.sumo.vtypes import additional_xml, vtype_element

#: Tracks ``vclass`` -> SUMO vClass / guiShape; anything unknown is a passenger car.
VCLASS = {"car": "passenger", "passenger": "passenger", "truck": "truck", "bus": "bus",
          "motorcycle": "motorcycle", "motorbike": "motorcycle", "trailer": "trailer",
          "van": "delivery", "delivery": "delivery"}
GUI_SHAPE = {"passenger": "passenger", "truck": "truck", "bus": "bus", "motorcycle": "motorcycle",
             "trailer": "truck/semitrailer", "delivery": "delivery"}
#: beyond the IDM attributes: SUMO's driver imperfection off, and no slowing down to let a
#: lane changer in (it would break the textbook IDM in a model run of the rou.xml)
_SCENARIO_EXTRA = {"sigma": "0", "lcCooperativeSpeed": "0"}


def sumo_vclass(vclass: str) -> str:
    return VCLASS.get(str(vclass).strip().lower(), "passenger")


def type_id(vehicle_id: int) -> str:
    return f"t{int(vehicle_id)}"


def _fmt(x: np.ndarray, spec: str = "%.4f") -> np.ndarray:
    return np.char.mod(spec, np.asarray(x))


def _cat(*parts) -> np.ndarray:
    out = parts[0]
    for p in parts[1:]:
        out = np.char.add(out, p)
    return out


def first_rows(df: pd.DataFrame) -> pd.DataFrame:
    """Each vehicle's first recorded row (its entry state), sorted by (frame, vehicle)."""
    # positions first, one row per vehicle taken after: no sorted copy of the whole table
    vid = df["vehicle_id"].to_numpy()
    order = np.lexsort((df["frame"].to_numpy(), vid))  # stable, as sort_values(kind="stable")
    starts = np.ones(len(order), dtype=bool)
    starts[1:] = vid[order][1:] != vid[order][:-1]
    first = df.iloc[order[starts]]
    return first.sort_values(["frame", "vehicle_id"], kind="stable").reset_index(drop=True)


def lane_centres(road: Road) -> np.ndarray:
    return np.array([(l.d_left + l.d_right) / 2 for l in sorted(road.lanes, key=lambda l: l.index)])


def vtypes_xml(df: pd.DataFrame, dt: float) -> str:
    """One vType per vehicle (:func:`sumo_pf.sumo.vtypes.vtype_element`): the recorded size
    (to the mm) and class, the paper's default IDM, SUMO's randomness off and no
    cooperative speed adjustment for lane changers."""
    first = first_rows(df)
    params = PRESETS["default"].to_dict()
    root = etree.Element("additional")
    rows = first[["vehicle_id", "length", "width", "vclass"]].itertuples(index=False)
    for vid, length, width, vclass in rows:
        cls = sumo_vclass(vclass)
        vtype_element(root, type_id(vid), params, dt, round(float(length), 3),
                      round(float(width), 3), vclass=cls, gui_shape=GUI_SHAPE.get(cls, "passenger"),
                      extra=_SCENARIO_EXTRA)
    return additional_xml(root)


def routes_xml(df: pd.DataFrame, road: Road, info: NetworkInfo, frame0: int, dt: float) -> str:
    """Every vehicle departing at its first recorded frame, at its recorded state (front
    bumper lane position, lane, speed, lateral offset), sorted by depart as SUMO requires;
    ``insertionChecks="none"`` so no insertion is silently postponed."""
    first = first_rows(df)
    centres = lane_centres(road)
    lane = first["lane"].to_numpy()
    lat = first["d"].to_numpy() - centres[lane]
    depart = (first["frame"].to_numpy() - frame0) * dt
    ids = first["vehicle_id"].to_numpy()
    if len(ids):
        lines = _cat('    <vehicle id="', _fmt(ids, "%d"), '" type="t', _fmt(ids, "%d"),
                     f'" route="{ROUTE_ID}" depart="', _fmt(depart, "%.3f"),
                     '" departLane="', _fmt(lane, "%d"),
                     '" departPos="', _fmt(first["s"].to_numpy() - info.x_start, "%.4f"),
                     '" departSpeed="', _fmt(np.maximum(first["v"].to_numpy(), 0.0), "%.4f"),
                     '" departPosLat="', _fmt(lat, "%.4f"), '" insertionChecks="none"/>').tolist()
    else:
        lines = []
    return (f'<routes>\n    <route id="{ROUTE_ID}" edges="{EDGE_ID}"/>\n'
            + "".join(l + "\n" for l in lines) + "</routes>\n")


#: SUMO's NUMERICAL_EPS (m): a vehicle reaching less than this past its lane's border has no
#: shadow lane (MSAbstractLaneChangeModel::getShadowLane)
SHADOW_EPS = 0.001


def sumo_lanes(road: Road | None = None, net_file: str | Path | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(centre y, width) of each SUMO lane, lane 0 first: read from ``net_file`` when given
    (exact, also for a reused network), else from :func:`~sumo_pf.sumo.network.sumo_borders`."""
    if net_file is not None:
        geo = lane_geometry(net_file)
        return (np.array([geo[i][0] for i in sorted(geo)]), np.array([geo[i][1] for i in sorted(geo)]))
    borders = np.array(sumo_borders(road), dtype=float).reshape(-1, 2)
    return borders.mean(axis=1), borders[:, 1] - borders[:, 0]


def nearest_lane(d: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """The lane moveToXY maps a lateral position to: the nearest centre line, the lowest
    index on a tie (libsumo Helper::findCloserLane), not the lane whose borders hold it."""
    return np.argmin(np.abs(np.asarray(d, float)[:, None] - centres[None, :]), axis=1)


def insertion_lanes(df: pd.DataFrame, centres: np.ndarray, widths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(row positions of each vehicle's first row in ``df``, sorted by vehicle id; the lane
    plain SUMO's fcd-replay inserts it on: its first FCD entry's ``lane``), chosen so that
    SUMO knows which lanes a vehicle occupies from its second frame on, as ``sumo-pf
    replay`` does. ``df`` needs vehicle_id, frame, s, d, length, width.

    The device inserts each vehicle on its lane's centre (no departPosLat) and from its
    second frame moves it with moveToXY; a move within the same lane only sets the lateral
    offset (MSVehicle::Influencer::postProcessRemoteControl, keepLane), so a vehicle that
    reaches over its lane's border never gets its shadow lane (the sublane model's partial
    occupation of the neighbour lane) and SUMO does not see it touch a vehicle there
    (US-101-10: 504, 0.65 m into lane 2, and the truck 513 beside it). ``sumo-pf replay``
    places the vehicle at its recorded lateral position at insertion, which sets the shadow.
    So a vehicle whose first-frame rectangle reaches over its SUMO lane's border (by more
    than :data:`SHADOW_EPS`) and whose second frame is on the same lane is inserted on a
    neighbour lane: its first move then changes lane, which re-inserts it at its recorded
    offset and sets the shadow lane. Every other vehicle is inserted on the lane SUMO maps
    its first position to (:func:`nearest_lane`), not the data's lane label.

    The cost, and how it is kept out of the collisions: SUMO checks collisions after the
    longitudinal move and before the lateral one, so at its second frame a vehicle is
    checked on its insertion lane's centre (``sumo-pf replay``: at its recorded offset);
    on a neighbour lane's centre it would touch vehicles driving beside it there (10 such
    pairs on 12 of the 15 US-101 scenes when always inserted on the lane it reaches into).
    So the neighbour lane (the one it reaches into, else the other) is taken only if, at
    that check, its rectangle there overlaps no vehicle it does not overlap in the recording
    (:func:`_check_overlaps`); otherwise it stays on its own lane (and without a shadow)."""
    vid = df["vehicle_id"].to_numpy()
    frame = df["frame"].to_numpy()
    order = np.lexsort((frame, vid))
    v = vid[order]
    first = np.ones(len(v), dtype=bool)
    first[1:] = v[1:] != v[:-1]
    pos0 = np.flatnonzero(first)
    has2 = pos0 + 1 < len(v)
    has2[has2] = ~first[pos0[has2] + 1]
    i0 = order[pos0]
    d = df["d"].to_numpy(dtype=float)
    d0 = d[i0]
    lane0 = nearest_lane(d0, centres)
    lane1 = lane0.copy()
    lane1[has2] = nearest_lane(d[order[pos0[has2] + 1]], centres)
    lat = d0 - centres[lane0]
    width = df["width"].to_numpy(dtype=float)
    over = np.abs(lat) + width[i0] / 2 - widths[lane0] / 2 > SHADOW_EPS
    into = lane0 + np.where(lat < 0, -1, 1)
    ins = lane0.copy()
    todo = np.flatnonzero(over & has2 & (lane1 == lane0))
    if len(todo) == 0:
        return i0, ins
    ids = v[pos0]  # sorted vehicle ids, aligned with i0 / ins
    f0 = frame[i0]
    by_frame = np.argsort(frame, kind="stable")
    f_sorted = frame[by_frame]
    s, length = df["s"].to_numpy(dtype=float), df["length"].to_numpy(dtype=float)

    def rows_at(f: int) -> np.ndarray:
        return by_frame[np.searchsorted(f_sorted, f):np.searchsorted(f_sorted, f, side="right")]

    def checked(k: int, g: int, lane: int | None) -> tuple[set, set]:
        """(ids plain SUMO finds overlapping vehicle k at frame g's checks with k inserted
        on ``lane``, ids overlapping it in the recording at g or in sumo-pf replay's check)."""
        prev, now = rows_at(g - 1), rows_at(g)
        me = now[vid[now] == ids[k]][0]
        now = now[vid[now] != ids[k]]
        j = np.searchsorted(ids, vid[now])
        lat_prev = dict(zip(vid[prev].tolist(), d[prev].tolist()))
        # SUMO checks a step's collisions after the longitudinal move, before the lateral
        # one (postProcessRemoteControl comes last): each vehicle at its frame-g s, with
        # its lateral position after g - 1, or its insertion lane's centre if inserted at
        # g - 1 or g (sumo-pf replay: its recorded one)
        y_pf = np.array([lat_prev.get(x, dd) for x, dd in zip(vid[now].tolist(), d[now].tolist())])
        y = y_pf.copy()
        new = f0[j] >= g - 1
        y[new] = centres[ins[j[new]]]
        args = (s[now], length[now], width[now], vid[now])
        mine = (s[me], length[me])
        plain = set(_check_overlaps(*mine, centres[lane], width[me], y, *args).tolist())
        recorded = (set(_check_overlaps(*mine, d[i0[k]], width[me], y_pf, *args).tolist())
                    | set(_check_overlaps(*mine, d[me], width[me], d[now], *args).tolist()))
        return plain, recorded

    ends = np.append(pos0[1:], len(v))

    def later(k: int, g: int) -> tuple[set, set]:
        """(ids k overlaps in the recording at some frame from g on; those of them it
        overlaps from another SUMO lane while still on its first one, which SUMO sees only
        through k's shadow lane)."""
        a = order[pos0[k]:ends[k]]
        a = a[frame[a] >= g]
        lane_a = nearest_lane(d[a], centres)
        same = np.cumprod(lane_a == lane0[k]).astype(bool)  # before its first lane change
        seen, shadow = set(), set()
        for f_, i, ln, sm in zip(frame[a].tolist(), a.tolist(), lane_a.tolist(), same.tolist()):
            now = rows_at(f_)
            now = now[vid[now] != ids[k]]
            hit = _check_overlaps(s[i], length[i], d[i], width[i], d[now], s[now], length[now],
                                  width[now], np.arange(len(now)))
            if len(hit):
                seen.update(vid[now[hit]].tolist())
                if sm:
                    other = nearest_lane(d[now[hit]], centres) != ln
                    shadow.update(vid[now[hit][other]].tolist())
        return seen, shadow

    for k in todo[np.argsort(f0[todo], kind="stable")]:
        f = int(f0[k])
        seen, shadow = later(k, f + 2)
        # the pairs each choice would lose: for one on its own lane, those seen now only
        # at the neighbour's, and the later ones that need the shadow lane; for one on a
        # neighbour lane, those seen now only on its own lane; a neighbour lane is never
        # taken if SUMO would report there a pair the recording does not have
        (p0, r0), (p1, r1) = checked(k, f, lane0[k]), checked(k, f + 1, lane0[k])
        recorded = r0 | r1
        best, cost = lane0[k], len(recorded - (p0 | p1) - seen) + len(shadow)
        for cand in (into[k], 2 * lane0[k] - into[k]):
            if not 0 <= cand < len(centres) or cand == lane1[k]:
                continue
            (p0, _), (p1, _) = checked(k, f, cand), checked(k, f + 1, cand)
            lost = len(recorded - (p0 | p1) - seen)
            if p0 | p1 <= recorded and lost < cost:
                best, cost = cand, lost
        ins[k] = best
    return i0, ins


def _check_overlaps(s, length, y, width, y_o: np.ndarray, s_o: np.ndarray, len_o: np.ndarray,
                    w_o: np.ndarray, ids_o: np.ndarray) -> np.ndarray:
    """Those of ``ids_o`` whose rectangle (front bumper s_o, centre y_o) overlaps the one at
    front bumper ``s``, centre ``y`` (scalars, or arrays row by row): SUMO's collision test
    with collision.mingap-factor 0."""
    hit = (s - length < s_o) & (s_o - len_o < s) & (np.abs(y - y_o) < (width + w_o) / 2)
    return ids_o[hit]


#: y of the FCD entry that takes a vehicle off the network after its last recorded frame:
#: farther from every lane than SUMO's ``--mapmatch.distance`` (100 m), so SUMO 1.28's
#: fcd-replay device (moveToXY, keepRoute 7: may leave the network) takes it off the lanes.
OFF_NETWORK_Y = -5000.0
#: spacing (m) of vehicles that arrive at the network's end on the same lane in one frame
ARRIVAL_SPACING = 10.0


def leave_rows(df: pd.DataFrame, frame1: int, road: Road | None = None,
               info: NetworkInfo | None = None) -> pd.DataFrame:
    """FCD entries that end each vehicle whose data ends before ``frame1``.

    SUMO's fcd-replay device has no end of trajectory (after the last entry the vehicle
    drives on with its car-following model, into the traffic ahead, SUMO 1.28
    MSDevice_FCDReplay::move). One frame after its last row the vehicle is moved off the
    network (``y = OFF_NETWORK_Y``), so it is on the road exactly at its recorded frames.
    Off the network is not enough on its own: SUMO 1.28 takes such a vehicle off its lane
    with ``onRemovalFromNet(TELEPORT)``, which does not clear the sublane model's partial
    occupation of a neighbouring lane (MSVehicle::cleanupFurtherLanes runs only on a
    collision vaporisation or in the destructor), so a vehicle that last straddled a lane
    border stays behind as an invisible obstacle on that lane and the followers that
    reach it are reported as colliding with it (4 pairs on CommonRoad US-101-22). So with
    ``road`` and ``info`` a second entry, one frame later, puts it back at the end of the
    network on its lane's centre (vehicles leaving on the same lane in the same frame
    ``ARRIVAL_SPACING`` apart): there it arrives the ordinary way and SUMO deletes it,
    which clears every lane it occupied. It is off the road in between, never on the
    recorded road after its data."""
    last = df.sort_values(["vehicle_id", "frame"], kind="stable").drop_duplicates(
        "vehicle_id", keep="last")
    last = last[last["frame"] < frame1].copy()
    last["frame"] += 1
    off = last.copy()
    off["d"] = OFF_NETWORK_Y
    if road is None or info is None:
        return off
    back = last.copy()
    back["frame"] += 1
    back["d"] = lane_centres(road)[back["lane"].to_numpy()]
    back = back.sort_values(["frame", "lane", "vehicle_id"], kind="stable")
    rank = back.groupby(["frame", "lane"], sort=False).cumcount().to_numpy()
    back["s"] = info.x_end - ARRIVAL_SPACING * rank
    return pd.concat([off, back], ignore_index=True)


#: rows per piece of the FCD text: bounds the memory of a whole-recording conversion
FCD_CHUNK_ROWS = 50_000


def fcd_xml(df: pd.DataFrame, info: NetworkInfo, frame0: int, dt: float,
            frame1: int | None = None, road: Road | None = None,
            lanes: tuple[np.ndarray, np.ndarray] | None = None) -> str:
    """The recording in SUMO's FCD format (x, y = Tracks s, d; time relative to
    ``frame0``), for ``--device.fcd-replay.files``. With ``frame1`` (the scenario's last
    frame) each vehicle whose data ends earlier gets one more entry that takes it off the
    network and, with ``road``, back at its end to arrive (:func:`leave_rows`). With
    ``road`` (or ``lanes``, :func:`sumo_lanes`) each vehicle's first entry names the lane
    SUMO inserts it on (:func:`insertion_lanes`); without, the data's lane."""
    return "".join(fcd_pieces(df, info, frame0, dt, frame1, road, lanes))


def fcd_pieces(df: pd.DataFrame, info: NetworkInfo, frame0: int, dt: float,
               frame1: int | None = None, road: Road | None = None,
               lanes: tuple[np.ndarray, np.ndarray] | None = None) -> Iterator[str]:
    """:func:`fcd_xml`'s text in pieces of :data:`FCD_CHUNK_ROWS` rows, so a whole NGSIM
    file (~1 M rows) is written without its ~200 MB text (and numpy's fixed-width string
    arrays, ~2 GB) in memory at once. Each row is formatted with Python's ``%``, as
    ``numpy.char.mod`` did before, so the bytes are the same."""
    return fcd_text(fcd_rows(df, info, frame0, dt, frame1, road, lanes))


def fcd_rows(df: pd.DataFrame, info: NetworkInfo, frame0: int, dt: float,
             frame1: int | None = None, road: Road | None = None,
             lanes: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, ...]:
    """The FCD's rows in file order, as arrays (time, new-timestep flag, id, x, y, speed,
    pos, lane): what :func:`fcd_text` formats, prepared once for any number of parts;
    ``lanes`` (:func:`sumo_lanes`) as in :func:`fcd_pieces`."""
    d = df[["vehicle_id", "frame", "s", "d", "v", "lane"]]  # no copy of the other columns
    if lanes is None and road is not None and not d.empty:
        lanes = sumo_lanes(road)
    if lanes is not None and not d.empty:
        rows, ins = insertion_lanes(df[["vehicle_id", "frame", "s", "d", "length", "width"]],
                                    *lanes)
        lane = d["lane"].to_numpy().copy()
        lane[rows] = ins
        d = d.assign(lane=lane)
    if frame1 is not None and not d.empty:
        d = pd.concat([d, leave_rows(d, frame1, road, info)], ignore_index=True)
    # by (frame, vehicle_id), ties in table order: np.lexsort is stable, as the
    # sort_values(kind="stable") it replaces, without a sorted copy of the table
    order = np.lexsort((d["vehicle_id"].to_numpy(), d["frame"].to_numpy()))
    frame = d["frame"].to_numpy()[order]
    s = d["s"].to_numpy()[order]
    new = np.ones(len(frame), dtype=bool)
    new[1:] = frame[1:] != frame[:-1]
    return ((frame - frame0) * dt, new, d["vehicle_id"].to_numpy()[order], s,
            d["d"].to_numpy()[order], np.maximum(d["v"].to_numpy()[order], 0.0),
            s - info.x_start, d["lane"].to_numpy()[order])


def fcd_text(rows: tuple[np.ndarray, ...], part: tuple[int, int] = (0, 1)) -> Iterator[str]:
    """The FCD text of :func:`fcd_rows` in pieces; ``part`` (i, n): the i-th of n
    consecutive runs of pieces only (the header in the first, the end in the last), so n
    processes can format one file whose parts, joined in order, are the same bytes."""
    time, new, *cols = rows
    i_part, n_parts = part
    n_pieces = -(-len(time) // FCD_CHUNK_ROWS)
    first, stop = n_pieces * i_part // n_parts, n_pieces * (i_part + 1) // n_parts
    if i_part == 0:
        yield "<fcd-export>\n"
    veh = (f'        <vehicle id="%d" x="%.4f" y="%.4f" angle="90.00" type="t%d" speed="%.4f" '
           f'pos="%.4f" lane="{EDGE_ID}_%d"/>\n')
    for k0 in range(first * FCD_CHUNK_ROWS, stop * FCD_CHUNK_ROWS, FCD_CHUNK_ROWS):
        k1 = min(k0 + FCD_CHUNK_ROWS, len(time))
        # Python lists of one piece only (a list of 1 M floats is ~32 MB per column)
        vid, x, y, v, pos, lane = (c[k0:k1].tolist() for c in cols)
        t, starts = time[k0:k1].tolist(), new[k0:k1].tolist()
        out = []
        for j in range(k1 - k0):
            if starts[j]:
                if k0 + j:
                    out.append("    </timestep>\n")
                out.append('    <timestep time="%.3f">\n' % t[j])
            i = vid[j]
            out.append(veh % (i, x[j], y[j], i, v[j], pos[j], lane[j]))
        yield "".join(out)
    if i_part == n_parts - 1:
        yield "    </timestep>\n</fcd-export>\n" if len(time) else "</fcd-export>\n"


#: the sumocfg's sublane resolution (m): the sublane model is what lets SUMO see a vehicle
#: reach over its lane's border (and its leaders while it straddles); 0.8 m is the cheapest
#: that keeps every real scene's placement exact and its collision pairs equal to
#: ``sumo-pf replay``'s (tools/perf_sublane.txt: ~2.5x cheaper per step than 0.1 m; off
#: differs on 3 of the 15 US-101 scenes)
SUMOCFG_LATERAL_RESOLUTION = 0.8


def sumocfg_xml(name: str, files: dict[str, str], dt: float, end: float) -> str:
    """A configuration that replays the recording in plain ``sumo`` / ``sumo-gui``: each
    vehicle departs at its first recorded frame and leaves at its last (the FCD's leave
    entries, :func:`leave_rows`); the simulation ends with the recording.

    ``route-steps`` longer than the recording: the fcd-replay device then reads the whole
    FCD file at the start. With SUMO's default (200 s), a run stopped (``--end T``) while
    the device's XML reader is still open crashes at exit (status 245, SIGSEGV, no message;
    measured with SUMO 1.28 on a 501 s recording, any T < 200 s).

    ``default.departspeed 0``: the fcd-replay device inserts each vehicle at its first
    entry's lane position but not at its speed (SUMO 1.28 MSDevice_FCDReplay: the
    departSpeed it sets is not marked as given), so SUMO's default, the type's
    ``desiredMaxSpeed`` (30 m/s), was used, and the drop to the recorded speed one frame
    later printed an "emergency braking" warning per vehicle (39 on the bundled sample).
    From 0 the step to the recorded speed is no braking; the rou.xml's vehicles give their
    own departSpeed, so a model run is unchanged. The first frame of each vehicle is the
    one plain SUMO does not replay exactly: its speed (0) and its lateral position (the
    centre of its insertion lane, :func:`insertion_lanes`; the device gives no
    departPosLat); from its second frame on every vehicle is where the recording has it
    (to the FCD's 0.1 mm)."""
    return (f'<configuration>\n'
            f'    <input>\n'
            f'        <net-file value={quoteattr(files["net"])}/>\n'
            f'        <additional-files value={quoteattr(files["vtypes"])}/>\n'
            f'        <route-steps value="{math.ceil(end) + 1:d}"/>\n'
            f'    </input>\n'
            f'    <time>\n'
            f'        <begin value="0"/>\n'
            f'        <end value="{end:.3f}"/>\n'
            f'        <step-length value="{dt:g}"/>\n'
            f'    </time>\n'
            f'    <processing>\n'
            f'        <step-method.ballistic value="true"/>\n'
            f'        <collision.action value="warn"/>\n'
            f'        <collision.mingap-factor value="0"/>\n'
            f'        <time-to-teleport value="-1"/>\n'
            f'        <insertion-checks value="none"/>\n'
            f'        <lateral-resolution value="{SUMOCFG_LATERAL_RESOLUTION:g}"/>\n'
            f'        <default.speeddev value="0"/>\n'
            f'        <default.departspeed value="0"/>\n'
            f'    </processing>\n'
            f'    <report>\n'
            f'        <no-step-log value="true"/>\n'
            f'    </report>\n'
            f'    <fcd_replay_device>\n'
            f'        <device.fcd-replay.files value={quoteattr(files["fcd"])}/>\n'
            f'    </fcd_replay_device>\n'
            f'</configuration>\n')


#: the stem of every SUMO file of a scenario folder (``scenario.sumocfg``, ...): one fixed
#: name, beside ``scenario.json``, so ``sumo-gui -c FOLDER/scenario.sumocfg`` works for any
#: folder, also after it was renamed or copied; the scenario's name stays in the manifest.
FILE_STEM = "scenario"


def file_names(stem: str = FILE_STEM) -> dict[str, str]:
    """Role -> file name of a scenario's SUMO files."""
    return {"net": f"{stem}.net.xml", "vtypes": f"{stem}.vtypes.xml", "rou": f"{stem}.rou.xml",
            "fcd": f"{stem}.fcd.xml", "cfg": f"{stem}.sumocfg"}


def write_fcd_text(path: Path, rows: tuple[np.ndarray, ...], part: tuple[int, int] = (0, 1),
                   mode: str = "w") -> None:
    """Write :func:`fcd_text` (one ``part`` of it) to ``path``, piece by piece."""
    with open(path, mode, encoding="utf-8") as f:
        for piece in fcd_text(rows, part):
            f.write(piece)


def write_all(out: Path, name: str, df: pd.DataFrame, road: Road, info: NetworkInfo,
              frame0: int, frame1: int, dt: float,
              write_fcd: Callable[[Path, tuple[np.ndarray, ...]], None] = write_fcd_text
              ) -> dict[str, str]:
    """Write vtypes, rou, fcd and sumocfg into ``out``; return role -> file name
    (:func:`file_names`). ``write_fcd(path, rows)`` writes the FCD first, so what it
    leaves running (convert's formatting processes, :mod:`sumo_pf.scenario.writing`)
    overlaps the other files."""
    files = file_names()
    net = out / files["net"]
    lanes = sumo_lanes(road, net if net.exists() else None)
    write_fcd(out / files["fcd"], fcd_rows(df, info, frame0, dt, frame1, road, lanes))
    (out / files["vtypes"]).write_text(vtypes_xml(df, dt), encoding="utf-8")
    (out / files["rou"]).write_text(routes_xml(df, road, info, frame0, dt), encoding="utf-8")
    (out / files["cfg"]).write_text(sumocfg_xml(name, files, dt, (frame1 - frame0 + 1) * dt),
                                    encoding="utf-8")
    return files
