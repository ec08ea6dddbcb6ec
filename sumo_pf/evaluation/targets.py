"""Seeded choice of the prediction start t0 and of the target vehicles.

The choice depends only on the data, the window lengths, the number of targets and the
seed, never on the model, so every model of a comparison predicts the same vehicles from
the same instant. A target must be present at EVERY frame of
[t0 - history, t0 + horizon]: estimated on the history, evaluated on the horizon.
"""
from __future__ import annotations

import math

from dataclasses import dataclass

import numpy as np

from sumo_pf.errors import InputError
from sumo_pf.data.tracks import Tracks

#: spawn key that separates the target choice from every other draw of a run.
_STREAM = 0x7A12


@dataclass(frozen=True)
class Selection:
    """The frames of a run and its targets. ``t0_frame`` is the last history frame and the
    first simulated state; the horizon ends at ``t0_frame + horizon_steps``."""

    t0_frame: int
    history_steps: int
    horizon_steps: int
    targets: tuple[int, ...]
    eligible: int  # how many vehicles were eligible at t0

    @property
    def history_frames(self) -> tuple[int, int]:
        return self.t0_frame - self.history_steps, self.t0_frame

    @property
    def horizon_frames(self) -> tuple[int, int]:
        return self.t0_frame, self.t0_frame + self.horizon_steps


def steps(seconds: float, dt: float, what: str) -> int:
    """Whole number of steps in ``seconds`` (refuses windows that are not a multiple of dt)."""
    n = seconds / dt
    if not math.isfinite(n):  # 1e308 s / 0.1 s
        raise InputError(f"{what} {seconds:g} s is longer than any recording")
    k = int(round(n))
    if k < 1 or abs(n - k) > 1e-6:
        raise InputError(f"{what} {seconds:g} s is not a positive multiple of the data's dt "
                         f"{dt:g} s")
    return k


def segments(tracks: Tracks) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vehicle_id, first frame, last frame) of every run of consecutive frames."""
    df = tracks.df.sort_values(["vehicle_id", "frame"], kind="stable")
    vid = df["vehicle_id"].to_numpy()
    f = df["frame"].to_numpy()
    brk = np.ones(len(f), dtype=bool)
    brk[1:] = (vid[1:] != vid[:-1]) | (f[1:] != f[:-1] + 1)
    start = np.flatnonzero(brk)
    end = np.r_[start[1:] - 1, len(f) - 1]
    return vid[start], f[start], f[end]


def eligible_at(tracks: Tracks, t0_frame: int, history_steps: int, horizon_steps: int) -> np.ndarray:
    """Sorted ids of the vehicles present at every frame of the run's two windows."""
    vid, first, last = segments(tracks)
    ok = (first <= t0_frame - history_steps) & (last >= t0_frame + horizon_steps)
    return np.unique(vid[ok])


def eligible_counts(tracks: Tracks, history_steps: int, horizon_steps: int) -> tuple[int, np.ndarray]:
    """For every frame t0 from the data's first frame: how many vehicles are eligible.

    Vectorised with a difference array over the segments' feasible t0 intervals.
    """
    f0, f1 = tracks.frames
    if history_steps + horizon_steps > f1 - f0:  # no vehicle can cover it (and steps from a
        return f0, np.zeros(f1 - f0 + 1, dtype=np.int64)  # huge --horizon overflow int64)
    vid, first, last = segments(tracks)
    lo = first + history_steps - f0
    hi = last - horizon_steps - f0
    keep = hi >= lo
    diff = np.zeros(f1 - f0 + 2, dtype=np.int64)
    np.add.at(diff, lo[keep], 1)
    np.add.at(diff, hi[keep] + 1, -1)
    return f0, np.cumsum(diff)[:-1]


