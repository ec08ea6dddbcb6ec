"""Reader options as a user types them: ``--location`` that the file does not hold is
refused (it used to be ignored, or to lay US-101's lanes over I-80 data), and the messages
name the option (``--direction``, not ``direction=``)."""
from __future__ import annotations

import pytest

from sumo_pf.cli import main
from sumo_pf.data.readers import read

from tests.helpers import ROOT

NGSIM = ROOT / "tests" / "fixtures" / "ngsim"


@pytest.mark.parametrize("name, message", [
    ("i80_18col_40-46s.txt", "--location us-101 contradicts the file: its coordinates place it on i-80"),
    ("i80_coifman-li_frames1000-1299.csv", "--location us-101 does not match the file: it holds i-80"),
    ("peachtree_dot-export_first200rows.csv", "--location 'us-101' is not in the file; it holds: peachtree")])
def test_a_location_the_file_does_not_hold_is_refused(tmp_path, capsys, name, message):
    assert main(["convert", str(NGSIM / name), "--location", "us-101", "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "s").exists()


def test_the_files_own_location_is_accepted_in_any_spelling():
    for spelling in ("i-80", "I80", "80"):
        assert read(NGSIM / "i80_18col_40-46s.txt", location=spelling).meta.location == "i-80"
        assert read(NGSIM / "i80_coifman-li_frames1000-1299.csv", location=spelling).meta.location == "i-80"


def test_direction_message_names_the_option():
    with pytest.raises(Exception, match=r"choose one with --direction"):
        read(NGSIM / "peachtree_dot-export_first200rows.csv")
