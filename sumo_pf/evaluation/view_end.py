"""A leader that left the recorded view is still there: the prediction's side of the
filter's out-of-view rule (:func:`sumo_pf.estimation.pf.observations.hidden_leader_possible`).

Why: a recording covers a section of road. Its vehicles leave the replayed scene when they
leave the section, so a target behind them sees free road in SUMO and an IDM driver then
accelerates toward its desired speed - which, without free driving in the history, the
filter left at its prior (the out-of-view rule makes those steps unknown, not free). The
filter treats a missing leader near the section's end as an unknown gap; the prediction
does the same: a target whose leader left the view (its front within :data:`END_TOL` m of
the section's end when last seen) keeps following it, moved on at its last speed (constant
speed, the predictor for a vehicle without data), until a vehicle of the scene is nearer.
A leader that left during the history is carried to t0 the same way from its last recorded
state. Targets whose leader vanished elsewhere (a lane change) see what SUMO shows.
"""
from __future__ import annotations

from dataclasses import replace
from typing import Sequence

import numpy as np

from sumo_pf.data.tracks import Tracks
from sumo_pf.models.controllers import ControlInput

#: a leader counts as having left the view when its front was within this many metres of
#: the section's end when last seen (recorded positions end a little short of it)
END_TOL = 5.0
#: the longest vehicle (m): a leader's rear this near the end may belong to one that left
MAX_LENGTH = 20.0


class HiddenLeaders:
    """Per target, the leader beyond the view: its rear position and speed (NaN: none)."""

    def __init__(self) -> None:
        self.s_end = np.inf
        self._rear0 = self._v0 = np.zeros(0)
        self.rear = self.v = np.zeros(0)
        self.used = 0  # target-steps that followed a hidden leader (metrics' model_info)

    def prepare(self, history: Tracks, target_ids: Sequence[int]) -> None:
        """The section's end, and each target's leader that left the view during the
        history (absent at t0, its front near the end when last recorded), moved to t0."""
        df = history.df
        self.s_end = float(history.road.s_max)
        n = len(target_ids)
        self._rear0, self._v0 = np.full(n, np.nan), np.full(n, np.nan)
        last = int(df["frame"].max())
        dt = float(history.meta.dt)
        ordered = df.sort_values("frame", kind="stable")
        # per vehicle its last row, and its last row that names a leader (one pass each)
        by_vehicle = ordered.groupby("vehicle_id", sort=False).tail(1).set_index("vehicle_id")
        named = (ordered[ordered["leader_id"] >= 0].groupby("vehicle_id", sort=False).tail(1)
                 .set_index("vehicle_id")["leader_id"])
        for j, vid in enumerate(target_ids):
            if vid not in by_vehicle.index or int(by_vehicle.at[vid, "leader_id"]) >= 0:
                continue  # a leader in the scene at t0: SUMO shows it
            if vid not in named.index or int(named.at[vid]) not in by_vehicle.index:
                continue
            ld = by_vehicle.loc[int(named.at[vid])]
            if int(ld["frame"]) >= last or float(ld["s"]) < self.s_end - END_TOL:
                continue  # still recorded at t0, or it left the lane, not the view
            ahead = (last - int(ld["frame"])) * dt * float(ld["v"])
            self._rear0[j] = float(ld["s"]) - float(ld["length"]) + ahead
            self._v0[j] = float(ld["v"])
        self.rear, self.v = self._rear0.copy(), self._v0.copy()

    def apply(self, inp: ControlInput) -> ControlInput:
        """``inp`` with the hidden leaders' gaps where SUMO shows no nearer vehicle."""
        if inp.step == 0:  # each closed loop (K samples: each copy) starts from t0's state
            self.rear, self.v, self.used = self._rear0.copy(), self._v0.copy(), 0
        else:
            self.rear = self.rear + self.v * inp.dt
        seen = np.isfinite(inp.gap)
        gap_h = self.rear - inp.s
        # a scene leader that vanishes near the end becomes the hidden one
        near = seen & (inp.s + inp.gap >= self.s_end - MAX_LENGTH)
        self.rear = np.where(near, inp.s + inp.gap, np.where(seen, np.nan, self.rear))
        self.v = np.where(near, inp.v_lead, np.where(seen, np.nan, self.v))
        use = ~seen & np.isfinite(gap_h)
        if not use.any():
            return inp
        self.used += int(use.sum())
        return replace(inp, gap=np.where(use, np.maximum(gap_h, 0.0), inp.gap),
                       v_lead=np.where(use, self.v, inp.v_lead))