def choose(tracks: Tracks, history: float, horizon: float, n_targets: int | str, seed: int,
           t0: float | None = None, target_ids: list[int] | None = None) -> Selection:
    """Pick t0 and the targets with ``seed``.

    ``t0`` is in seconds from the data's first frame (as ``sumo-pf estimate --window``);
    without it t0 is drawn uniformly among frames with at least ``n_targets`` eligible
    vehicles. ``n_targets="all"`` takes every eligible vehicle (warning when that is fewer
    than one would hope is impossible to know, so it only needs one). ``target_ids`` fixes
    the targets instead (each must be eligible).
    """
    dt = tracks.dt
    h = steps(history, dt, "--history")
    H = steps(horizon, dt, "--horizon")
    rng = np.random.default_rng([int(seed), _STREAM])
    f0, f1 = tracks.frames
    want_all = n_targets == "all"
    if target_ids is not None:
        need = len(target_ids)
    elif want_all:
        need = 1
    else:
        need = int(n_targets)
        if need < 1:
            raise InputError(f"--targets must be a positive number or 'all', not {n_targets!r}")
    span = (f1 - f0) * dt
    if h + H > f1 - f0:
        raise InputError(f"--history {history:g} s + --horizon {horizon:g} s is longer than the "
                         f"data ({span:g} s)")
    if t0 is None:
        base, counts = eligible_counts(tracks, h, H)
        if target_ids is not None:
            ok = np.zeros_like(counts, dtype=bool)
            vid, first, last = segments(tracks)
            frames = np.arange(len(counts)) + base
            cover = np.ones_like(ok)
            for v in target_ids:
                sel = vid == v
                if not sel.any():
                    raise InputError(f"--target-ids: vehicle {v} is not in the scenario")
                cov = np.zeros_like(ok)
                for a, b in zip(first[sel], last[sel]):
                    cov |= (frames - h >= a) & (frames + H <= b)
                cover &= cov
            ok = cover
        else:
            ok = counts >= need
        feasible = np.flatnonzero(ok) + base
        if len(feasible) == 0:
            most = int(eligible_counts(tracks, h, H)[1].max(initial=0))
            raise InputError(
                f"no t0 has {need} vehicle(s) present over the whole --history {history:g} s + "
                f"--horizon {horizon:g} s (at most {most}); ask for fewer --targets or shorter windows")
        t0_frame = int(rng.choice(feasible))
    else:
        span = (f1 - f0) * dt
        if not -span - 1.0 <= t0 <= 2 * span + 1.0:  # also keeps -1e308 / dt an integer
            raise InputError(f"--t0 {t0:g} s is outside the data (0 .. {span:g} s)")
        t0_frame = f0 + int(round(t0 / dt))
        if abs(t0 / dt - round(t0 / dt)) > 1e-6:
            raise InputError(f"--t0 {t0:g} s is not on the data's {dt:g} s clock")
        if t0_frame - h < f0 or t0_frame + H > f1:
            span = (f1 - f0) * dt
            raise InputError(f"--t0 {t0:g} s with --history {history:g} s and --horizon "
                             f"{horizon:g} s is outside the data (0 .. {span:g} s from the "
                             f"scenario start, recording time {f0 * dt:g} .. {f1 * dt:g} s; "
                             f"--t0 may be {h * dt:g} .. {span - H * dt:g} s)")
    elig = eligible_at(tracks, t0_frame, h, H)
    if target_ids is not None:
        missing = sorted(set(int(v) for v in target_ids) - set(elig.tolist()))
        if missing:
            raise InputError(f"--target-ids {missing} are not present over the whole run window "
                             f"at t0 = {(t0_frame - f0) * dt:g} s")
        chosen = tuple(sorted(int(v) for v in target_ids))
    elif want_all:
        if len(elig) == 0:
            raise InputError(f"no vehicle is present over the whole run window at t0 = "
                             f"{(t0_frame - f0) * dt:g} s")
        chosen = tuple(int(v) for v in elig)
    else:
        if len(elig) < need:
            raise InputError(f"only {len(elig)} vehicle(s) are present over the whole run window at "
                             f"t0 = {(t0_frame - f0) * dt:g} s, fewer than --targets {need}; "
                             "use --targets all to take them all")
        chosen = tuple(sorted(int(v) for v in rng.choice(elig, size=need, replace=False)))
    return Selection(t0_frame=t0_frame, history_steps=h, horizon_steps=H, targets=chosen,
                     eligible=len(elig))
