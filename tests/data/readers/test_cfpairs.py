"""Car-following pair readers on the real files (I-80 pairs, metric pairs, OpenACC)."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sumo_pf.errors import InputError
from sumo_pf.data.readers import detect, read
from sumo_pf.data.readers.cfpairs import list_pair_files, read_pairs
from sumo_pf.data.readers.ngsim.common import FT
from sumo_pf.data.readers.single_lane import IMPUTED_LENGTH
from sumo_pf.data.tracks import gaps

I80 = "cf_pairs/i80_teryzh/train"
METRIC = "cf_pairs/mccarthy/ngsim_16pairs.csv"
OPENACC = ["openacc/zalazone_no_ACC_handling_part40.csv", "openacc/zalazone_medium_setting_dynamic_part8.csv"]


def _one_i80(shared_data):
    return sorted((shared_data / I80).glob("*_f755_l751_*.csv"))[0]


def test_i80_pair_units_and_gap_by_hand(shared_data):
    path = _one_i80(shared_data)
    assert detect(path) == "cf-pairs"
    t = read(path)
    raw = pd.read_csv(path)
    assert set(t.vehicle_ids) == {755, 751}
    f, l = t.vehicle(755), t.vehicle(751)
    r = raw.iloc[10]
    assert f["s"].iloc[10] == pytest.approx(r["x_follower"] * 0.3048)
    assert f["v"].iloc[10] == pytest.approx(r["v_follower"] * 0.3048)
    assert l["length"].iloc[10] == pytest.approx(r["leader_length"] * 0.3048)
    assert f["time"].iloc[10] == pytest.approx(r["t"], abs=1e-6)
    assert (f["leader_id"] == 751).all() and (l["leader_id"] == -1).all()
    # spacing is the bumper-to-bumper gap: equals tracks.gaps (which subtracts the leader length)
    g = gaps(t.df)[t.df["vehicle_id"].to_numpy() == 755]
    assert np.abs(g - raw["spacing"].to_numpy() * FT).max() < 1e-6


@pytest.mark.slow  # reads all 297 pair files
def test_i80_directory_honours_manifest(shared_data):
    listing = list_pair_files(shared_data / I80)
    manifest = pd.read_csv(shared_data / I80 / ".." / "manifest.csv")
    n_csv = len(list((shared_data / I80).glob("*.csv")))
    assert len(listing.files) + len(listing.missing) == len(manifest)
    assert len(listing.files) + len(listing.ignored) == n_csv
    pairs = read_pairs(shared_data / I80)
    assert len(pairs) == len(listing.files)
    for t in pairs[:20]:
        assert t.n_vehicles == 2
        fol = t.df[t.df["leader_id"] >= 0]
        assert fol["vehicle_id"].nunique() == 1
        assert fol["frame"].nunique() == t.df["frame"].nunique()   # leader at every frame
        assert np.nanmin(gaps(t.df)) > 0
        assert any("ignored" in n for n in t.meta.notes)


def test_metric_pairs(shared_data):
    path = shared_data / METRIC
    assert detect(path) == "cf-pairs-metric"
    raw = pd.read_csv(path, encoding="utf-8-sig")
    pairs = read_pairs(path)
    assert len(pairs) == raw["trajectory_number"].nunique() == 16
    first = pairs[0]
    sub = raw[raw["trajectory_number"] == 1]
    fol = first.df[first.df["leader_id"] >= 0]
    assert fol["s"].to_numpy() == pytest.approx(sub["follower_position(m)"].to_numpy())
    g = gaps(first.df)[first.df["leader_id"].to_numpy() >= 0]
    front = (sub["leader_position(m)"] - sub["follower_position(m)"]).to_numpy()
    assert g == pytest.approx(front - IMPUTED_LENGTH)
    # one Tracks with all pairs kept apart in s
    joined = read(path)
    assert joined.n_vehicles == 32 and np.nanmin(gaps(joined.df)) > 0
    inferred_ok = joined.df.groupby("vehicle_id")["s"].agg(["min", "max"]).sort_values("min")
    assert (inferred_ok["min"].to_numpy()[2::2] > inferred_ok["max"].to_numpy()[1:-1:2]).all()


@pytest.mark.slow  # 280-445 s platoons at 10 Hz
@pytest.mark.parametrize("name", OPENACC)
def test_openacc_platoon(shared_data, name):
    path = shared_data / name
    assert detect(path) == "openacc"
    t = read(path)
    raw = pd.read_csv(path, skiprows=5)
    nums = sorted(int(c[5:]) for c in raw.columns if c.startswith("Speed"))
    assert sorted(t.vehicle_ids) == nums
    # speeds are the raw column, rows with a missing value are absent
    n = nums[1]
    veh = t.vehicle(n)
    ok = raw[[f"Speed{n}", f"E{n}", f"N{n}"]].notna().all(axis=1)
    assert len(veh) == ok.sum()
    assert veh["v"].to_numpy() == pytest.approx(raw.loc[ok, f"Speed{n}"].to_numpy())
    # leader = the next vehicle number ahead, and it is ahead in s
    df = t.df.copy()
    df["gap"] = gaps(df)
    for fid, lid in t.extra["pairs"]:
        assert lid == fid - 1
        f = df[df["vehicle_id"] == fid].set_index("frame")
        ivs = pd.Series(raw[f"IVS{lid}"].to_numpy(), index=np.rint(raw["Time"] / 0.1).astype(int))
        diff = (f["gap"] - ivs.reindex(f.index)).dropna()
        assert len(diff) > 0.9 * len(f)
        assert diff.abs().median() < 0.15 and diff.abs().quantile(0.99) < 1.2   # arc vs chord, GNSS
    # per-pair split for the fits
    pairs = read_pairs(path)
    assert len(pairs) == len(t.extra["pairs"])
    assert all(p.df.loc[p.df["leader_id"] >= 0, "vehicle_id"].nunique() == 1 for p in pairs)


def test_bad_pair_files(tmp_path, shared_data):
    src = _one_i80(shared_data).read_text().splitlines()
    bad = tmp_path / "x_f1_l2.csv"
    cells = src[5].split(",")
    cells[2] = "abc"
    bad.write_text("\n".join(src[:5] + [",".join(cells)] + src[6:]) + "\n")
    with pytest.raises(InputError) as e:
        read(bad)
    assert (e.value.row, e.value.column) == (6, "v_follower")
    trunc = tmp_path / "t_f1_l2.csv"
    trunc.write_text("\n".join(src[:8] + [",".join(src[8].split(",")[:4])]) + "\n")
    with pytest.raises(InputError) as e:
        read(trunc, format="cf-pairs")
    assert e.value.row == 9
    cols = tmp_path / "c_f1_l2.csv"
    cols.write_text(src[0].replace("spacing", "gap") + "\n" + src[1] + "\n")
    with pytest.raises(InputError, match="spacing"):
        read(cols, format="cf-pairs")
    with pytest.raises(InputError):
        read_pairs(tmp_path / "nowhere")
