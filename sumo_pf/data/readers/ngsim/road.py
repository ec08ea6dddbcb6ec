"""Where an NGSIM file was recorded and the road it describes.

The location decides the lane layout (known freeways keep every main lane, even an empty
one, and know their ramps); lane borders are estimated from ``Local_X`` where the layout
has it, else 12 ft lanes are assumed. NGSIM lane 1 (leftmost) becomes the highest SUMO index.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from sumo_pf.data.readers.ngsim.common import DEFAULT_LANE_WIDTH, LOCATIONS
from sumo_pf.data.tracks import Lane, Road
from sumo_pf.errors import InputError


def detect_location(df: pd.DataFrame, given: str | None, path: Any = None) -> tuple[str, str]:
    """(location, how it was decided) from the ``location=`` option (``--location``), else
    the State-Plane coordinates: I-80 is in California zone III at ~(6.04e6, 2.13e6) ft,
    US-101 and Lankershim in zone V at ~(6.45e6, 1.87e6) ft, told apart by the lane labels;
    Peachtree in Georgia West at ~(2.23e6, 1.37e6) ft. An option that contradicts the
    coordinates is refused: it would lay the wrong freeway's lanes over the data."""
    found, how = _from_coordinates(df)
    if given and found and given != found:
        raise InputError(f"--location {given} contradicts the file: its coordinates place it on "
                         f"{found} ({how}); leave --location out", file=path, column="Global_X")
    if given:
        return given, "the location= option"
    return found, how


def _from_coordinates(df: pd.DataFrame) -> tuple[str, str]:
    if "Global_X" in df:
        gx = float(np.median(df["Global_X"].to_numpy()))
        gy = float(np.median(df["Global_Y"].to_numpy()))
        labels = set(np.unique(df["Lane_ID"].to_numpy()).astype(int).tolist())
        if 5.9e6 < gx < 6.2e6 and 2.0e6 < gy < 2.25e6:
            return "i-80", "Global_X/Global_Y (California State Plane zone III, Emeryville)"
        if 6.3e6 < gx < 6.6e6 and 1.8e6 < gy < 1.95e6:
            if labels <= set(range(1, 9)):
                return "us-101", "Global_X/Global_Y (Los Angeles) and lane labels 1-8"
            return "lankershim", "Global_X/Global_Y (Los Angeles) and turn-bay lane labels"
        if 2.1e6 < gx < 2.35e6 and 1.3e6 < gy < 1.45e6:
            return "peachtree", "Global_X/Global_Y (Georgia State Plane, Atlanta)"
    return "", "unknown (no Location column, option or known coordinates)"


def refuse_lane_labels(raw: pd.DataFrame, path: Any, location: str, column: str) -> None:
    """On a freeway whose lane layout is known (US-101, I-80), a Lane_ID that is not one of
    its lanes is damage, refused naming its line and column. The real files hold only the
    layouts' labels (I-80 1-7 and 9 in Coifman & Li's re-extraction, US-101 1-8); the
    arterials (Lankershim, Peachtree) have no fixed layout: their labels must be of
    :data:`ARTERIAL_LABELS`."""
    info = LOCATIONS.get(location)
    if raw.empty:
        return
    lane = raw["Lane_ID"].to_numpy()
    if info and info["order"]:
        allowed = np.asarray(info["order"], dtype=float)
        what = ", ".join(str(l) for l in info["order"])
    else:  # arterials: through lanes, then turn bays (1x left, 3x right) in NGSIM's coding
        allowed = np.asarray(ARTERIAL_LABELS, dtype=float)
        what = "0-9, 11-19, 31-39"
    bad = ~np.isin(lane, allowed)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        name = info["name"] if info else location
        raise InputError(f"lane {lane[i]:g} is not a lane of {name} (lanes {what})", file=path,
                         row=int(raw["_row"].iloc[i]), column=column)


#: lane labels an arterial study area may hold: 0 (inside an intersection), through lanes
#: 1-9 from the left, left-turn bays 11-19 and right-turn bays 31-39 (the real Peachtree
#: rows hold 1, 2 and 11)
ARTERIAL_LABELS = tuple(range(0, 10)) + tuple(range(11, 20)) + tuple(range(31, 40))


