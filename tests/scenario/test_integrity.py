"""Scenario folders are not trusted blindly (issue 12, item 4): checksums, paths inside the
folder, every field checked, parquet read as one file, the table held to the schema."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest

from sumo_pf.errors import InputError
from sumo_pf.scenario.folder import MANIFEST, UNVERIFIED_NOTE, Scenario, convert
from sumo_pf.scenario.manifest import sha256_file
from tests.helpers import SAMPLE

COIFMAN = "ngsim/i80_coifman-li_frames1000-1299.csv"


@pytest.fixture(scope="module")
def made(fixtures, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("integrity") / "sc"
    convert([fixtures / COIFMAN], out)
    return out


@pytest.fixture
def sc(made, tmp_path) -> Path:
    """A fresh copy of the converted scenario to damage."""
    return Path(shutil.copytree(made, tmp_path / "sc"))


def _manifest(sc: Path) -> dict:
    return json.loads((sc / MANIFEST).read_text())


def _edit(sc: Path, **changes) -> None:
    m = _manifest(sc)
    for k, v in changes.items():
        if v is KeyError:
            m.pop(k)
        else:
            m[k] = v
    (sc / MANIFEST).write_text(json.dumps(m))


def _refused(sc: Path, match: str, file: str | None = None) -> InputError:
    with pytest.raises(InputError) as info:
        Scenario.load(sc)
    assert match in info.value.message, info.value.one_line()
    if file is not None:
        assert info.value.file.endswith(file), info.value.one_line()
    assert "\n" not in info.value.one_line()
    return info.value


def test_manifest_records_a_checksum_of_every_named_file(made):
    m = _manifest(made)
    assert set(m["checksums"]) == set(m["files"].values())
    for name, digest in m["checksums"].items():
        assert sha256_file(made / name) == digest
    loaded = Scenario.load(made)
    assert UNVERIFIED_NOTE not in loaded.tracks.meta.notes


def test_one_flipped_byte_in_tracks_parquet_is_refused(sc):
    p = sc / "tracks.parquet"
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0x01
    p.write_bytes(bytes(data))
    _refused(sc, "differs from the checksum", "tracks.parquet")


def test_edited_network_file_is_refused(sc):
    net = next(sc.glob("*.net.xml"))
    net.write_text(net.read_text().replace("road", "r0ad", 1))
    _refused(sc, "differs from the checksum", net.name)


@pytest.mark.parametrize("name", ["../outside.parquet", "/etc/passwd", "sub/../../x", "C:\\x"])
def test_paths_outside_the_folder_are_refused(sc, name):
    m = _manifest(sc)
    _edit(sc, files={**m["files"], "tracks": name})
    _refused(sc, "outside the scenario folder", MANIFEST)


def test_symlink_out_of_the_folder_is_refused(sc, tmp_path):
    (tmp_path / "elsewhere.parquet").write_bytes((sc / "tracks.parquet").read_bytes())
    (sc / "link.parquet").symlink_to(tmp_path / "elsewhere.parquet")
    m = _manifest(sc)
    _edit(sc, files={**m["files"], "tracks": "link.parquet"})
    _refused(sc, "resolves outside", MANIFEST)


@pytest.mark.parametrize("key,value,match", [
    ("rows", KeyError, "missing ['rows']"), ("dt", -0.1, "time step"), ("dt", "0.1", "finite"),
    ("dt", 0.2, "differs from meta.dt"), ("rows", 5, "rows"), ("frames", [1, 2], "frames"),
    ("frames", "x", "frames"), ("network", {"edge": "road"}, "network"), ("road", [], "road"),
    ("vehicles", 1.5, "vehicles"), ("files", "x", "files"),
])
def test_every_field_is_validated(sc, key, value, match):
    _edit(sc, **{key: value})
    _refused(sc, match)


def test_old_folder_without_checksums_loads_and_says_so_once(made, tmp_path):
    old = Path(shutil.copytree(made, tmp_path / "old"))
    _edit(old, checksums=KeyError)
    loaded = Scenario.load(old)
    assert loaded.tracks.meta.notes.count(UNVERIFIED_NOTE) == 1
    pd.testing.assert_frame_equal(loaded.tracks.df, Scenario.load(made).tracks.df)


def test_committed_sample_still_loads():
    assert len(Scenario.load(SAMPLE).tracks.df) == _manifest(SAMPLE)["rows"]


def test_scenario_under_a_partition_like_folder_loads(made, tmp_path):
    copy = Path(shutil.copytree(made, tmp_path / "seed=1" / "sc"))
    a, b = Scenario.load(copy), Scenario.load(made)
    pd.testing.assert_frame_equal(a.tracks.df, b.tracks.df)


def _rewrite_table(sc: Path, change) -> None:
    """Damage the table AND update its checksum: the schema must still catch it."""
    df = pd.read_parquet(sc / "tracks.parquet")
    change(df)
    df.to_parquet(sc / "tracks.parquet", index=False)
    m = _manifest(sc)
    _edit(sc, checksums={**m["checksums"], "tracks.parquet": sha256_file(sc / "tracks.parquet")})


@pytest.mark.parametrize("column,value,match", [
    ("s", float("nan"), "not a finite number"), ("lane", 99, "not a lane"),
    ("v", 1e12, "absurd speed"), ("leader_id", 123456789, "names no vehicle"),
    ("time", 1e6, "not frame x dt"),
])
def test_a_rewritten_table_is_held_to_the_schema(sc, column, value, match):
    _rewrite_table(sc, lambda df: df.__setitem__(column, df[column].where(df.index != 7, value)))
    e = _refused(sc, match, "tracks.parquet")
    assert "vehicle" in e.message and e.column == column


def test_convert_allow_implausible_is_recorded_and_load_accepts(fixtures, tmp_path):
    lines = (fixtures / "ngsim" / "i80_18col_40-46s.txt").read_text().splitlines()
    f = lines[2].split(",")
    f[9] = "-3.28"  # a negative width
    lines[2] = ",".join(f)
    src = tmp_path / "negw.txt"
    src.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match="vehicle width"):
        convert([src], tmp_path / "refused")
    assert not (tmp_path / "refused").exists()
    convert([src], tmp_path / "kept", allow_implausible=True)
    assert _manifest(tmp_path / "kept")["allow_implausible"] is True
    loaded = Scenario.load(tmp_path / "kept")
    assert sum("implausible row(s) kept" in n for n in loaded.tracks.meta.notes) == 1


def test_plausible_convert_records_no_allow_flag(made):
    assert "allow_implausible" not in _manifest(made)
