"""Exact replay of a recording in libsumo, as a reusable stepping engine.

:class:`ReplayEngine` keeps SUMO in step with the recording: every NON-target vehicle is
moved each step to its recorded next state (moveToXY + setSpeed: exact), vehicles enter
at their first frame at their recorded state and leave after their last one. Targets are
inserted at their recorded state too but then left to the caller (the closed loop drives
them). :func:`replay` is the all-vehicles-replayed use, and proves the chain is exact.

SUMO time: the engine's first frame ``frame0`` is reached after the first step, so SUMO
time ``(frame - frame0 + 1) * dt`` is frame ``frame``.
"""
from __future__ import annotations

from typing import Iterable

import numpy as np
import pandas as pd

from sumo_pf.errors import InputError
from sumo_pf.sumo.isolation import run_isolated, should_isolate
from sumo_pf.sumo.network import NetworkInfo
from sumo_pf.sumo.files import sumo_vclass, type_id
from sumo_pf.sumo.session import InsertionError, SumoSession
from sumo_pf.sumo.window import check_steps, data_off_network, off_network, window_frames
from sumo_pf.data.tracks import Tracks


class ReplayError(RuntimeError):
    """SUMO lost or misplaced a replayed vehicle (never silently). ``left_network``: every
    lost vehicle drove past the end of the network (SUMO's arrival), a known cause."""

    def __init__(self, message: str, left_network: bool = False) -> None:
        super().__init__(message)
        self.left_network = left_network


def frame_of(tracks: Tracks, t: float | None, default: int) -> int:
    """Tracks time (s) -> frame; ``None`` -> ``default``."""
    return default if t is None else int(round(float(t) / tracks.dt))