def lane_order(df: pd.DataFrame, location: str) -> tuple[list[int], dict[int, str], list[str]]:
    """NGSIM labels from left to right and the kind of each; known freeways use their
    layout (all main lanes kept even if empty), others are ordered by observed position."""
    present = sorted(int(x) for x in np.unique(df["source_lane"].to_numpy()))
    info = LOCATIONS.get(location)
    notes: list[str] = []
    if info and info["order"]:
        order = [l for l in info["order"] if l in present or l <= info["main"]]
        unknown = [l for l in present if l not in info["order"]]
        if unknown:
            notes.append(f"lane label(s) {unknown} are not in the {location} layout; "
                         "placed right of the others as 'aux'")
            order += unknown
        kinds = {l: info["kinds"].get(l, "main" if l <= info["main"] else "aux") for l in order}
        return order, kinds, notes
    if df["_has_x"].iloc[0]:
        centre = df.groupby("source_lane")["d"].median()
        order = sorted(present, key=lambda l: (-centre[l], l))
        notes.append("lanes ordered left to right by their median lateral position")
    else:
        order = present
    return order, {l: "main" for l in order}, notes


def _centres_and_width(df: pd.DataFrame, order: list[int], kinds: dict[int, str],
                       has_x: bool) -> tuple[list[float], float]:
    """Median lateral position of each lane (NaN when unknown or seen < 5 times) and the
    typical main-lane width (median spacing of neighbouring centres, else 12 ft)."""
    centre = df.groupby("source_lane")["d"].median() if has_x else pd.Series(dtype=float)
    counts = df.groupby("source_lane").size()
    c = [float(centre[l]) if has_x and l in centre.index and counts[l] >= 5 else math.nan
         for l in order]
    mains = [k for k, l in enumerate(order) if kinds[l] == "main"]
    diffs = [c[k] - c[k + 1] for k in mains[:-1] if k + 1 in mains
             and not math.isnan(c[k]) and not math.isnan(c[k + 1])]
    w0 = float(np.median(diffs)) if diffs else DEFAULT_LANE_WIDTH
    if not 2.5 <= w0 <= 5.5:
        w0 = DEFAULT_LANE_WIDTH
    return c, w0


def build_road(df: pd.DataFrame, order: list[int], kinds: dict[int, str], has_x: bool,
               from_left_edge: bool, location: str
               ) -> tuple[Road, dict[int, int], float, list[str]]:
    """Lanes with borders estimated from the lateral positions (12 ft lanes otherwise) and
    s-extents from the data; label -> SUMO index (leftmost label = highest index); the
    shift to subtract from ``d`` so the left edge is at ``d = 0``."""
    notes: list[str] = []
    n = len(order)
    index = {lab: n - 1 - k for k, lab in enumerate(order)}
    c, w0 = _centres_and_width(df, order, kinds, has_x)
    if has_x:
        notes.append(f"lane borders estimated from Local_X (typical width {w0:.2f} m)")
    else:
        notes.append(f"no lateral positions in the data: {DEFAULT_LANE_WIDTH} m (12 ft) lanes "
                     "assumed and every vehicle put at its lane centre")
    # NGSIM's Local_X = 0 is the left edge; otherwise put the left edge half a lane left of
    # the leftmost lane's centre and shift everything so that edge is d = 0
    shift = 0.0 if from_left_edge or math.isnan(c[0]) else c[0] + w0 / 2
    c = [x - shift for x in c]
    left = 0.0
    s = df["s"].to_numpy()
    s_back = s - df["length"].to_numpy()
    s_min, s_max = float(np.floor(s_back.min())) + 0.0, float(np.ceil(s.max())) + 0.0
    lanes = []
    for k, lab in enumerate(order):
        right = left - w0
        if k + 1 < n and not math.isnan(c[k]) and not math.isnan(c[k + 1]):
            mid = 0.5 * (c[k] + c[k + 1])
            if 2.0 <= left - mid <= 6.0:
                right = mid
        elif not math.isnan(c[k]) and 2.5 <= 2 * (left - c[k]) <= 5.5:
            right = left - 2 * (left - c[k])
        if kinds[lab] == "main":
            s0, s1 = s_min, s_max
        else:
            m = df["source_lane"].to_numpy() == lab
            s0 = float(np.floor(s_back[m].min())) if m.any() else s_min
            s1 = float(np.ceil(s[m].max())) + 0.0 if m.any() else s_max
        lanes.append(Lane(index=index[lab], width=round(left - right, 4), d_right=round(right, 4),
                          d_left=round(left, 4), s_start=s0, s_end=s1, kind=kinds[lab],
                          source_lane=lab))
        left = right
    lanes.sort(key=lambda l: l.index)
    info = LOCATIONS.get(location, {})
    name = info.get("name", location or "road")
    limit = info.get("speed_limit")
    if limit:
        notes.append(f"speed limit {limit} m/s (65 mph, the posted limit of {name}; the file has none)")
    return (Road(lanes=tuple(lanes), s_min=s_min, s_max=s_max, speed_limit=limit, name=name), index, shift,
            notes)
