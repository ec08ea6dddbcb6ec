"""A follower behind its recorded leader: the standard car-following simulation.

Calibration (``fit.py``), validation and the calibration table all need the same thing:
replay the leader exactly as recorded, let the follower drive by the IDM from its observed
initial state, and compare the simulated bumper-to-bumper gap with the observed one
(Punzo et al.: calibrate and judge on SPACING, not speed). The simulation is the numpy twin
of SUMO's (``idm.idm_accel`` + ``idm.clamp_accel`` + ``idm.step``, ballistic), vectorised
over K drivers / parameter sets at once so a least-squares Jacobian or a whole population
is one call.

Timing convention (the one SUMO has, measured in tests/test_idm_sumo.py): during the step
``k -> k+1`` the follower sees the leader's recorded position and speed at frame ``k``.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np
import pandas as pd

from sumo_pf.models import follower_kernels as cf_kernels
from sumo_pf.models import idm
from sumo_pf.errors import InputError
from sumo_pf.models.idm import IDMParams

FEET = 0.3048
#: follower length used when a pair file has none (the I-80 pair files do not).
DEFAULT_FOLLOWER_LENGTH = 4.5


@dataclass(frozen=True)
class Pair:
    """One follower and its leader on a shared clock, SI units, front-bumper positions.

    Arrays all have length T; ``leader_length`` may vary per frame (it does not in the
    real files, but a Tracks table allows it).
    """

    name: str
    dt: float
    t: np.ndarray
    s_f: np.ndarray
    v_f: np.ndarray
    s_l: np.ndarray
    v_l: np.ndarray
    leader_length: np.ndarray
    follower_length: float = DEFAULT_FOLLOWER_LENGTH

    @property
    def n(self) -> int:
        return int(len(self.t))

    @property
    def gap(self) -> np.ndarray:
        """Observed bumper-to-bumper gap (m): leader front - leader length - follower front."""
        return self.s_l - self.leader_length - self.s_f

    def slice(self, start: int, stop: int) -> "Pair":
        sl = np.s_[start:stop]
        return replace(self, t=self.t[sl], s_f=self.s_f[sl], v_f=self.v_f[sl],
                       s_l=self.s_l[sl], v_l=self.v_l[sl], leader_length=self.leader_length[sl])


def pair_from_tracks(tracks) -> Pair:
    """Turn a pair Tracks (one follower whose ``leader_id`` is the leader at every frame,
    as ``readers.cfpairs.read_pairs`` returns) into a :class:`Pair`."""
    df = tracks.df
    has_leader = df.groupby("vehicle_id")["leader_id"].apply(lambda s: bool((s >= 0).all()))
    followers = has_leader[has_leader].index.to_numpy()
    if len(followers) == 0:
        raise InputError("pair has no vehicle with a leader at every frame",
                         file=(tracks.meta.source_files or ("?",))[0])
    fol = df[df["vehicle_id"] == followers[0]].sort_values("frame")
    lead_id = int(fol["leader_id"].iloc[0])
    lead = df[df["vehicle_id"] == lead_id].set_index("frame").reindex(fol["frame"].to_numpy())
    if lead["s"].isna().any():
        raise InputError(f"leader {lead_id} is missing at some follower frames",
                         file=(tracks.meta.source_files or ("?",))[0])
    name = tracks.meta.source_files[0] if tracks.meta.source_files else f"pair-{followers[0]}"
    return Pair(name=Path(str(name)).name, dt=float(tracks.dt),
                t=fol["time"].to_numpy(float), s_f=fol["s"].to_numpy(float),
                v_f=fol["v"].to_numpy(float), s_l=lead["s"].to_numpy(float),
                v_l=lead["v"].to_numpy(float), leader_length=lead["length"].to_numpy(float),
                follower_length=float(fol["length"].iloc[0]))


_I80_COLUMNS = ("t", "x_follower", "v_follower", "x_leader", "v_leader", "leader_length")


def read_i80_pair_csv(path: str | Path) -> Pair:
    """Fallback reader for one I-80 pair file (FEET; t, x_follower, v_follower, a_follower,
    x_leader, v_leader, a_leader, leader_length, spacing, dv), used only while
    ``sumo_pf.readers.cfpairs`` is not available."""
    path = Path(path)
    try:
        d = pd.read_csv(path)
    except Exception as exc:  # pandas raises many types; the user needs one line
        raise InputError(f"cannot read as CSV: {exc}", file=path) from None
    missing = [c for c in _I80_COLUMNS if c not in d.columns]
    if missing:
        raise InputError(f"missing column(s) {missing}", file=path)
    for c in _I80_COLUMNS:
        x = pd.to_numeric(d[c], errors="coerce").to_numpy(float)
        bad = ~np.isfinite(x)
        if bad.any():
            raise InputError("not a finite number", file=path, row=int(np.flatnonzero(bad)[0]) + 2,
                             column=c)
    t = d["t"].to_numpy(float)
    if len(t) < 4:
        raise InputError("a pair needs at least 4 frames", file=path)
    dt = float(np.round(np.median(np.diff(t)), 6))
    if dt <= 0 or np.abs(np.diff(t) - dt).max() > 1e-3:
        bad = int(np.flatnonzero(np.abs(np.diff(t) - dt) > 1e-3)[0]) + 3 if dt > 0 else 3
        raise InputError("time steps are not uniform", file=path, row=bad, column="t")
    return Pair(name=path.name, dt=dt, t=t, s_f=d["x_follower"].to_numpy(float) * FEET,
                v_f=d["v_follower"].to_numpy(float) * FEET,
                s_l=d["x_leader"].to_numpy(float) * FEET, v_l=d["v_leader"].to_numpy(float) * FEET,
                leader_length=d["leader_length"].to_numpy(float) * FEET)


def pair_files(spec: str | Path | Sequence[str | Path],
               missing: list[Path] | None = None) -> list[Path]:
    """Expand ``--pairs``: a directory (the files its ``manifest.csv`` lists, if it has one,
    else every ``*.csv`` below it), or explicit files. Manifest entries whose file is absent
    (the I-80 manifest lists 3 such) are skipped and appended to ``missing``."""
    items = [spec] if isinstance(spec, (str, Path)) else list(spec)
    out: list[Path] = []
    for item in items:
        p = Path(item)
        if p.is_dir():
            man = p / "manifest.csv"
            if man.exists():
                m = pd.read_csv(man)
                if "path" not in m.columns:
                    raise InputError("manifest has no 'path' column", file=man)
                for x in m["path"]:
                    f = p / str(x)
                    if f.exists():
                        out.append(f)
                    elif missing is not None:
                        missing.append(f)
            else:
                out.extend(sorted(f for f in p.rglob("*.csv") if f.name != "manifest.csv"))
        elif p.exists():
            out.append(p)
        else:
            raise InputError("no such file or directory", file=p)
    if not out:
        raise InputError(f"no pair files found in {spec}")
    return out


def load_pairs(spec: str | Path | Sequence[str | Path],
               missing: list[Path] | None = None) -> list[Pair]:
    """Read car-following pairs with the project reader (``readers.cfpairs.read_pairs``)
    when it exists, else with :func:`read_i80_pair_csv`."""
    try:
        from sumo_pf.data.readers.cfpairs import read_pairs  # written in parallel by another engineer
    except ImportError:
        read_pairs = None
    pairs: list[Pair] = []
    for f in pair_files(spec, missing):
        if read_pairs is not None:
            pairs.extend(pair_from_tracks(tr) for tr in read_pairs(f))
        else:
            pairs.append(read_i80_pair_csv(f))
    return pairs


def split_halves(pair: Pair) -> tuple[Pair, Pair]:
    """First and second half of a pair in time (calibrate on one, validate on the other);
    the second half starts at the observed state of its first frame."""
    if not isinstance(pair, Pair):
        pair = pair_from_tracks(pair)
    h = pair.n // 2
    return pair.slice(0, h), pair.slice(h, pair.n)


def _as_2d(x: np.ndarray | float, k: int, t: int) -> np.ndarray:
    """Broadcast a scalar, (T,) or (K, T) array to (K, T) without copying."""
    x = np.asarray(x, dtype=float)
    return np.broadcast_to(x.reshape(1, -1) if x.ndim < 2 else x, (k, t))


def _params_column(p: IDMParams) -> IDMParams:
    """Parameters as (K, 1) columns so they broadcast against (K,) state vectors."""
    return IDMParams(**{k: np.asarray(v, dtype=float).reshape(-1) for k, v in p.to_dict().items()})


def simulate_follower(leader_s: np.ndarray, leader_v: np.ndarray, leader_length: np.ndarray | float,
                      s0: np.ndarray | float, v0: np.ndarray | float, params: IDMParams, dt: float,
                      noise: np.ndarray | float | None = None,
                      rng: np.random.Generator | None = None,
                      emergency_decel: float = idm.EMERGENCY_DECEL
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Simulate K followers behind recorded leaders; returns ``(s, v, a)``, each (K, T).

    ``leader_s``/``leader_v``/``leader_length`` are (T,) (one leader for all K) or (K, T);
    ``s0``, ``v0`` and every field of ``params`` are scalars or (K,). ``a[:, k]`` is the
    acceleration realised over step ``k -> k+1`` (SUMO's clamps included), ``s[:, 0] = s0``.
    ``noise`` (m/s^2, scalar or (K,)) adds Gaussian acceleration noise before the clamp
    (stochastic IDM); it needs ``rng`` so that runs are reproducible.
    """
    leader_s = np.asarray(leader_s, dtype=float)
    T = leader_s.shape[-1]
    p = _params_column(params)
    k_sizes = [np.size(s0), np.size(v0), *(np.size(v) for v in p.to_dict().values())]
    if leader_s.ndim == 2:
        k_sizes.append(leader_s.shape[0])
    if noise is not None:
        k_sizes.append(np.size(noise))
    K = max(k_sizes)
    lv = _as_2d(leader_v, K, T)
    # subtract before broadcasting: one leader for all K stays one row (stride 0)
    back = _as_2d(leader_s - np.asarray(leader_length, dtype=float), K, T)
    if noise is not None and rng is None:
        raise ValueError("noise needs an rng (numpy Generator) for reproducible runs")
    sig = None if noise is None else np.broadcast_to(np.asarray(noise, dtype=float), (K,))
    s = np.empty((K, T))
    v = np.empty((K, T))
    a = np.empty((K, T))
    if cf_kernels.ENABLED:
        _follow_fused(back, lv, s0, v0, p, sig, rng, dt, emergency_decel, s, v, a)
        return s, v, a
    x = np.broadcast_to(np.asarray(s0, dtype=float), (K,)).copy()
    u = np.broadcast_to(np.asarray(v0, dtype=float), (K,)).copy()
    for k in range(T):  # time is sequential; everything inside is vectorised over K
        s[:, k] = x
        v[:, k] = u
        acc = idm.idm_accel(u, back[:, k] - x, lv[:, k], p)
        if sig is not None:
            acc = acc + sig * rng.standard_normal(K)
        acc = idm.clamp_accel(acc, u, dt, p, emergency_decel)
        a[:, k] = acc
        x, u = idm.step(x, u, acc, dt)
    return s, v, a


