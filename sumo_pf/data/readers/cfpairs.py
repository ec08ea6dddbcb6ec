"""Car-following pairs and platoons -> Tracks: I-80 pair files, metric pair files, OpenACC.

What the files hold (checked on the real data in ../shared/data/cf_pairs and openacc):

* ``cf-pairs`` (I-80 reconstructed, feet): ``x_*`` are FRONT bumpers and ``spacing`` is
  ALREADY the bumper-to-bumper gap: ``spacing == x_leader - x_follower - leader_length`` to
  1e-9 on all 297 files. The follower's length is not given: :data:`IMPUTED_LENGTH`.
* ``cf-pairs-metric`` (metres, ``trajectory_number``): relative front-to-front positions
  and no lengths; both lengths are imputed (:data:`IMPUTED_LENGTH`), so gaps are
  front-to-front minus 4.5 m. One Tracks holds all pairs, each shifted in ``s`` by
  :data:`PAIR_SPACING` beyond the previous one so that pairs never interact.
* ``openacc``: five metadata lines, then per vehicle N ``SpeedN, EN, NN, ...`` and ``IVSN``
  = bumper gap from vehicle N to the next vehicle number. Positions are GNSS antenna
  positions; ``s`` is the distance along the first vehicle's path (each antenna projected
  onto it), the leader's length is ``median(|antenna_N - antenna_N+1| - IVS_N)`` (constant
  to 1e-3 m on the real files, so IVS was computed exactly that way).

:func:`read_pairs` returns one Tracks per (follower, leader) pair, for the offline fits.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np
import pandas as pd

from sumo_pf.errors import InputError
from sumo_pf.data.tracks import Road, Tracks, TracksMeta, drop_short_vehicles, lane_road, normalise, validate

FT = 0.3048
#: length (m) given to a vehicle whose length the data does not state.
IMPUTED_LENGTH = 4.5
#: width (m) given to every vehicle here (none of these formats has widths).
IMPUTED_WIDTH = 1.8
#: lane width (m) of the single-lane Road: 12 ft, the NGSIM/US standard.
LANE_WIDTH = 3.66
#: s offset (m) between successive pairs of a metric pair file read as one Tracks.
PAIR_SPACING = 1000.0

I80_COLUMNS = ("t", "x_follower", "v_follower", "a_follower", "x_leader", "v_leader",
               "a_leader", "leader_length", "spacing", "dv")
METRIC_COLUMNS = ("Time", "leader_position(m)", "follower_position(m)", "leader_speed(m/s)",
                  "follower_speed(m/s)", "leader_acc(m/s^2)", "follower_acc(m/s^2)",
                  "trajectory_number")
_PAIR_NAME = re.compile(r"_f(\d+)_l(\d+)(?:_\d+)?$")


# ------------------------------------------------------------------ CSV helpers (shared)

def read_numeric_csv(path: Path, required: Sequence[str], skiprows: int = 0,
                     allow_missing: bool = False, encoding: str = "utf-8-sig") -> tuple[pd.DataFrame, np.ndarray]:
    """Read a CSV whose ``required`` columns must all be numbers; return the frame (floats)
    and the 1-based physical line of each row. Bad cells raise :class:`InputError` naming
    file, line and column; ``allow_missing`` lets empty cells through as NaN."""
    try:
        raw = pd.read_csv(path, skiprows=skiprows, dtype=str, keep_default_na=False,
                          skip_blank_lines=False, encoding=encoding)
    except pd.errors.ParserError as exc:
        m = re.search(r"line (\d+)", str(exc))
        line = int(m.group(1)) + skiprows if m else None
        raise InputError(f"malformed CSV row ({exc})".split(", saw")[0], file=path, row=line) from None
    except (UnicodeDecodeError, pd.errors.EmptyDataError) as exc:
        raise InputError(f"cannot read as CSV: {exc}", file=path) from None
    raw.columns = [str(c).strip() for c in raw.columns]
    missing = [c for c in required if c not in raw.columns]
    if missing:
        raise InputError(f"missing column(s) {', '.join(missing)}; found {', '.join(raw.columns)}",
                         file=path, row=skiprows + 1)
    lines = np.arange(len(raw)) + skiprows + 2
    blank = (raw == "").all(axis=1).to_numpy()
    if blank.any():
        raise InputError("empty line", file=path, row=int(lines[np.flatnonzero(blank)[0]]))
    out = pd.DataFrame(index=raw.index)
    for col in required:
        text = raw[col].str.strip()
        num = pd.to_numeric(text, errors="coerce")
        bad = num.isna() & ((text != "") | (not allow_missing))
        if bad.any():
            i = int(np.flatnonzero(bad.to_numpy())[0])
            what = "empty (missing value or truncated row)" if text.iloc[i] == "" else f"{text.iloc[i]!r} is not a number"
            raise InputError(what, file=path, row=int(lines[i]), column=col)
        out[col] = num.astype(float)
    return out, lines


def _frames(t: np.ndarray, path: Path, lines: np.ndarray, column: str) -> tuple[np.ndarray, float]:
    """Shared integer clock from a time column sampled at a constant step."""
    steps = np.diff(t)
    dt = float(np.median(steps)) if len(steps) else 0.1
    if not dt > 0:
        raise InputError("time does not increase", file=path, row=int(lines[1]) if len(lines) > 1 else None, column=column)
    frame = np.rint(t / dt).astype(np.int64)
    off = np.abs(t / dt - frame) > 0.01
    if off.any():
        i = int(np.flatnonzero(off)[0])
        raise InputError(f"time {t[i]} is not on the {dt:g} s grid", file=path, row=int(lines[i]), column=column)
    return frame, round(dt, 6)


def _one_lane(s: np.ndarray, name: str) -> Road:
    return lane_road([(0, -LANE_WIDTH, 0.0)], float(np.floor(s.min())), float(np.ceil(s.max())), name=name)


def _vehicle(vid: int, src: int, frame: np.ndarray, dt: float, s: np.ndarray, v: np.ndarray,
             a: np.ndarray, length: np.ndarray | float, leader: int, vclass: str = "passenger",
             source_lane: int = 0) -> pd.DataFrame:
    n = len(frame)
    return pd.DataFrame({
        "vehicle_id": vid, "frame": frame, "time": frame * dt, "s": s, "d": -LANE_WIDTH / 2,
        "lane": 0, "v": v, "a": a, "length": np.broadcast_to(length, (n,)), "width": IMPUTED_WIDTH,
        "vclass": vclass, "leader_id": leader, "source_id": src, "source_lane": source_lane})


# ------------------------------------------------------------------------------ sniffing

def _header(head: str, skip: int = 0) -> list[str]:
    lines = head.splitlines()
    return [c.strip() for c in lines[skip].split(",")] if len(lines) > skip else []


def sniff(path: Path, head: str, fmt: str) -> bool:
    """Decide by header: the exact column sets of each format."""
    if fmt == "cf-pairs":
        return set(I80_COLUMNS) <= set(_header(head))
    if fmt == "cf-pairs-metric":
        return set(METRIC_COLUMNS) <= set(_header(head))
    if fmt == "openacc":
        lines = head.splitlines()
        return (len(lines) > 5 and lines[1].startswith("Vehicle_order") and "Time" in _header(head, 5))
    return False


def read(path: Path, fmt: str = "cf-pairs", **options: Any) -> Tracks:
    """One file -> one Tracks (all pairs / the whole platoon)."""
    path = Path(path)
    if fmt == "cf-pairs":
        return _read_i80(path, **options)
    if fmt == "cf-pairs-metric":
        return _join_pairs(_read_metric(path), path)
    if fmt == "openacc":
        return _read_openacc(path)
    raise InputError(f"format {fmt!r} is not read by the car-following reader", file=path)


# ---------------------------------------------------------------------------- I-80 pairs

def _ids_from_name(path: Path) -> tuple[int, int]:
    m = _PAIR_NAME.search(path.stem)
    return (int(m.group(1)), int(m.group(2))) if m else (2, 1)


def _read_i80(path: Path, lane: int = 0, **_: Any) -> Tracks:
    df, lines = read_numeric_csv(path, I80_COLUMNS)
    if df.empty:
        raise InputError("no data rows", file=path, row=2)
    frame, dt = _frames(df["t"].to_numpy(), path, lines, "t")
    fid, lid = _ids_from_name(path)
    if fid == lid:
        raise InputError("follower and leader have the same id in the file name", file=path)
    L = df["leader_length"].to_numpy() * FT
    leader_vclass = "truck" if np.median(L) > 8.0 else "passenger"
    fol = _vehicle(fid, fid, frame, dt, df["x_follower"].to_numpy() * FT, df["v_follower"].to_numpy() * FT,
                   df["a_follower"].to_numpy() * FT, IMPUTED_LENGTH, lid, source_lane=lane)
    lea = _vehicle(lid, lid, frame, dt, df["x_leader"].to_numpy() * FT, df["v_leader"].to_numpy() * FT,
                   df["a_leader"].to_numpy() * FT, L, -1, leader_vclass, source_lane=lane)
    validate(fol, path, rows=lines, source_columns={"s": "x_follower", "v": "v_follower", "a": "a_follower", "time": "t"})
    validate(lea, path, rows=lines, source_columns={"s": "x_leader", "v": "v_leader", "a": "a_leader",
                                                    "length": "leader_length", "time": "t"})
    gap = df["x_leader"] - df["x_follower"] - df["leader_length"]
    err = np.abs(gap - df["spacing"]).to_numpy()
    notes = [f"follower {fid}, leader {lid} (from the file name); feet -> m",
             f"follower length imputed as {IMPUTED_LENGTH} m",
             f"spacing column = bumper gap x_leader - x_follower - leader_length (max deviation {err.max() * FT:.2g} m)"]
    out = pd.concat([fol, lea], ignore_index=True)
    meta = TracksMeta(dt=dt, dataset="cf-pairs", location="i-80", direction="eastbound",
                      source_files=(str(path),), notes=tuple(notes))
    return Tracks(df=normalise(out), meta=meta, road=_one_lane(out["s"].to_numpy(), "i-80 pair"),
                  extra={"pairs": [(fid, lid)]})


@dataclass(frozen=True)
class PairFiles:
    """The pair files of a directory, after honouring its manifest.csv."""

    files: tuple[Path, ...]
    ignored: tuple[Path, ...] = ()     # in the folder but not in the manifest
    missing: tuple[str, ...] = ()      # in the manifest but not in the folder
    lanes: tuple[int, ...] = ()


def list_pair_files(path: str | Path) -> PairFiles:
    """Pair files under ``path`` (a directory, searched recursively for ``*.csv``).

    A ``manifest.csv`` in ``path`` or its parent with a ``path`` column lists the files the
    extraction kept (relative to the manifest); the rest are older extractions, ignored."""
    path = Path(path)
    if not path.is_dir():
        raise InputError("not a directory of pair files", file=path)
    all_csv = sorted(p for p in path.rglob("*.csv") if p.name != "manifest.csv")
    manifest = next((m for m in (path / "manifest.csv", path.parent / "manifest.csv") if m.exists()), None)
    if manifest is None:
        if not all_csv:
            raise InputError("no *.csv pair files", file=path)
        return PairFiles(files=tuple(all_csv), lanes=tuple(0 for _ in all_csv))
    man = pd.read_csv(manifest, dtype=str, keep_default_na=False)
    if "path" not in man.columns:
        raise InputError("manifest has no 'path' column", file=manifest, row=1)
    listed = [(manifest.parent / p).resolve() for p in man["path"]]
    lane_col = pd.to_numeric(man.get("lane", pd.Series(["0"] * len(man))), errors="coerce").fillna(0)
    present = {p.resolve() for p in all_csv}
    keep = [(p, int(ln)) for p, ln in zip(listed, lane_col) if p in present]
    missing = tuple(str(p) for p in listed if p not in present)
    ignored = tuple(p for p in all_csv if p.resolve() not in set(listed))
    if not keep:
        raise InputError("manifest lists none of the files in the folder", file=manifest)
    return PairFiles(files=tuple(p for p, _ in keep), ignored=ignored, missing=missing,
                     lanes=tuple(ln for _, ln in keep))


def read_pairs(path: str | Path | Iterable[str | Path]) -> list[Tracks]:
    """One Tracks per (follower, leader) pair; each has exactly one follower whose
    ``leader_id`` is its leader at every frame (the leader's is ``-1``).

    ``path``: a directory of I-80 pair files (manifest honoured, see
    :func:`list_pair_files`; what was ignored is in each Tracks' notes), one pair file, a
    metric pair file (one Tracks per ``trajectory_number``), an OpenACC file (one per
    consecutive recorded pair), or an iterable of pair files.
    """
    from sumo_pf.data.readers import detect

    if not isinstance(path, (str, Path)):
        return [t for p in path for t in read_pairs(p)]
    path = Path(path)
    if path.is_dir():
        listing = list_pair_files(path)
        note = (f"manifest: {len(listing.files)} file(s) kept, {len(listing.ignored)} unlisted "
                f"file(s) ignored, {len(listing.missing)} listed file(s) absent")
        out = []
        for p, lane in zip(listing.files, listing.lanes):
            t = _read_i80(p, lane=lane)
            out.append(replace(t, meta=replace(t.meta, notes=t.meta.notes + (note,))))
        return out
    fmt = detect(path)
    if fmt == "cf-pairs":
        return [_read_i80(path)]
    if fmt == "cf-pairs-metric":
        return _read_metric(path)
    if fmt == "openacc":
        return _split_platoon(_read_openacc(path))
    raise InputError(f"a {fmt} file is not a car-following pair file", file=path)


# --------------------------------------------------------------------------- metric pairs

def _read_metric(path: Path) -> list[Tracks]:
    df, lines = read_numeric_csv(path, METRIC_COLUMNS)
    if df.empty:
        raise InputError("no data rows", file=path, row=2)
    traj = df["trajectory_number"].to_numpy()
    if np.any(traj != np.rint(traj)):
        i = int(np.flatnonzero(traj != np.rint(traj))[0])
        raise InputError("trajectory_number is not an integer", file=path, row=int(lines[i]),
                         column="trajectory_number")
    out = []
    for k in pd.unique(traj.astype(np.int64)):
        sel = traj == k
        sub, ln = df[sel], lines[sel]
        frame, dt = _frames(sub["Time"].to_numpy(), path, ln, "Time")
        if np.any(np.diff(frame) <= 0):
            i = int(np.flatnonzero(np.diff(frame) <= 0)[0]) + 1
            raise InputError("time goes backwards within a trajectory", file=path, row=int(ln[i]), column="Time")
        fid, lid = 2 * int(k), 2 * int(k) - 1
        fol = _vehicle(fid, int(k), frame, dt, sub["follower_position(m)"].to_numpy(),
                       sub["follower_speed(m/s)"].to_numpy(), sub["follower_acc(m/s^2)"].to_numpy(),
                       IMPUTED_LENGTH, lid)
        lea = _vehicle(lid, int(k), frame, dt, sub["leader_position(m)"].to_numpy(),
                       sub["leader_speed(m/s)"].to_numpy(), sub["leader_acc(m/s^2)"].to_numpy(),
                       IMPUTED_LENGTH, -1)
        validate(fol, path, rows=ln, source_columns={"s": "follower_position(m)", "v": "follower_speed(m/s)",
                                                     "a": "follower_acc(m/s^2)", "time": "Time"})
        validate(lea, path, rows=ln, source_columns={"s": "leader_position(m)", "v": "leader_speed(m/s)",
                                                     "a": "leader_acc(m/s^2)", "time": "Time"})
        both = pd.concat([fol, lea], ignore_index=True)
        spacing = sub["leader_position(m)"] - sub["follower_position(m)"]
        notes = (f"trajectory_number {k}: follower id {fid}, leader id {lid}",
                 f"both lengths imputed as {IMPUTED_LENGTH} m (the file has none); min front-to-front "
                 f"spacing {spacing.min():.2f} m")
        meta = TracksMeta(dt=dt, dataset="cf-pairs-metric", location="ngsim", source_files=(str(path),), notes=notes)
        out.append(Tracks(df=normalise(both), meta=meta, road=_one_lane(both["s"].to_numpy(), f"pair {k}"),
                          extra={"pairs": [(fid, lid)]}))
    return out


def _join_pairs(pairs: list[Tracks], path: Path) -> Tracks:
    """All pairs in one Tracks, each shifted in s so no two pairs ever share road."""
    dfs, offset = [], 0.0
    for t in pairs:
        df = t.df.copy()
        df["s"] = df["s"] - df["s"].min() + offset
        offset = float(df["s"].max()) + PAIR_SPACING
        dfs.append(df)
    df = pd.concat(dfs, ignore_index=True)
    notes = (f"{len(pairs)} pairs; each pair shifted in s to start {PAIR_SPACING:g} m beyond the previous one",
             f"all lengths imputed as {IMPUTED_LENGTH} m (the file has none)")
    meta = replace(pairs[0].meta, notes=notes)
    return Tracks(df=normalise(df), meta=meta, road=_one_lane(df["s"].to_numpy(), "metric pairs"),
                  extra={"pairs": [p for t in pairs for p in t.extra["pairs"]]})


# -------------------------------------------------------------------------------- OpenACC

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


def _read_openacc(path: Path) -> Tracks:
    try:
        with open(path, encoding="utf-8-sig") as fh:
            meta_lines = [next(fh).rstrip("\r\n") for _ in range(5)]
    except (StopIteration, UnicodeDecodeError):
        raise InputError("truncated OpenACC header (expected 5 metadata lines)", file=path) from None
    info = {ln.split(",")[0]: [c for c in ln.split(",")[1:] if c != ""] for ln in meta_lines}
    if "Vehicle_order" not in info:
        raise InputError("no Vehicle_order metadata line", file=path, row=2)
    order = info["Vehicle_order"]
    header = pd.read_csv(path, skiprows=5, nrows=0).columns
    nums = sorted(int(c[5:]) for c in header if re.fullmatch(r"Speed\d+", c))
    if not nums:
        raise InputError("no SpeedN columns", file=path, row=6)
    ivs = [c for c in header if re.fullmatch(r"IVS\d+", c)]
    cols = ["Time"] + [f"{k}{n}" for n in nums for k in ("Speed", "E", "N")] + ivs
    df, lines = read_numeric_csv(path, cols, skiprows=5, allow_missing=True)
    if df["Time"].isna().any():
        i = int(np.flatnonzero(df["Time"].isna().to_numpy())[0])
        raise InputError("empty Time", file=path, row=int(lines[i]), column="Time")
    frame, dt = _frames(df["Time"].to_numpy(), path, lines, "Time")
    notes = [f"vehicles {nums} of Vehicle_order {order}; GNSS antenna positions projected on "
             f"vehicle {nums[0]}'s path"]

    # the first vehicle's path, thinned to >= 0.5 m steps and extended 500 m backwards
    lead = df[[f"E{nums[0]}", f"N{nums[0]}"]].to_numpy()
    ok = np.isfinite(lead).all(axis=1)
    if ok.sum() < 2:
        raise InputError(f"vehicle {nums[0]} has no positions", file=path, column=f"E{nums[0]}")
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
    lead_s_all = np.interp(np.arange(len(df)), np.flatnonzero(ok), lead_s)

    lengths: dict[int, float] = {}
    for n_a, n_b in zip(nums[:-1], nums[1:]):
        if f"IVS{n_a}" in ivs and n_b == n_a + 1:
            dist = np.hypot(df[f"E{n_a}"] - df[f"E{n_b}"], df[f"N{n_a}"] - df[f"N{n_b}"])
            lengths[n_a] = float(np.nanmedian(dist - df[f"IVS{n_a}"]))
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
        veh = _vehicle(n, n, frame[have], dt, s + 0.0, v[have], a, lengths.get(n, IMPUTED_LENGTH), leader)
        validate(veh, path, rows=lines[have], source_columns={"s": f"E{n}", "v": f"Speed{n}", "time": "Time"})
        vehicles.append(veh)
    notes.append(f"rows with a missing position or speed dropped per vehicle: {dropped}; "
                 "acceleration = gradient of speed")
    no_lead = [n for n in nums[1:] if (n - 1) not in nums]
    if no_lead:
        notes.append(f"vehicles {no_lead} follow a vehicle without data: no leader")
    out = pd.concat(vehicles, ignore_index=True)
    out, short = drop_short_vehicles(out)
    meta = TracksMeta(dt=dt, dataset="openacc", location="zalazone",
                      direction=f"ACC {info.get('ACC', ['?'])[0]} {''.join(info.get('Distance_setting', []))}".strip(),
                      source_files=(str(path),), notes=tuple(notes + short))
    return Tracks(df=normalise(out), meta=meta, road=_one_lane(out["s"].to_numpy(), "zalazone"),
                  extra={"pairs": [(n, n - 1) for n in nums if (n - 1) in nums], "lengths": lengths})


def _split_platoon(t: Tracks) -> list[Tracks]:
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
