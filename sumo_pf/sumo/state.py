"""Reading vehicles' state from SUMO for a controller, and handing vehicles to SUMO's model.

Why direct getters and not subscriptions: in libsumo they are faster. Bound methods and
the values that never change (minGap, sizes) are cached, because this is the closed
loop's hot path (every target, every step).

Leaders: SUMO's ``getLeader`` is lane based, so in the sublane model a vehicle riding the
lane line (a truck, say) is the "leader" of the car beside it in the next lane, with a
negative gap, though they never touch. :class:`Leaders` is the one leader lookup: SUMO's
lane leader when the footprints overlap sideways, else the nearest vehicle ahead whose
footprint does. Vehicle ids follow :mod:`sumo_pf.sumo.session` (``str`` of the Tracks id).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

from sumo_pf.sumo.session import NO_CHECKS, SumoSession

#: look-ahead for getLeader (m): the IDM interaction term is negligible beyond it.
LEADER_DIST = 1000.0
#: the gap a controller sees when SUMO reports no leader.
NO_GAP = np.inf
#: speed mode with all of SUMO's safety checks (its default)
SAFE_SPEED_MODE = 31


class Leaders:
    """Leader and bumper-to-bumper gap of a vehicle, with the sideways-overlap rule.

    SUMO's getLeader subtracts the ego's minGap; it is added back so the gap is the one
    the IDM uses (and :func:`sumo_pf.data.tracks.gaps` computes). ``relinked`` counts the
    lookups where SUMO's lane leader did not overlap the ego sideways."""

    def __init__(self, session: SumoSession, dist: float = LEADER_DIST) -> None:
        v = session.libsumo.vehicle
        self._v = v
        self.get_pos, self.get_leader, self.get_ids = v.getPosition, v.getLeader, v.getIDList
        self.dist = dist
        self._size: dict[str, tuple[float, float]] = {}  # id -> (length, width); never changes
        self.relinked = 0

    def find(self, vid: str, x: float, y: float, width: float,
             min_gap: float) -> tuple[str, float] | None:
        """(leader id, gap) of ``vid`` at front bumper ``x``, lateral centre ``y``, or None."""
        res = self.get_leader(vid, self.dist)
        if res is not None and res[0] and not self._overlaps(res[0], y, width):
            self.relinked += 1
            return self._overlap_leader(vid, x, y, width)
        return None if res is None or not res[0] else (res[0], res[1] + min_gap)

    def size(self, vid: str) -> tuple[float, float]:
        got = self._size.get(vid)
        if got is None:
            got = self._size[vid] = (self._v.getLength(vid), self._v.getWidth(vid))
        return got

    def _overlaps(self, other: str, y: float, width: float) -> bool:
        return abs(self.get_pos(other)[1] - y) < 0.5 * (width + self.size(other)[1])

    def _overlap_leader(self, vid: str, x: float, y: float, width: float) -> tuple[str, float] | None:
        """The nearest vehicle ahead whose footprint overlaps the ego's sideways, and the
        bumper gap to it (rare path: only when SUMO's lane leader does not overlap)."""
        best, best_front = None, np.inf
        for other in self.get_ids():
            if other == vid:
                continue
            ox, oy = self.get_pos(other)
            length, w = self.size(other)
            if x < ox < best_front and ox - x <= self.dist + length and abs(oy - y) < 0.5 * (width + w):
                best, best_front = other, ox
        if best is None:
            return None
        return best, best_front - self.size(best)[0] - x


