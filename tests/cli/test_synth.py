"""`sumo-pf synth`: the same seed gives the same bytes, outputs are refused without
--force, bad option combinations are one line (exit 2), and what it writes is what
`sumo-pf convert` reads (NGSIM with quirks, highD), with truth.csv naming every vehicle."""
from __future__ import annotations

import hashlib
from pathlib import Path

import pandas as pd
import pytest

from sumo_pf.cli import main
from sumo_pf.scenario.folder import Scenario

pytestmark = pytest.mark.usefixtures("sumo")
SMALL = ["--lanes", "2", "--length", "200", "--duration", "20", "--flow", "1200"]


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _truth(path: Path) -> pd.DataFrame:
    return pd.read_csv(path, comment="#")


def test_same_seed_same_bytes_and_convert_reads_it(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        assert main(["synth", "--out", str(d / "rec.txt"), "--truth", str(d / "truth.csv"),
                     "--quirks", "--seed", "4", *SMALL]) == 0
    assert _sha(a / "rec.txt") == _sha(b / "rec.txt")
    assert _sha(a / "truth.csv") == _sha(b / "truth.csv")
    assert (a / "truth.csv").read_text().startswith("# sumo-pf synth:")
    assert main(["convert", str(a / "rec.txt"), "--out", str(tmp_path / "sc")]) == 0
    tracks = Scenario.load(tmp_path / "sc").tracks
    truth = _truth(a / "truth.csv")
    # every vehicle of the file is one truth row, under the id the reader gives it
    assert set(tracks.df["vehicle_id"].unique()) == set(truth["read_id"])
    assert tracks.road.n_lanes == 2
    assert (truth["tau"].between(0.8, 1.8)).all() and truth["vehicle_id"].is_unique


def test_other_seed_other_recording_and_force(tmp_path: Path, capsys) -> None:
    out, truth = tmp_path / "rec.txt", tmp_path / "truth.csv"
    assert main(["synth", "--out", str(out), "--truth", str(truth), "--seed", "1", *SMALL]) == 0
    first = _sha(out)
    assert main(["synth", "--out", str(out), "--truth", str(truth), "--seed", "2", *SMALL]) == 2
    assert "exists; pass --force" in capsys.readouterr().err
    assert _sha(out) == first
    assert main(["synth", "--out", str(out), "--truth", str(truth), "--seed", "2", "--force", *SMALL]) == 0
    assert _sha(out) != first


def test_highd_layout_round_trip(tmp_path: Path) -> None:
    out = tmp_path / "hd"
    assert main(["synth", "--format", "highd", "--out", str(out), "--truth", str(tmp_path / "t.csv"),
                 "--seed", "3", *SMALL]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["01_recordingMeta.csv", "01_tracks.csv",
                                                     "01_tracksMeta.csv"]
    assert main(["convert", str(out / "01_tracks.csv"), "--out", str(tmp_path / "sc")]) == 0
    tracks = Scenario.load(tmp_path / "sc").tracks
    assert tracks.dt == pytest.approx(0.04)
    assert set(tracks.df["vehicle_id"].unique()) == set(_truth(tmp_path / "t.csv")["read_id"])


@pytest.mark.parametrize("extra, message", [
    (["--format", "highd", "--quirks"], "--quirks applies to --format ngsim only"),
    (["--lanes", "12"], "at most 9"),
])
def test_bad_options_are_one_line(tmp_path: Path, capsys, extra, message) -> None:
    assert main(["synth", "--out", str(tmp_path / "x"), "--truth", str(tmp_path / "t.csv"), *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())
