"""JRC OpenACC platoon files -> Tracks (checked on the real data in ../shared/data/openacc).

Five metadata lines, then per vehicle N ``SpeedN, EN, NN, ...`` and ``IVSN`` = bumper gap
from vehicle N to the next vehicle number. Positions are GNSS antenna positions; ``s`` is
the distance along the first vehicle's path (each antenna projected onto it), the leader's
length is ``median(|antenna_N - antenna_N+1| - IVS_N)`` (constant to 1e-3 m on the real
files, so IVS was computed exactly that way).
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sumo_pf.data.readers.csvtable import read_numeric_csv
from sumo_pf.data.readers.single_lane import (IMPUTED_LENGTH, frames_from_time, one_lane_road,
                                              vehicle_rows)
from sumo_pf.data.tracks import Tracks, TracksMeta, drop_short_vehicles, normalise, validate
from sumo_pf.errors import InputError


def _header(head: str, skip: int) -> list[str]:
    lines = head.splitlines()
    return [c.strip() for c in lines[skip].split(",")] if len(lines) > skip else []


def sniff(path: Path, head: str, fmt: str) -> bool:
    """A ``Vehicle_order`` metadata line and a ``Time`` column after the five metadata lines."""
    lines = head.splitlines()
    return len(lines) > 5 and lines[1].startswith("Vehicle_order") and "Time" in _header(head, 5)


def read(path: Path, fmt: str = "openacc", **options: Any) -> Tracks:
    """The whole platoon as one Tracks; ``extra["pairs"]`` lists (follower, leader)."""
    return read_platoon(Path(path), allow_implausible=bool(options.get("allow_implausible")))


def _project_on_path(path_xy: np.ndarray, cum: np.ndarray, pts: np.ndarray, lead_s: np.ndarray,
                     reach: float = 400.0) -> np.ndarray:
    """Distance along the polyline ``path_xy`` (cumulative ``cum``) of points ``pts``,
    searching only the ``reach`` m of path behind ``lead_s`` (the path's owner at the same
    instant), so a closed test track is never matched to another lap."""
    seg0, seg = path_xy[:-1], np.diff(path_xy, axis=0)
    seg_len2 = np.maximum((seg ** 2).sum(axis=1), 1e-12)
    hi = np.clip(np.searchsorted(cum, lead_s + 5.0, side="right"), 1, len(seg))
    lo = np.clip(np.searchsorted(cum, lead_s - reach, side="left") - 1, 0, len(seg) - 1)
    width = int((hi - lo).max()) + 1
    out = np.empty(len(pts))
    for start in range(0, len(pts), 512):
        sl = slice(start, start + 512)
        j = np.minimum(lo[sl, None] + np.arange(width)[None, :], len(seg) - 1)
        valid = j < hi[sl, None]
        valid[:, 0] = True
        rel = pts[sl, None, :] - seg0[j]
        t = (rel * seg[j]).sum(axis=2) / seg_len2[j]
        t = np.where(j == 0, np.minimum(t, 1.0), np.clip(t, 0.0, 1.0))  # extrapolate back only
        dist2 = ((rel - t[..., None] * seg[j]) ** 2).sum(axis=2)
        dist2[~valid] = np.inf
        k = np.argmin(dist2, axis=1)
        rows = np.arange(len(k))
        jj = j[rows, k]
        out[sl] = cum[jj] + t[rows, k] * np.sqrt(seg_len2[jj])
    return out


def _metadata(path: Path) -> dict[str, list[str]]:
    """The five metadata lines: key -> its non-empty values."""
    try:
        with open(path, encoding="utf-8-sig") as fh:
            meta_lines = [next(fh).rstrip("\r\n") for _ in range(5)]
    except (StopIteration, UnicodeDecodeError):
        raise InputError("truncated OpenACC header (expected 5 metadata lines)", file=path) from None
    info = {ln.split(",")[0]: [c for c in ln.split(",")[1:] if c != ""] for ln in meta_lines}
    if "Vehicle_order" not in info:
        raise InputError("no Vehicle_order metadata line", file=path, row=2)
    return info


def _reference_path(path: Path, df: pd.DataFrame, first: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The first vehicle's path, thinned to >= 0.5 m steps and extended 500 m backwards:
    (points, cumulative length, the first vehicle's own s on every row)."""
    lead = df[[f"E{first}", f"N{first}"]].to_numpy()
    ok = np.isfinite(lead).all(axis=1)
    if ok.sum() < 2:
        raise InputError(f"vehicle {first} has no positions", file=path, column=f"E{first}")
    p = lead[ok]
    keep = [0]
    step = np.hypot(*np.diff(p, axis=0).T)
    acc = 0.0
    for i, ds in enumerate(step, start=1):  # one pass over ~4000 samples, once per file
        acc += ds
        if acc >= 0.5:
            keep.append(i)
            acc = 0.0
    pth = p[keep]
    far = int(np.argmax(np.hypot(*(pth - pth[0]).T) > 10.0)) or 1
    back = (pth[0] - pth[far]) / max(np.hypot(*(pth[0] - pth[far])), 1e-9)
    pth = np.vstack([pth[0] + 500.0 * back, pth])
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pth, axis=0).T))])
    lead_s = np.interp(np.arange(ok.sum()), np.asarray(keep, dtype=float), cum[1:])
    return pth, cum, np.interp(np.arange(len(df)), np.flatnonzero(ok), lead_s)


