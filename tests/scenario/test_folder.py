"""convert -> scenario folder -> Scenario.load, on the committed real NGSIM fixtures."""
from __future__ import annotations

import hashlib
import json
import shutil

import pandas as pd
import pytest

from sumo_pf.errors import InputError
from sumo_pf.scenario.folder import MANIFEST, Scenario, convert

NGSIM = "ngsim/i80_18col_40-46s.txt"
COIFMAN = "ngsim/i80_coifman-li_frames1000-1299.csv"



@pytest.fixture(scope="module")
def converted(fixtures, tmp_path_factory):
    path = fixtures / NGSIM
    assert path.exists(), f"committed fixture {path} is missing"
    out = tmp_path_factory.mktemp("conv") / "sc"
    convert([path], out)
    return out


def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_convert_writes_a_complete_consistent_folder(ngsim, tmp_path):
    before = _sha(ngsim)
    sc = convert([ngsim], tmp_path / "sc")
    assert _sha(ngsim) == before  # inputs are never modified
    m = json.loads((tmp_path / "sc" / MANIFEST).read_text())
    assert m["sources"][0]["sha256"] == before
    assert m["sources"][0]["bytes"] == ngsim.stat().st_size
    assert m["dataset"] == "ngsim" and m["location"] == "i-80"
    assert m["vehicles"] == sc.tracks.n_vehicles == sc.tracks.df["vehicle_id"].nunique()
    assert m["frames"] == list(sc.tracks.frames)
    assert m["lanes"] == len(m["road"]["lanes"])
    assert m["meta"]["notes"]  # what the reader did is kept
    loaded = Scenario.load(tmp_path / "sc")
    pd.testing.assert_frame_equal(loaded.tracks.df, sc.tracks.df)
    assert loaded.tracks.road == sc.tracks.road and loaded.tracks.meta == sc.tracks.meta
    for f in (loaded.net_file, loaded.rou_file, loaded.vtypes_file, loaded.fcd_file, loaded.cfg_file):
        assert f.exists() and f.name.startswith("scenario.")
    # the rou.xml holds every vehicle once, sorted by depart; the FCD every recorded row
    rou = loaded.rou_file.read_text()
    assert rou.count("<vehicle ") == loaded.tracks.n_vehicles
    departs = [float(x.split('"')[0]) for x in rou.split('depart="')[1:]]
    assert departs == sorted(departs)
    # the FCD: every recorded row, and one leave entry per vehicle ending before the last frame
    last = loaded.tracks.df.groupby("vehicle_id")["frame"].max()
    n_leave = int((last < loaded.tracks.frames[1]).sum())
    assert loaded.fcd_file.read_text().count("<vehicle ") == len(loaded.tracks.df) + n_leave


def test_same_input_same_bytes(ngsim, tmp_path):
    convert([ngsim], tmp_path / "a", name="x")
    convert([ngsim], tmp_path / "b", name="x")
    for f in sorted((tmp_path / "a").iterdir()):
        if f.name == MANIFEST:  # holds the input path, otherwise identical
            a = json.loads(f.read_text()); b = json.loads((tmp_path / "b" / f.name).read_text())
            assert a == b
        else:
            assert f.read_bytes() == (tmp_path / "b" / f.name).read_bytes(), f.name


def test_existing_out_needs_force(ngsim, tmp_path):
    convert([ngsim], tmp_path / "sc")
    with pytest.raises(InputError, match="--force"):
        convert([ngsim], tmp_path / "sc")
    convert([ngsim], tmp_path / "sc", force=True, name="renamed")
    assert Scenario.load(tmp_path / "sc").name == "renamed"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sc"]  # no temporary leftovers


def test_several_files_are_concatenated_with_offset_ids(fixtures, tmp_path):
    path = fixtures / COIFMAN
    assert path.exists(), f"committed fixture {path} is missing"
    one = convert([path], tmp_path / "one").tracks
    two = convert([path, path], tmp_path / "two").tracks
    assert two.n_vehicles == 2 * one.n_vehicles
    assert len(two.df) == 2 * len(one.df)
    assert two.df["source_id"].nunique() == one.df["source_id"].nunique()
    led = two.df[two.df["leader_id"] >= 0]
    ids = set(two.df["vehicle_id"])
    assert set(led["leader_id"]) <= ids


def test_files_that_do_not_fit_are_refused(ngsim, fixtures, tmp_path):
    other = fixtures / COIFMAN
    assert other.exists(), f"committed fixture {other} is missing"
    with pytest.raises(InputError) as err:
        convert([ngsim, other], tmp_path / "mixed")
    assert str(other) in err.value.one_line() and "does not fit" in err.value.one_line()
    assert not (tmp_path / "mixed").exists()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("damage", ["missing_manifest", "corrupt_manifest", "missing_file",
                                    "corrupt_tracks", "no_dir"])
def test_damaged_scenarios_name_the_file(converted, tmp_path, damage):
    shutil.copytree(converted, tmp_path / "sc")
    sc = Scenario.load(tmp_path / "sc")
    target = {"missing_manifest": tmp_path / "sc" / MANIFEST,
              "corrupt_manifest": tmp_path / "sc" / MANIFEST,
              "missing_file": sc.fcd_file, "corrupt_tracks": tmp_path / "sc" / "tracks.parquet",
              "no_dir": tmp_path / "nowhere"}[damage]
    if damage in ("missing_manifest", "missing_file"):
        target.unlink()
    elif damage == "corrupt_manifest":
        target.write_text('{"name": "x", ')
    elif damage == "corrupt_tracks":
        target.write_bytes(b"not parquet at all")
    with pytest.raises(InputError) as err:
        Scenario.load(tmp_path / ("nowhere" if damage == "no_dir" else "sc"))
    assert err.value.file == str(target)


def test_convert_reuses_a_network_that_fits(fixtures, converted, tmp_path):
    net = next(converted.glob("*.net.xml"))
    sc = convert([fixtures / NGSIM], tmp_path / "again", network=net)
    for f in converted.iterdir():
        if f.name != MANIFEST:
            assert (tmp_path / "again" / f.name).read_bytes() == f.read_bytes(), f.name
    built = json.loads((converted / MANIFEST).read_text())
    assert sc.manifest["network"] == built["network"]
    assert list(sc.manifest["meta"]["notes"][:-1]) == built["meta"]["notes"]
    assert "reused" in sc.manifest["meta"]["notes"][-1]


def test_convert_refuses_a_network_that_does_not_fit(fixtures, converted, tmp_path):
    with pytest.raises(InputError, match="lane") as e:
        convert([fixtures / COIFMAN], tmp_path / "cl", network=next(converted.glob("*.net.xml")))
    assert e.value.file.endswith(".net.xml")
    assert not (tmp_path / "cl").exists()