class ReplayEngine:
    """Drive ``session`` along ``tracks`` from ``frame0`` to ``frame1``.

    ``targets`` (Tracks vehicle ids) are inserted at their recorded entry state and put
    under external control (``control_targets``) but never moved; with ``keep_targets``
    they stay after their last recorded frame until :meth:`remove`.
    """

    def __init__(self, session: SumoSession, tracks: Tracks, network: NetworkInfo,
                 frame0: int | None = None, frame1: int | None = None,
                 vehicles: Iterable[int] | None = None, targets: Iterable[int] = (),
                 control_targets: bool = True, keep_targets: bool = True) -> None:
        self.session = session
        self.network = network
        f_min, f_max = tracks.frames
        self.frame0 = f_min if frame0 is None else int(frame0)
        self.frame1 = f_max if frame1 is None else int(frame1)
        if self.frame1 < self.frame0:
            raise InputError(f"empty replay window: frames {self.frame0}..{self.frame1}")
        df = tracks.df
        keep = df["frame"].between(self.frame0, self.frame1).to_numpy()
        if vehicles is not None:
            keep &= df["vehicle_id"].isin(list(vehicles)).to_numpy()
        df = df[keep].sort_values(["frame", "vehicle_id"], kind="stable")
        if df.empty:
            raise InputError(f"no recorded vehicle in frames {self.frame0}..{self.frame1}")
        check_steps(self.frame0, self.frame1, len(df))  # before allocating per frame
        self._tracks = tracks
        self.ids, vidx = np.unique(df["vehicle_id"].to_numpy(), return_inverse=True)
        self.sids = [str(int(v)) for v in self.ids]
        self._vidx = vidx
        self._frame = df["frame"].to_numpy()
        self._s = df["s"].to_numpy(dtype=float)
        self._d = df["d"].to_numpy(dtype=float)
        self._v = np.maximum(df["v"].to_numpy(dtype=float), 0.0)
        self._lane = df["lane"].to_numpy()
        frames = np.arange(self.frame0, self.frame1 + 1)
        self._bounds = np.searchsorted(self._frame, np.append(frames, self.frame1 + 1))
        first = df.drop_duplicates("vehicle_id")
        self._type = {}
        for vid, length, width, vc in zip(first["vehicle_id"], first["length"], first["width"],
                                          first["vclass"]):
            self._type[int(vid)] = session.ensure_type(type_id(vid), length, width, sumo_vclass(vc),
                                                       max_speed=network.lane_speed)
        self.is_target = np.isin(self.ids, np.asarray(list(targets), dtype=np.int64))
        self.control_targets = control_targets
        self.keep_targets = keep_targets
        self.in_sim = np.zeros(len(self.ids), dtype=bool)
        self.frame: int | None = None  # the frame SUMO is at (None before start)
        self.collisions: list[tuple[int, str, str]] = []

    # -- recorded rows -------------------------------------------------------------------
    def rows(self, frame: int) -> slice:
        k = frame - self.frame0
        return slice(int(self._bounds[k]), int(self._bounds[k + 1]))

    def recorded(self, frame: int) -> pd.DataFrame:
        r = self.rows(frame)
        return pd.DataFrame({"vehicle_id": self.ids[self._vidx[r]], "frame": self._frame[r],
                             "s": self._s[r], "d": self._d[r], "v": self._v[r], "lane": self._lane[r]})

    @property
    def present(self) -> list[str]:
        """SUMO ids of the vehicles the engine has in the simulation now."""
        return [self.sids[i] for i in np.flatnonzero(self.in_sim)]

    @property
    def done(self) -> bool:
        return self.frame is not None and self.frame >= self.frame1

    # -- stepping ------------------------------------------------------------------------
    def _advance_to(self, frame: int) -> None:
        s = self.session
        r = self.rows(frame)
        idx = self._vidx[r]
        next_present = np.zeros(len(self.ids), dtype=bool)
        next_present[idx] = True
        leaving = self.in_sim & ~next_present
        if self.keep_targets:
            leaving &= ~self.is_target
        gone = np.flatnonzero(leaving)
        if len(gone):
            s.remove([self.sids[i] for i in gone])
            self.in_sim[gone] = False
        entering = ~self.in_sim[idx]
        x_start = self.network.x_start
        for j in np.flatnonzero(entering):
            i, row = idx[j], r.start + j
            vid = self.sids[i]
            control = (not self.is_target[i]) or self.control_targets
            s.add_vehicle(vid, self._type[int(self.ids[i])], int(self._lane[row]),
                          self._s[row] - x_start, self._v[row], x=self._s[row], y=self._d[row],
                          control=control)
        self.in_sim[idx] = True
        move = ~entering & ~self.is_target[idx]
        rows = np.flatnonzero(move) + r.start
        s.move_to([self.sids[i] for i in idx[move]], self._s[rows], self._d[rows], self._v[rows])
        try:
            s.step()
        except InsertionError as exc:
            self._lost(frame, exc.missing, what="did not insert")
        self.frame = frame
        for a, b in s.collisions():
            self.collisions.append((frame, a, b))
        n_sumo = len(s.vehicle_ids())
        if n_sumo != int(self.in_sim.sum()):
            self._lost(frame, sorted(set(self.present) - set(s.vehicle_ids())))

    def _lost(self, frame: int, lost: list[str], what: str = "lost") -> None:
        """Raise the ReplayError for ``lost``, with the cause only where it is checked:
        SUMO's arrival list (drove past the network's end) or a recorded position off
        the network's lanes."""
        arrived = set(self.session.libsumo.simulation.getArrivedIDList())
        if lost and what == "lost" and set(lost) <= arrived:
            raise ReplayError(f"frame {frame}: vehicle(s) {lost[:10]} drove past the end of the "
                              f"network (x = {self.network.x_end:g} m) and left it",
                              left_network=True)
        r = self.rows(frame)
        rec = {self.sids[i]: (s_, d_) for i, s_, d_ in
               zip(self._vidx[r], self._s[r], self._d[r])}
        off = [(v, rec[v]) for v in lost if v in rec and
               off_network(self._tracks.road, self.network, *rec[v]) is not None]
        if off:
            v, (s_, d_) = off[0]
            why = (f"; vehicle {v}'s recorded position (s={s_:.6g} m, d={d_:.6g} m) is off the "
                   f"network's lanes ({off_network(self._tracks.road, self.network, s_, d_)})")
        else:
            why = "; SUMO gave no reason"
        raise ReplayError(f"frame {frame}: SUMO {what} vehicle(s) {lost[:10]}{why}")

    def start(self) -> None:
        """Insert the vehicles present at ``frame0``; after this SUMO is at ``frame0``."""
        if self.frame is not None:
            raise RuntimeError("engine already started")
        self._advance_to(self.frame0)

    def step(self) -> None:
        """Advance one frame: non-targets to their recorded next state, entries, exits."""
        if self.frame is None:
            raise RuntimeError("call start() first")
        if self.done:
            raise RuntimeError(f"replay window ends at frame {self.frame1}")
        self._advance_to(self.frame + 1)

    def remove(self, vehicle_ids: Iterable[int]) -> None:
        """Take vehicles (e.g. finished targets) out of the simulation now."""
        pos = np.searchsorted(self.ids, np.asarray(list(vehicle_ids), dtype=np.int64))
        pos = pos[self.in_sim[pos]]
        self.session.remove([self.sids[i] for i in pos])
        self.in_sim[pos] = False

    def sumo_state(self) -> pd.DataFrame:
        """What SUMO holds now for the engine's vehicles, in the Tracks frame."""
        present = np.flatnonzero(self.in_sim)
        sids = [self.sids[i] for i in present]
        xy = self.session.positions(sids)
        return pd.DataFrame({"vehicle_id": self.ids[present], "frame": self.frame,
                             "s_sumo": xy[:, 0], "d_sumo": xy[:, 1],
                             "v_sumo": self.session.speeds(sids), "lane_sumo": self.session.lanes(sids)})


