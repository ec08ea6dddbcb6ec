"""Bounds on the work a replay does, checked against the data before anything is allocated.

Why: a replay steps SUMO once per frame and keeps per-frame arrays, so the frame range
is work and memory. It comes from the user (``--t0/--t1``, refused outside the scenario)
or from the data's own frame numbers (a corrupt time step makes frames 0..1e12 out of a
few rows); both are checked here, with a one-line message, before the replay allocates
(``replay --t1 1e9`` used to ask for 74.5 GiB). Also: where recorded positions lie off
the network, the one cause of a lost vehicle or a SUMO crash that can be checked from the
input.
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


def window_frames(tracks: Tracks, t0: float | None, t1: float | None,
                  names: tuple[str, str] = ("t0", "t1")) -> tuple[int, int]:
    """(frame0, frame1) of the replay window ``t0..t1``: seconds from the
    scenario's start (its first frame; None = the first / last frame), the one clock of
    every time option (``replay --t0/--t1``, ``estimate --window``, ``run --t0``).

    A time outside the scenario, a non-finite one, and ``t1`` before ``t0`` are refused
    with a message naming the option (``names``, e.g. ``("--t0", "--t1")``) and the
    scenario's span in both clocks (they used to be clipped to the data with a note)."""
    dt = float(tracks.dt)
    f_min, f_max = tracks.frames
    span = (f"the scenario spans 0..{(f_max - f_min) * dt:g} s from its start "
            f"(recording time {f_min * dt:g}..{f_max * dt:g} s)")
    n0, n1 = names
    for name, t in ((n0, t0), (n1, t1)):
        if t is not None and not math.isfinite(float(t)):
            raise InputError(f"{name} must be a finite time in s, not {float(t)!r}")
    if t0 is not None and t1 is not None and float(t1) < float(t0):
        raise InputError(f"{n1} {float(t1):g} s is before {n0} {float(t0):g} s")
    frames = []
    for name, t, default in ((n0, t0, f_min), (n1, t1, f_max)):
        if t is None:
            frames.append(default)
            continue
        k = float(t) / dt
        if not -0.5 < k < f_max - f_min + 0.5:  # within half a frame of the scenario
            raise InputError(f"{name} {float(t):g} s is outside the scenario: {span}")
        frames.append(f_min + int(round(k)))
    return frames[0], frames[1]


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
