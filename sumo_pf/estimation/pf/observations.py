"""What the filter sees: aligned (vehicle x frame) arrays of own and leader states.

The filter never touches a DataFrame in its loop; this module turns a
:class:`~sumo_pf.data.tracks.Tracks` window (or plain arrays, e.g. car-following pairs) into
dense arrays once. Conventions:

* arrays are (V, T): vehicle ``i`` at frame ``frames[j]``; NaN where the vehicle is absent;
* the leader is the one of EACH frame (``leader_id`` may change with lane changes);
  ``gap`` is bumper to bumper (leader front - leader length - own front), ``+inf`` where the
  vehicle is present but has no leader (free road for :func:`sumo_pf.models.idm.idm_accel`);
* ``step_valid[i, j]`` says the step ``frames[j] -> frames[j+1]`` can be used: the vehicle is
  present at both frames with finite position and speed, and the gap at ``j`` is known
  (finite, or inf = no leader). A leader that is named but missing from the window makes the
  step invalid rather than silently "free".
* out of view: a recording covers a section of road (a camera's view), and a vehicle near
  its end may follow a leader that has already left it. No leader is therefore evidence of
  free road only where the recorded road ahead of the vehicle's front (``view_ahead``) is
  longer than :data:`VIEW_GAP_FACTOR` x its desired gap ``s*(v) = d_min + v tau`` at the
  population's tau and d_min (:func:`hidden_leader_possible`; the speed-difference term is
  unknown without a leader); nearer the end the gap is unknown (NaN, the step invalid), as
  for a named but absent leader. :func:`from_arrays` (car-following pairs) has no section
  end (``view_ahead`` None); :func:`from_tracks` takes it from ``tracks.road.s_max``.
  The rule and its factor were checked on synthetic (development) recordings cut to a
  short camera section: ``tools/free_step_rule.py`` (output ``tools/free_step_rule.txt``).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cache, cached_property

import numpy as np
import pandas as pd

from sumo_pf.errors import InputError
from sumo_pf.data.tracks import NO_LEADER, Tracks

#: no leader counts as free road only where the view ahead exceeds this many desired gaps
#: s*(v) (see the module doc; chosen by tools/free_step_rule.py on development data)
VIEW_GAP_FACTOR = 2.0


@cache
def _population_gap() -> tuple[float, float]:
    """(d_min, tau) of the committed population fit: the desired gap of a typical driver."""
    from sumo_pf.models.population import load_population

    pop = load_population()
    return float(pop.d_min), float(pop.tau)


def hidden_leader_possible(view_ahead: np.ndarray | None, v: np.ndarray,
                           factor: float | None = None) -> np.ndarray:
    """Where a missing leader is no evidence of free road: the recorded road ahead is at
    most ``factor`` (default :data:`VIEW_GAP_FACTOR`) x the desired gap ``d_min + v tau``
    (population values), so a leader just beyond the view could be holding the vehicle
    back. All False without a section end (``view_ahead`` None)."""
    if view_ahead is None:
        return np.zeros(np.shape(v), dtype=bool)
    k = VIEW_GAP_FACTOR if factor is None else float(factor)
    d_min, tau = _population_gap()
    with np.errstate(invalid="ignore"):
        return view_ahead <= k * (d_min + tau * np.maximum(v, 0.0))


@dataclass(frozen=True)
class Observations:
    """Dense observation arrays for V vehicles over T frames (see the module doc)."""

    vehicle_ids: np.ndarray  # (V,) int64
    frames: np.ndarray  # (T,) int64
    dt: float
    s: np.ndarray  # (V, T) own front position (m)
    v: np.ndarray  # (V, T) own speed (m/s)
    a: np.ndarray  # (V, T) own acceleration as recorded (m/s^2; NaN if unknown)
    lead_s: np.ndarray  # (V, T) leader front position, NaN = no leader
    lead_v: np.ndarray  # (V, T)
    lead_length: np.ndarray  # (V, T)
    #: (V, T) a leader is named but its state is not in the data: the gap is unknown
    lead_unknown: np.ndarray | None = None
    #: (V, T) recorded road ahead of the front (to the section's end), m; None: no end
    view_ahead: np.ndarray | None = None

    @property
    def n_vehicles(self) -> int:
        return int(self.s.shape[0])

    @property
    def n_frames(self) -> int:
        return int(self.s.shape[1])

    def subset(self, rows: np.ndarray) -> "Observations":
        """The observations of vehicles ``rows`` only (same frames)."""
        def take(x: np.ndarray | None) -> np.ndarray | None:
            return None if x is None else x[rows]
        return Observations(vehicle_ids=self.vehicle_ids[rows], frames=self.frames, dt=self.dt,
                            s=self.s[rows], v=self.v[rows], a=self.a[rows],
                            lead_s=self.lead_s[rows], lead_v=self.lead_v[rows],
                            lead_length=self.lead_length[rows],
                            lead_unknown=take(self.lead_unknown), view_ahead=take(self.view_ahead))

    @cached_property
    def present(self) -> np.ndarray:
        """(V, T): own position and speed known."""
        return np.isfinite(self.s) & np.isfinite(self.v)

    @cached_property
    def gap(self) -> np.ndarray:
        """(V, T) bumper gap; +inf = present without leader; NaN = unknown (a named leader
        not in the data, or none where one may be out of view: see the module doc)."""
        g = self.lead_s - self.lead_length - self.s
        no_lead = ~np.isfinite(self.lead_s) & self.present
        if self.lead_unknown is not None:
            no_lead &= ~self.lead_unknown
        no_lead &= ~hidden_leader_possible(self.view_ahead, self.v)
        return np.where(no_lead, np.inf, g)

    @cached_property
    def free(self) -> np.ndarray:
        """(V, T) no leader (or no position): the IDM's free-road term applies."""
        return ~np.isfinite(self.gap)

    @cached_property
    def lead_back(self) -> np.ndarray:
        """(V, T) the leader's rear bumper (NaN without a leader)."""
        return self.lead_s - self.lead_length

    @cached_property
    def has_leader(self) -> np.ndarray:
        return np.isfinite(self.lead_s) & np.isfinite(self.lead_v) & np.isfinite(self.lead_length)

    @cached_property
    def step_valid(self) -> np.ndarray:
        """(V, T-1): the step j -> j+1 is usable (see the module doc)."""
        p = self.present
        g = self.gap
        lead_ok = np.isposinf(g) | (np.isfinite(g) & np.isfinite(self.lead_v))
        return p[:, :-1] & p[:, 1:] & lead_ok[:, :-1]

    @cached_property
    def n_obs(self) -> np.ndarray:
        """(V,) frames at which each vehicle is present."""
        return self.present.sum(axis=1)