def _leader_rows(back: np.ndarray, lv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The distinct leader rows of broadcast (K, T) views: one row when every follower has
    the same leader (stride 0), so the kernel never gets K copies of one leader."""
    K = back.shape[0]
    if back.strides[0] == 0 and lv.strides[0] == 0:
        return back[:1], lv[:1], np.zeros(K, dtype=np.int64)
    return back, lv, np.arange(K, dtype=np.int64)


def _follow_fused(back: np.ndarray, lv: np.ndarray, s0, v0, p: IDMParams, sig, rng,
                  dt: float, emergency_decel: float, s: np.ndarray, v: np.ndarray,
                  a: np.ndarray) -> None:
    """simulate_follower's loop in the numba kernel (same operations, same order; the
    noise is drawn up front as (T, K), which is the same stream as T draws of K)."""
    K, T = s.shape
    lb, lvv, row = _leader_rows(back, lv)
    theta = np.empty((K, 7))
    for j, name in enumerate((*idm.PARAM_NAMES, "delta")):
        theta[:, j] = np.broadcast_to(getattr(p, name), (K,))
    theta[:, 6] = 0.0 if sig is None else sig
    z = np.empty((0, 0)) if sig is None else rng.standard_normal((T, K))
    cf_kernels.follow(np.ascontiguousarray(lb), np.ascontiguousarray(lvv), row,
                      np.ascontiguousarray(np.broadcast_to(np.asarray(s0, dtype=float), (K,))),
                      np.ascontiguousarray(np.broadcast_to(np.asarray(v0, dtype=float), (K,))),
                      theta, float(dt), float(emergency_decel), z, s, v, a)


def simulate_pair(pair: Pair, params: IDMParams, **kw) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`simulate_follower` from the pair's observed initial state."""
    return simulate_follower(pair.s_l, pair.v_l, pair.leader_length, pair.s_f[0], pair.v_f[0],
                             params, pair.dt, **kw)


