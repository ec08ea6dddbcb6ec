"""``sumo-pf convert`` / ``replay`` from the command line: summary, --force, bad input."""
from __future__ import annotations

import pytest

from sumo_pf.cli import main

NGSIM = "ngsim/i80_18col_40-46s.txt"



def test_convert_prints_a_summary_and_replay_reports_the_error(ngsim, tmp_path, capsys):
    out = tmp_path / "sc"
    assert main(["convert", str(ngsim), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "vehicles" in text and "frames" in text and "lanes" in text
    assert "note: dropped 1 vehicle(s)" in text  # what the reader dropped, and why
    assert main(["replay", "--scenario", str(out), "--out", str(tmp_path / "r.csv")]) == 0
    text = capsys.readouterr().out
    assert "max position error 0 m" in text
    assert (tmp_path / "r.csv").read_text().count("\n") > 100


def test_existing_out_needs_force(ngsim, tmp_path, capsys):
    out = tmp_path / "sc"
    assert main(["convert", str(ngsim), "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["convert", str(ngsim), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--force" in err and len(err.strip().splitlines()) == 1
    assert main(["convert", str(ngsim), "--out", str(out), "--force", "--name", "again"]) == 0
    assert "again" in capsys.readouterr().out


def test_default_out_is_scenarios_name(ngsim, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["convert", str(ngsim), "--name", "demo"]) == 0
    assert (tmp_path / "scenarios" / "demo" / "scenario.json").exists()


def _bad_inputs(tmp_path, fixtures):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    unknown = tmp_path / "notes.txt"
    unknown.write_text("this is not a trajectory file\njust words\n")
    wrong = tmp_path / "wrong_columns.csv"
    wrong.write_text("Vehicle_ID,Frame_ID,Speed\n1,1,3.0\n1,2,3.1\n")
    return {"missing": ([str(tmp_path / "nope.txt")], str(tmp_path / "nope.txt")),
            "empty": ([str(empty)], str(empty)),
            "unknown": ([str(unknown)], str(unknown)),
            "wrong-columns": ([str(wrong), "--format", "ngsim-csv"], str(wrong)),
            "unknown-format-name": ([str(fixtures / NGSIM), "--format", "nonsense"], "nonsense")}


@pytest.mark.parametrize("case", ["missing", "empty", "unknown", "wrong-columns", "unknown-format-name"])
def test_bad_input_is_one_line_exit_2_no_partial_dir(tmp_path, fixtures, capsys, case):
    args, named = _bad_inputs(tmp_path, fixtures)[case]
    work = tmp_path / "work"
    work.mkdir()
    before = sorted(p.name for p in tmp_path.iterdir())
    code = main(["convert", *args, "--out", str(work / "sc")])
    cap = capsys.readouterr()
    assert code == 2
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1, cap.err
    assert named in lines[0]
    assert "Traceback" not in cap.err
    assert list(work.iterdir()) == []  # no partial scenario, no temporary folder
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_replay_of_a_non_scenario_is_one_line(tmp_path, capsys):
    assert main(["replay", "--scenario", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "scenario.json" in err and len(err.strip().splitlines()) == 1