def _overlap(tracks: Tracks, frame: int, a: int, b: int, lateral_frame: int | None = None) -> bool:
    """Do the recorded rectangles of vehicles a and b overlap at ``frame`` (with the
    lateral positions of ``lateral_frame``, default the same frame)?"""
    df = tracks.df
    lf = frame if lateral_frame is None else lateral_frame
    rows = df[(df["frame"] == frame) & df["vehicle_id"].isin([a, b])].sort_values("vehicle_id")
    lat = df[(df["frame"] == lf) & df["vehicle_id"].isin([a, b])].sort_values("vehicle_id")
    if len(rows) != 2 or len(lat) != 2:
        return False
    (s1, l1, w1), (s2, l2, w2) = rows[["s", "length", "width"]].to_numpy()
    d1, d2 = lat["d"].to_numpy()
    return bool((s1 - l1 < s2 and s2 - l2 < s1) and abs(d1 - d2) < (w1 + w2) / 2)


def classify_collisions(tracks: Tracks, collisions: list[tuple[int, str, str]]) -> dict[str, int]:
    """Distinct SUMO collision pairs, split into: overlapping in the data at the frame
    SUMO reported them; a lane-change artefact (SUMO checks collisions after the
    longitudinal move and before the lateral one, so a vehicle jumping lanes in one frame,
    as in data without lateral positions, is checked at its old lateral position); and the
    rest, which would be a replay bug."""
    first: dict[tuple[str, str], int] = {}
    for f, a, b in collisions:
        first.setdefault((a, b), f)
    counts = {"collisions": len(first), "collisions_in_data": 0, "collisions_lane_change_artefact": 0,
              "collisions_not_in_data": 0}
    for (a, b), f in first.items():
        if _overlap(tracks, f, int(a), int(b)):
            counts["collisions_in_data"] += 1
        elif _overlap(tracks, f, int(a), int(b), lateral_frame=f - 1):
            counts["collisions_lane_change_artefact"] += 1
        else:
            counts["collisions_not_in_data"] += 1
    return counts


def replay(scenario, t0: float | None = None, t1: float | None = None,
           vehicles: Iterable[int] | None = None, seed: int = 42,
           isolate: bool | None = None, names: tuple[str, str] = ("t0", "t1")) -> pd.DataFrame:
    """Replay ``scenario`` exactly from ``t0`` to ``t1`` (seconds from the scenario's
    start, as every time option; None = its first / last frame; outside the scenario:
    refused, naming ``names``) and return per (vehicle, frame) the recorded and the
    SUMO-side s, d, v, lane and the position error, with ``time`` (s from the scenario
    start) and ``recording_time`` (the recording's own clock) of the frame.
    ``df.attrs`` holds the counters: teleports, pending, emergency_braking, max_error,
    lane_mismatch (rows where SUMO's lane differs from the data's label) and the collision
    counts of :func:`classify_collisions`. ``isolate``: run SUMO in a child process
    (default: yes, unless this process already is one, see
    :func:`sumo_pf.sumo.isolation.should_isolate`)."""
    tracks = scenario.tracks
    frame0, frame1 = window_frames(tracks, t0, t1, names)
    vehicles = None if vehicles is None else [int(v) for v in vehicles]
    args = (scenario.net_file, tracks, scenario.network, frame0, frame1, vehicles, seed)
    if should_isolate(isolate):
        net = scenario.network
        sim, attrs, collisions = run_isolated(_run_replay, *args,
                                              diagnose=lambda: data_off_network(tracks, net))
    else:
        sim, attrs, collisions = _run_replay(*args)
    rec = tracks.df[["vehicle_id", "frame", "s", "d", "v", "lane"]]
    res = sim.merge(rec, on=["vehicle_id", "frame"], how="left", validate="one_to_one")
    res["error"] = np.hypot(res["s_sumo"] - res["s"], res["d_sumo"] - res["d"])
    dt, f_min = float(tracks.dt), int(tracks.frames[0])
    res.insert(2, "time", np.round((res["frame"].to_numpy() - f_min) * dt, 9))
    res.insert(3, "recording_time", np.round(res["frame"].to_numpy() * dt, 9))
    res.attrs.update(attrs, **classify_collisions(tracks, collisions),
                     max_error=float(res["error"].max()) if len(res) else 0.0,
                     lane_mismatch=int((res["lane_sumo"] != res["lane"]).sum()))
    return res


def _run_replay(net_file, tracks: Tracks, network: NetworkInfo, frame0: int, frame1: int,
                vehicles: list[int] | None,
                seed: int) -> tuple[pd.DataFrame, dict, list[tuple[int, str, str]]]:
    """The libsumo part of :func:`replay` (what runs in the child): SUMO's states per
    frame, its counters and the collisions."""
    out = []
    with SumoSession() as session:
        session.start(net_file, tracks.dt, seed=seed)
        eng = ReplayEngine(session, tracks, network, frame0, frame1, vehicles)
        try:
            eng.start()
            out.append(eng.sumo_state())
            while not eng.done:
                eng.step()
                out.append(eng.sumo_state())
        except ReplayError as exc:
            raise InputError(f"the replay failed: {exc}") from None
        attrs = {"teleports": session.teleports(), "pending": len(session.pending())}
        session.close()  # flushes the warning log
        attrs["emergency_braking"] = session.emergency_braking_count()
        collisions = list(eng.collisions)
    return pd.concat(out, ignore_index=True), attrs, collisions