def spacing_error(sim_gap: np.ndarray, obs_gap: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Spacing RMSE (m) over the last axis and RMSE / mean observed spacing (a fraction;
    Punzo et al.'s normalised measure). Broadcasts: sim (K, T) against obs (T,)."""
    err = np.asarray(sim_gap, dtype=float) - np.asarray(obs_gap, dtype=float)
    rmse = np.sqrt(np.mean(err ** 2, axis=-1))
    return rmse, rmse / np.mean(np.asarray(obs_gap, dtype=float), axis=-1)


Estimator = Callable[[Pair], IDMParams]


def calibration_table(pairs: Iterable[Pair], estimators: Mapping[str, Estimator],
                      per_driver: bool = False) -> pd.DataFrame:
    """Calibrate on each pair's first half, validate on its second half.

    Each estimator maps a first-half :class:`Pair` to :class:`IDMParams` (a preset, a
    per-driver fit, a population fit, the particle filter's estimate ...). The follower is
    then simulated over the second half from its observed state there, behind the recorded
    leader. Returns, per estimator, the median and mean over drivers of the spacing RMSE
    (m) and of the relative RMSE (%); with ``per_driver`` the long table instead.
    """
    rows = []
    for pair in pairs:
        first, second = split_halves(pair)
        for name, est in estimators.items():
            params = est(first)
            s, _, _ = simulate_pair(second, params)
            rmse, rel = spacing_error(second.s_l - second.leader_length - s[0], second.gap)
            rows.append({"pair": pair.name, "estimator": name, "n": second.n,
                         "rmse_m": float(rmse), "rel_rmse_pct": 100.0 * float(rel)})
    long = pd.DataFrame(rows, columns=["pair", "estimator", "n", "rmse_m", "rel_rmse_pct"])
    if per_driver:
        return long
    g = long.groupby("estimator", sort=False)
    return pd.DataFrame({
        "n_drivers": g.size(),
        "rmse_median_m": g["rmse_m"].median(), "rmse_mean_m": g["rmse_m"].mean(),
        "rel_rmse_median_pct": g["rel_rmse_pct"].median(), "rel_rmse_mean_pct": g["rel_rmse_pct"].mean(),
    }).reset_index()