def from_arrays(s: np.ndarray, v: np.ndarray, dt: float, lead_s: np.ndarray | None = None,
                lead_v: np.ndarray | None = None, lead_length: np.ndarray | float | None = None,
                a: np.ndarray | None = None, vehicle_ids: np.ndarray | None = None,
                frames: np.ndarray | None = None) -> Observations:
    """Observations from plain arrays, (T,) for one vehicle or (V, T).

    Used for car-following pairs (one follower behind its recorded leader). ``lead_s`` NaN
    (or None) means no leader. Units SI; ``dt`` the sampling step in seconds.
    """
    s2 = np.atleast_2d(np.asarray(s, dtype=float))
    shape = s2.shape

    def arr(x: np.ndarray | float | None) -> np.ndarray:
        if x is None:
            return np.full(shape, np.nan)
        return np.broadcast_to(np.atleast_2d(np.asarray(x, dtype=float)), shape).copy()

    v2 = arr(v)
    if not dt > 0:
        raise InputError(f"time step must be positive, got {dt!r}")
    vids = np.arange(shape[0], dtype=np.int64) if vehicle_ids is None else np.asarray(vehicle_ids, dtype=np.int64)
    frs = np.arange(shape[1], dtype=np.int64) if frames is None else np.asarray(frames, dtype=np.int64)
    if vids.shape != (shape[0],) or frs.shape != (shape[1],):
        raise InputError("vehicle_ids / frames do not match the array shape")
    return Observations(vehicle_ids=vids, frames=frs, dt=float(dt), s=s2.copy(), v=v2,
                        a=arr(a), lead_s=arr(lead_s), lead_v=arr(lead_v),
                        lead_length=arr(lead_length))


def from_tracks(tracks: Tracks, frame_start: int, frame_end: int,
                vehicles: np.ndarray | list[int] | None = None) -> Observations:
    """Observations of ``vehicles`` (default: every vehicle seen in the window) over frames
    ``frame_start..frame_end`` inclusive. Leaders are looked up at each frame in the FULL
    table, so a leader that is outside the estimation set is still seen."""
    rows = window_rows(tracks, frame_start, frame_end, vehicles)
    return rows.block(0, rows.n_vehicles, whole_window=True)