def _lengths(df: pd.DataFrame, nums: list[int], ivs: list[str]) -> dict[int, float]:
    """Vehicle N's length from the antenna gap to N+1 minus the bumper gap IVS_N."""
    lengths: dict[int, float] = {}
    for n_a, n_b in zip(nums[:-1], nums[1:]):
        if f"IVS{n_a}" in ivs and n_b == n_a + 1:
            dist = np.hypot(df[f"E{n_a}"] - df[f"E{n_b}"], df[f"N{n_a}"] - df[f"N{n_b}"])
            lengths[n_a] = float(np.nanmedian(dist - df[f"IVS{n_a}"]))
    return lengths


#: |E|, |N| above this (m) is no position on Earth (its circumference is 4.0e7 m)
MAX_GNSS = 4.0e7


def _check_coordinates(df: pd.DataFrame, cols: list[str], path: Path, lines: np.ndarray) -> None:
    """Refuse an antenna coordinate no projection can give, with the value as read: left
    in, it turns into NaN inside the path projection (1e300 - 1e300) and the error would
    then name a value the file does not hold."""
    for col in cols:
        x = df[col].to_numpy(dtype=float)
        with np.errstate(invalid="ignore"):
            bad = np.isfinite(x) & (np.abs(x) > MAX_GNSS)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError(f"value {x[i]:g} m is no position on Earth (|{col[0]}| <= "
                             f"{MAX_GNSS:g} m)", file=path, row=int(lines[i]), column=col)


