"""The writers write what the readers read: a Tracks table written as NGSIM (clean and
with its quirks) or highD and read back by sumo-pf's own readers gives the same vehicles,
positions, speeds, lanes and leaders, to the files' rounding."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sumo_pf.data.readers import read
from sumo_pf.data.tracks import Tracks, TracksMeta, infer_leaders, lane_road, normalise
from sumo_pf.data.writers.highd import write_highd
from sumo_pf.data.writers.ngsim import REUSE_GAP_FRAMES, file_ids, write_ngsim

W = 3.6576


def table(dt: float = 0.1, n: int = 14, seed: int = 3) -> Tracks:
    """``n`` vehicles on 3 lanes, entering one after another, one lane change each for
    vehicles 4 and 9; leaders inferred (nearest ahead in the lane)."""
    rng = np.random.default_rng(seed)
    rows = []
    steps = int(round(12.0 / dt))
    for i in range(n):
        lane = i % 3
        f0 = 1 + int(round(i * 1.7 / dt))
        v0 = rng.uniform(18, 28)
        k = np.arange(steps)
        v = v0 + np.sin(k * dt / 2.0)
        s = 5.0 + np.cumsum(v) * dt
        ln = np.full(steps, lane)
        if i in (4, 9):
            ln[steps // 2:] = (lane + 1) % 3
        d = -(3 - ln - 0.5) * W + rng.normal(0, 0.1, steps)
        rows.append(pd.DataFrame({"vehicle_id": i + 1, "frame": f0 + k, "s": s, "d": d, "lane": ln,
                                  "v": v, "a": np.gradient(v, dt), "length": 4.5 if i != 6 else 12.0,
                                  "width": 1.8, "vclass": "passenger" if i != 6 else "truck"}))
    df = pd.concat(rows, ignore_index=True)
    df = df[df["s"] <= 300.0].reset_index(drop=True)
    df["time"] = df["frame"] * dt
    df["source_id"] = df["vehicle_id"]
    df["source_lane"] = df["lane"]
    df["leader_id"] = infer_leaders(df.assign(leader_id=-1))
    road = lane_road([(i, -(3 - i) * W, -(2 - i) * W) for i in range(3)], 0.0, 300.0)
    return Tracks(df=normalise(df), meta=TracksMeta(dt=dt, dataset="synthetic"), road=road)


def _compare(orig: pd.DataFrame, back: pd.DataFrame, id_map: dict[int, int], frame_shift: int,
             tol_s: float) -> None:
    o = orig.assign(vehicle_id=orig["vehicle_id"].map(id_map), frame=orig["frame"] - frame_shift,
                    leader_id=orig["leader_id"].map(id_map).fillna(-1).astype(np.int64))
    m = o.merge(back, on=["vehicle_id", "frame"], suffixes=("", "_r"))
    assert len(m) == len(o) == len(back)
    for c, tol in (("s", tol_s), ("v", 0.01), ("length", 0.05), ("width", 0.05)):
        assert np.max(np.abs(m[c] - m[f"{c}_r"])) < tol, c
    assert np.max(np.abs(m["d"] - m["d_r"])) < 0.02  # lane borders re-estimated from the data
    assert (m["lane"] == m["lane_r"]).all()
    # a leader whose front is within the files' rounding of its follower's may be judged
    # "not ahead" after rounding (the reader then takes the next one): those rows aside
    s_of = pd.Series(o["s"].to_numpy(), index=pd.MultiIndex.from_arrays([o["vehicle_id"], o["frame"]]))
    s_lead = s_of.reindex(pd.MultiIndex.from_arrays([m["leader_id"], m["frame"]])).to_numpy()
    tie = np.abs(s_lead - m["s"].to_numpy()) < 0.02
    assert tie.mean() < 0.01
    assert (m["leader_id"] == m["leader_id_r"])[~tie].all()
    assert set(m["vclass_r"]) == {"passenger", "truck"}


def test_ngsim_round_trip(tmp_path: Path) -> None:
    tr = table()
    ids = write_ngsim(tr, tmp_path / "rec.txt")
    back = read(tmp_path / "rec.txt")
    assert (ids["file_id"] == ids["vehicle_id"]).all()
    assert back.dt == pytest.approx(0.1)
    assert back.road.n_lanes == 3
    _compare(tr.df, back.df, dict(zip(ids["vehicle_id"], ids["read_id"])), 0, 0.003)
    assert np.allclose(sorted(l.width for l in back.road.lanes), W, atol=0.05)


def test_ngsim_quirks_round_trip(tmp_path: Path) -> None:
    """Reused ids come back as the ids file_ids() announces, Frame_ID is judged not a clock,
    and rows naming an absent Preceding fall back to the same-lane leader (the same one)."""
    tr = table(n=20)
    ids = write_ngsim(tr, tmp_path / "rec.txt", quirks=True, seed=1)
    assert ids["file_id"].nunique() < len(ids)  # some ids are reused
    back = read(tmp_path / "rec.txt")
    notes = " ".join(back.meta.notes)
    assert "reused within the file" in notes and "not a shared clock" in notes
    assert "absent from that frame" in notes
    _compare(tr.df, back.df, dict(zip(ids["vehicle_id"], ids["read_id"])),
             int(tr.df["frame"].min()), 0.003)


def test_reused_ids_wait_for_the_gap() -> None:
    df = pd.DataFrame({"vehicle_id": [1, 1, 2, 2, 3, 3], "frame": [0, 50, 10, 60, 50 + REUSE_GAP_FRAMES,
                                                                   300]})
    ids = file_ids(df, reuse=True)
    assert ids["file_id"].tolist() == [1, 2, 1]
    assert ids["read_id"].tolist() == [1, 2, 1 + 10 ** 6]


def test_highd_round_trip(tmp_path: Path) -> None:
    tr = table(dt=0.04)
    write_highd(tr, tmp_path)
    back = read(tmp_path / "01_tracks.csv")
    assert back.dt == pytest.approx(0.04)
    assert back.road.n_lanes == 3
    ident = {int(v): int(v) for v in tr.df["vehicle_id"].unique()}
    _compare(tr.df, back.df, ident, 0, 0.006)