@dataclass(frozen=True)
class WindowRows:
    """The window's rows in long form, sorted by vehicle, each with its leader's state at
    that frame: what :func:`from_tracks` grids. :meth:`block` grids a run of vehicles over
    their own frames only, so a whole recording never needs its (V, T) arrays at once."""

    vehicle_ids: np.ndarray  # (V,) sorted
    offsets: np.ndarray  # (V + 1,) the rows of vehicle i are offsets[i]:offsets[i + 1]
    frame_start: int
    frame_end: int
    dt: float
    row: np.ndarray  # (R,) vehicle index of each row
    frame: np.ndarray  # (R,)
    s: np.ndarray
    v: np.ndarray
    a: np.ndarray
    lead_s: np.ndarray
    lead_v: np.ndarray
    lead_length: np.ndarray
    unknown: np.ndarray  # (R,) bool: a leader is named but not in the data
    ahead: np.ndarray | None = None  # (R,) recorded road ahead of the front (None: no end)

    @property
    def n_vehicles(self) -> int:
        return int(self.vehicle_ids.size)

    def block(self, lo: int, hi: int, whole_window: bool = False) -> Observations:
        """Observations of vehicles ``lo..hi-1`` over the frames from the first to the last
        row of any of them (``whole_window``: the whole window, as :func:`from_tracks`).
        The filter's results are the same either way: frames where none of the block is
        present hold no valid step and draw no random number."""
        r0, r1 = int(self.offsets[lo]), int(self.offsets[hi])
        fr = self.frame[r0:r1]
        if whole_window or r1 == r0:
            fa, fb = self.frame_start, (self.frame_end if whole_window else self.frame_start)
        else:
            fa, fb = int(fr.min()), int(fr.max())
        frames = np.arange(fa, fb + 1, dtype=np.int64)
        V, T = hi - lo, len(frames)
        row, col = self.row[r0:r1] - lo, fr - fa

        def grid(values: np.ndarray) -> np.ndarray:
            out = np.full((V, T), np.nan)
            out[row, col] = values[r0:r1]
            return out

        return Observations(vehicle_ids=self.vehicle_ids[lo:hi], frames=frames, dt=self.dt,
                            s=grid(self.s), v=grid(self.v), a=grid(self.a),
                            lead_s=grid(self.lead_s), lead_v=grid(self.lead_v),
                            lead_length=grid(self.lead_length),
                            lead_unknown=grid(self.unknown.astype(float)) == 1.0,
                            view_ahead=None if self.ahead is None else grid(self.ahead))


def window_rows(tracks: Tracks, frame_start: int, frame_end: int,
                vehicles: np.ndarray | list[int] | None = None) -> WindowRows:
    """The rows of :func:`from_tracks` (same arguments, same checks) before gridding."""
    df = tracks.df
    if frame_end < frame_start:
        raise InputError(f"empty window: frames {frame_start}..{frame_end}")
    f = df["frame"].to_numpy()
    in_win = (f >= frame_start) & (f <= frame_end)
    if not in_win.any():
        lo, hi = tracks.frames if len(df) else (None, None)
        raise InputError(f"window frames {frame_start}..{frame_end} holds no data "
                         f"(the data spans frames {lo}..{hi})")
    win = df[in_win]
    if vehicles is None:
        vids = np.unique(win["vehicle_id"].to_numpy())
    else:
        vids = np.unique(np.asarray(list(vehicles), dtype=np.int64))
        known = np.isin(vids, df["vehicle_id"].to_numpy())
        if not known.all():
            raise InputError(f"unknown vehicle id(s) {vids[~known][:5].tolist()}")
    mine = win[np.isin(win["vehicle_id"].to_numpy(), vids)]
    row = np.searchsorted(vids, mine["vehicle_id"].to_numpy())
    order = np.argsort(row, kind="stable")  # by vehicle, the table's order within one
    # leader state at the same frame, from the whole table (leader may be outside `vids`)
    key = pd.MultiIndex.from_arrays([df["vehicle_id"].to_numpy(), f])
    lead_id = mine["leader_id"].to_numpy()
    probe = pd.MultiIndex.from_arrays([lead_id, mine["frame"].to_numpy()])
    lead = df[["s", "v", "length"]].set_axis(key).reindex(probe).to_numpy()
    named = lead_id != NO_LEADER
    # named but absent leader -> unknown gap (NaN in all three), not free road
    unknown = named & ~np.all(np.isfinite(lead), axis=1)
    row = row[order]
    return WindowRows(vehicle_ids=vids, offsets=np.searchsorted(row, np.arange(len(vids) + 1)),
                      frame_start=int(frame_start), frame_end=int(frame_end), dt=float(tracks.dt),
                      row=row, frame=mine["frame"].to_numpy()[order].astype(np.int64),
                      s=mine["s"].to_numpy(dtype=float)[order],
                      v=mine["v"].to_numpy(dtype=float)[order],
                      a=mine["a"].to_numpy(dtype=float)[order],
                      lead_s=np.where(named, lead[:, 0], np.nan)[order],
                      lead_v=np.where(named, lead[:, 1], np.nan)[order],
                      lead_length=np.where(named, lead[:, 2], np.nan)[order],
                      unknown=unknown[order], ahead=_view_ahead(tracks, mine, order))


def _view_ahead(tracks: Tracks, rows: pd.DataFrame, order: np.ndarray) -> np.ndarray | None:
    """Recorded road ahead of each row's front (rows in ``order``): to the road's end
    ``s_max`` (the camera's view); None when the road has no finite end."""
    end = getattr(tracks.road, "s_max", None)
    if end is None or not np.isfinite(end):
        return None
    return float(end) - rows["s"].to_numpy(dtype=float)[order]
