"""Bounds on the work a replay does, checked against the data before anything is allocated.

Why: a replay steps SUMO once per frame and keeps per-frame arrays, so the frame range
is work and memory. It comes from the user (``--t0/--t1``) or from the data's own frame
numbers (a corrupt time step makes frames 0..1e12 out of a few rows); both are checked
here, with a one-line message, before the replay allocates (``replay --t1 1e9`` used to ask
for 74.5 GiB). Also: where recorded positions lie off the network, the one cause of a lost
vehicle or a SUMO crash that can be checked from the input.
"""
from __future__ import annotations

import math

from sumo_pf.data.tracks import Road, Tracks
from sumo_pf.errors import InputError
from sumo_pf.sumo.network import NetworkInfo

#: a frame window may hold this many frames per recorded row (plus SLACK_FRAMES) before it
#: counts as implausibly sparse: real recordings have every vehicle at every frame
FRAMES_PER_ROW = 10
SLACK_FRAMES = 10_000


def window_frames(tracks: Tracks, t0: float | None, t1: float | None) -> tuple[int, int, list[str]]:
    """(frame0, frame1, notes) of the replay window ``t0..t1`` (Tracks time, s; None = the
    data's first / last frame), clipped to the data's extent (each clip is a note). Refuses
    a non-finite time, ``t1 < t0``, and a window that misses the data entirely."""
    dt = float(tracks.dt)
    f_min, f_max = tracks.frames
    span = f"the data span t = {f_min * dt:g}..{f_max * dt:g} s"
    for name, t in (("t0", t0), ("t1", t1)):
        if t is not None and not math.isfinite(float(t)):
            raise InputError(f"{name} must be a finite time in s, not {float(t)!r}")
    if t0 is not None and t1 is not None and float(t1) < float(t0):
        raise InputError(f"t1 = {float(t1):g} s is before t0 = {float(t0):g} s")
    if t0 is not None and float(t0) / dt > f_max + 0.5:
        raise InputError(f"t0 = {float(t0):g} s is after the data's end ({span})")
    if t1 is not None and float(t1) / dt < f_min - 0.5:
        raise InputError(f"t1 = {float(t1):g} s is before the data's start ({span})")
    notes = []
    frame0, frame1 = f_min, f_max
    if t0 is not None:
        frame0 = int(round(float(t0) / dt))
        if frame0 < f_min:
            notes.append(f"t0 = {float(t0):g} s is before the data's start; replayed from "
                         f"t = {f_min * dt:g} s ({span})")
            frame0 = f_min
    if t1 is not None:
        frame1 = int(round(float(t1) / dt))
        if frame1 > f_max:
            notes.append(f"t1 = {float(t1):g} s is after the data's end; replayed to "
                         f"t = {f_max * dt:g} s ({span})")
            frame1 = f_max
    return frame0, frame1, notes


def check_steps(frame0: int, frame1: int, rows: int) -> None:
    """Refuse a frame window far longer than its rows can fill (see the module doc)."""
    n = frame1 - frame0 + 1
    if n > FRAMES_PER_ROW * rows + SLACK_FRAMES:
        raise InputError(f"frames {frame0}..{frame1} ({n} steps) hold only {rows} recorded "
                         "row(s): the recording's frame numbers or time step are implausible "
                         "(a replay steps SUMO once per frame)")


def _lateral(road: Road) -> tuple[float, float]:
    return min(l.d_right for l in road.lanes), max(l.d_left for l in road.lanes)


def off_network(road: Road, network: NetworkInfo, s: float, d: float) -> str | None:
    """Why the front bumper ``s`` / centre ``d`` lies off the network's lanes, or None."""
    d_lo, d_hi = _lateral(road)
    if not network.x_start <= s <= network.x_end:
        return f"the network spans s = {network.x_start:g}..{network.x_end:g} m"
    if not d_lo <= d <= d_hi:
        return f"the lanes span d = {d_lo:g}..{d_hi:g} m"
    return None


def data_off_network(tracks: Tracks, network: NetworkInfo) -> str | None:
    """A hint for a SUMO crash, given only when it holds: the data place vehicles far off
    the network (beyond the road's own length or width from it)."""
    df = tracks.df
    if df.empty:
        return None
    d_lo, d_hi = _lateral(tracks.road)
    width, length = d_hi - d_lo, network.length
    s_lo, s_hi = float(df["s"].min()), float(df["s"].max())
    dd_lo, dd_hi = float(df["d"].min()), float(df["d"].max())
    if s_lo < network.x_start - length or s_hi > network.x_end + length:
        return (f"the data place vehicles far off the network (s = {s_lo:.6g}..{s_hi:.6g} m; "
                f"the network spans {network.x_start:g}..{network.x_end:g} m): check the recording")
    if dd_lo < d_lo - width or dd_hi > d_hi + width:
        return (f"the data place vehicles far off the network (d = {dd_lo:.6g}..{dd_hi:.6g} m; "
                f"the lanes span {d_lo:g}..{d_hi:g} m): check the recording")
    return None