def read_platoon(path: Path, allow_implausible: bool = False) -> Tracks:
    """One OpenACC file -> one Tracks of the whole platoon."""
    info = _metadata(path)
    order = info["Vehicle_order"]
    header = pd.read_csv(path, skiprows=5, nrows=0).columns
    nums = sorted(int(c[5:]) for c in header if re.fullmatch(r"Speed\d+", c))
    if not nums:
        raise InputError("no SpeedN columns", file=path, row=6)
    for n in sorted({int(m.group(2)) for c in header if (m := re.fullmatch(r"(Speed|E|N)(\d+)", c))}):
        lacking = [f"{k}{n}" for k in ("Speed", "E", "N") if f"{k}{n}" not in header]
        if lacking:  # a vehicle's column lost (a dropped column shifts no error elsewhere)
            raise InputError(f"missing column {', '.join(lacking)} of vehicle {n} (its other "
                             "columns are there)", file=path, row=6, column=lacking[0])
    ivs = [c for c in header if re.fullmatch(r"IVS\d+", c)]
    cols = ["Time"] + [f"{k}{n}" for n in nums for k in ("Speed", "E", "N")] + ivs
    df, lines = read_numeric_csv(path, cols, skiprows=5, allow_missing=True)
    if df["Time"].isna().any():
        i = int(np.flatnonzero(df["Time"].isna().to_numpy())[0])
        raise InputError("empty Time", file=path, row=int(lines[i]), column="Time")
    frame, dt = frames_from_time(df["Time"].to_numpy(), path, lines, "Time")
    _check_coordinates(df, [f"{k}{n}" for n in nums for k in ("E", "N")], path, lines)
    notes = [f"vehicles {nums} of Vehicle_order {order}; GNSS antenna positions projected on "
             f"vehicle {nums[0]}'s path"]
    pth, cum, lead_s_all = _reference_path(path, df, nums[0])
    lengths = _lengths(df, nums, ivs)
    imputed = [n for n in nums if n not in lengths]
    notes.append(f"lengths from |antenna gap| - IVS: {({n: round(l, 3) for n, l in lengths.items()})}; "
                 f"imputed {IMPUTED_LENGTH} m for vehicles {imputed}")
    vehicles, dropped = [], {}
    for n in nums:
        e, nn, v = (df[f"{k}{n}"].to_numpy() for k in ("E", "N", "Speed"))
        have = np.isfinite(e) & np.isfinite(nn) & np.isfinite(v)
        dropped[n] = int((~have).sum())
        if have.sum() < 2:
            continue
        s = _project_on_path(pth, cum, np.column_stack([e, nn])[have], lead_s_all[have])
        a = np.gradient(v[have], frame[have] * dt)
        leader = n - 1 if (n - 1) in nums else -1
        veh = vehicle_rows(n, n, frame[have], dt, s + 0.0, v[have], a,
                           lengths.get(n, IMPUTED_LENGTH), leader)
        validate(veh, path, rows=lines[have],
                 source_columns={"s": f"E{n}", "v": f"Speed{n}", "time": "Time"},
                 allow_implausible=allow_implausible)
        vehicles.append(veh)
    notes.append(f"rows with a missing position or speed dropped per vehicle: {dropped}; "
                 "acceleration = gradient of speed")
    no_lead = [n for n in nums[1:] if (n - 1) not in nums]
    if no_lead:
        notes.append(f"vehicles {no_lead} follow a vehicle without data: no leader")
    out, short = drop_short_vehicles(pd.concat(vehicles, ignore_index=True))
    acc = f"ACC {info.get('ACC', ['?'])[0]} {''.join(info.get('Distance_setting', []))}".strip()
    meta = TracksMeta(dt=dt, dataset="openacc", location="zalazone", direction=acc,
                      source_files=(str(path),), notes=tuple(notes + short))
    return Tracks(df=normalise(out), meta=meta, road=one_lane_road(out["s"].to_numpy(), "zalazone"),
                  extra={"pairs": [(n, n - 1) for n in nums if (n - 1) in nums], "lengths": lengths})


def split_platoon(t: Tracks) -> list[Tracks]:
    """One Tracks per consecutive (follower, leader) at the frames where both exist."""
    out = []
    for fid, lid in t.extra["pairs"]:
        f, l = t.vehicle(fid), t.vehicle(lid)
        both = np.intersect1d(f["frame"], l["frame"])
        if len(both) < 2:
            continue
        df = pd.concat([f[f["frame"].isin(both)], l[l["frame"].isin(both)].assign(leader_id=-1)])
        out.append(Tracks(df=normalise(df), meta=t.meta, road=t.road, extra={"pairs": [(fid, lid)]}))
    return out