class TargetState:
    """The targets' state as arrays, one entry per id in ``ids`` order, refreshed by
    :meth:`read`: front bumper ``x``, lateral centre ``y``, speed, acceleration, lane, and
    the leader (Tracks id, -1 = none), its gap (``NO_GAP`` = none) and speed (NaN)."""

    def __init__(self, session: SumoSession, ids: Sequence[str], neighbours: bool = False) -> None:
        v = session.libsumo.vehicle
        self.ids = list(ids)
        self.get_pos, self.get_speed, self.get_acc = v.getPosition, v.getSpeed, v.getAcceleration
        self.get_lane, self.get_neigh = v.getLaneIndex, v.getNeighbors
        self.min_gap = [v.getMinGap(i) for i in self.ids]
        self.width = [v.getWidth(i) for i in self.ids]
        self.leaders = Leaders(session)
        self.neighbours = neighbours
        n = len(self.ids)
        self.x, self.y = np.empty(n), np.empty(n)
        self.v, self.a = np.empty(n), np.empty(n)
        self.gap, self.v_lead = np.empty(n), np.empty(n)
        self.lane = np.empty(n, dtype=np.int64)
        self.leader = np.empty(n, dtype=np.int64)

    def read(self) -> None:
        gp, gs, ga, gl = self.get_pos, self.get_speed, self.get_acc, self.get_lane
        find = self.leaders.find
        x, y, v, a, lane = self.x, self.y, self.v, self.a, self.lane
        gap, vl, leader, mg, width = self.gap, self.v_lead, self.leader, self.min_gap, self.width
        for i, vid in enumerate(self.ids):
            x[i], y[i] = gp(vid)
            v[i] = gs(vid)
            a[i] = ga(vid)
            lane[i] = gl(vid)
            res = find(vid, x[i], y[i], width[i], mg[i])
            if res is None:
                gap[i] = NO_GAP
                vl[i] = np.nan
                leader[i] = -1
            else:
                gap[i] = res[1]
                vl[i] = gs(res[0])
                leader[i] = int(res[0])

    @property
    def relinked(self) -> int:
        """Reads so far where the leader was re-linked by the sideways-overlap rule."""
        return self.leaders.relinked

    def neighbour_features(self) -> dict[str, np.ndarray]:
        """Gap and speed of the leader and follower on the left and right lanes
        (getNeighbors modes: bit 0 right, bit 1 leaders)."""
        out: dict[str, np.ndarray] = {}
        for mode, name in ((2, "left_leader"), (3, "right_leader"), (0, "left_follower"),
                           (1, "right_follower")):
            g = np.full(len(self.ids), np.inf)
            sp = np.full(len(self.ids), np.nan)
            for i, vid in enumerate(self.ids):
                res = self.get_neigh(vid, mode)
                if res:
                    other, dist = res[0]
                    g[i] = dist
                    sp[i] = self.get_speed(other)
            out[f"{name}_gap"], out[f"{name}_v"] = g, sp
        return out


def hand_over(session: SumoSession, vehicles: Iterable[tuple[str, str]]) -> None:
    """Give (vehicle id, vType id) pairs to SUMO's own car-following model: switch each to
    its XML type (IDM types must come from XML, see :mod:`sumo_pf.sumo.vtypes`), release
    the speed an exact insertion pinned, restore the default safety checks; no own lane
    changes (the others keep their lanes; targets move sideways only by their model's
    lateral speeds, realised by the closed loop)."""
    veh = session.libsumo.vehicle
    for vid, type_id in vehicles:
        veh.setType(vid, type_id)
        veh.setSpeed(vid, -1.0)
        veh.setSpeedMode(vid, SAFE_SPEED_MODE)
        veh.setLaneChangeMode(vid, NO_CHECKS)


@dataclass
class CollisionCounter:
    """Accumulates SUMO's per-step collision pairs into events and vehicle-steps.

    ``targets`` are SUMO ids of the controlled vehicles: an event involving at least one
    target is a *target* event (the model's), an event between two non-targets an *other*
    event (the replayed / simulated traffic's, not the model's). Vehicle-steps are split by
    the vehicle's own role: ``target_vehicle_steps`` counts targets only,
    ``other_vehicle_steps`` every non-target in any collision, and
    ``other_other_vehicle_steps`` non-targets in a collision between two non-targets.
    ``per_step`` holds, after each :meth:`add_step`, the cumulative (target events, target
    vehicle-steps) so the model's own collisions can be drawn over time.
    """

    targets: frozenset[str]
    pairs: set[frozenset[str]] = field(default_factory=set)
    target_events: int = 0
    other_events: int = 0
    target_vehicle_steps: int = 0
    other_vehicle_steps: int = 0
    other_other_vehicle_steps: int = 0
    #: target events in which SUMO names a target the collider (it ran into something) vs
    #: only the victim (something ran into it: with replayed others, a recorded follower
    #: cannot react to a target that drives slower than the recording)
    target_collider_events: int = 0
    target_victim_events: int = 0
    per_step: list[tuple[int, int]] = field(default_factory=list)

    def add_step(self, pairs: Iterable[tuple[str, str]]) -> None:
        """``pairs`` are SUMO's (collider, victim) pairs of one step."""
        in_collision: set[str] = set()
        in_other_other: set[str] = set()
        for a, b in pairs:
            key = frozenset((a, b))
            in_collision.update(key)
            with_target = bool(key & self.targets)
            if not with_target:
                in_other_other.update(key)
            if key not in self.pairs:
                self.pairs.add(key)
                if with_target:
                    self.target_events += 1
                    if a in self.targets:
                        self.target_collider_events += 1
                    else:
                        self.target_victim_events += 1
                else:
                    self.other_events += 1
        n_t = len(in_collision & self.targets)
        self.target_vehicle_steps += n_t
        self.other_vehicle_steps += len(in_collision) - n_t
        self.other_other_vehicle_steps += len(in_other_other)
        self.per_step.append((self.target_events, self.target_vehicle_steps))

    @property
    def events(self) -> int:
        return self.target_events + self.other_events

    @property
    def vehicle_steps(self) -> int:
        return self.target_vehicle_steps + self.other_vehicle_steps


# --------------------------------------------------------------------------- SUMO's log
