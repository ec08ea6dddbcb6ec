"""Car-following pairs as plain arrays: one follower and its leader on a shared clock.

The files are read by :mod:`sumo_pf.data.readers.cfpairs` (one Tracks per pair, with its
file/row/column errors); this module turns those Tracks into :class:`Pair` arrays, the
form the follower simulation, the offline fits and the calibration table work on.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Sequence

import numpy as np

from sumo_pf.data.readers.cfpairs import IMPUTED_LENGTH, list_pair_files, read_pairs
from sumo_pf.data.tracks import Tracks
from sumo_pf.errors import InputError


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
    follower_length: float = IMPUTED_LENGTH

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


def pair_from_tracks(tracks: Tracks) -> Pair:
    """Turn a pair Tracks (one follower whose ``leader_id`` is the leader at every frame,
    as :func:`sumo_pf.data.readers.cfpairs.read_pairs` returns) into a :class:`Pair`."""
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


def _as_given(folder: Path, f: Path) -> Path:
    """``f`` (resolved by the reader) as a path below ``folder`` as the user typed it, so
    errors and the missing list name what was asked for."""
    try:
        return folder / f.relative_to(folder.resolve())
    except ValueError:  # reached through a symlink out of the folder
        return f


def _listed(folder: Path, missing: list[Path] | None) -> list[Path]:
    """The files ``folder/manifest.csv`` lists (cfpairs.list_pair_files)."""
    listing = list_pair_files(folder)
    if missing is not None:
        missing.extend(_as_given(folder, Path(m)) for m in listing.missing)
    return [_as_given(folder, f) for f in listing.files]


def pair_files(spec: str | Path | Sequence[str | Path],
               missing: list[Path] | None = None) -> list[Path]:
    """Expand ``--pairs``: a directory (the files its own ``manifest.csv`` lists, if it has
    one, else every ``*.csv`` below it), or explicit files. Manifest entries whose file is
    absent (the I-80 manifest lists 3 such) are skipped and appended to ``missing``.
    Only the folder's OWN manifest counts: a sub-folder such as ``i80_teryzh/train`` means
    all of its files (list_pair_files alone would apply the parent's manifest)."""
    items = [spec] if isinstance(spec, (str, Path)) else list(spec)
    out: list[Path] = []
    for item in items:
        p = Path(item)
        if p.is_dir() and (p / "manifest.csv").exists():
            out.extend(_listed(p, missing))
        elif p.is_dir():
            out.extend(sorted(f for f in p.rglob("*.csv") if f.name != "manifest.csv"))
        elif p.exists():
            out.append(p)
        else:
            raise InputError("no such file or directory", file=p)
    if not out:
        raise InputError(f"no pair files found in {spec}")
    seen: set[Path] = set()
    for f in out:  # a file named twice (overlapping globs) would count its pair twice
        key = f.resolve()
        if key in seen:
            raise InputError("pair file given twice (overlapping folders or patterns?)", file=f)
        seen.add(key)
    return out


def load_pairs(spec: str | Path | Sequence[str | Path],
               missing: list[Path] | None = None) -> list[Pair]:
    """The pairs of every file :func:`pair_files` finds, in order (a metric or OpenACC
    file may hold several)."""
    return [pair_from_tracks(tr) for f in pair_files(spec, missing) for tr in read_pairs(f)]
