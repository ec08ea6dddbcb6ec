"""Every time option is seconds from the scenario start, and the output says the recording
time beside it; a time outside the scenario is one line naming the option, exit 2."""
from __future__ import annotations

import pytest

from sumo_pf.cli import main

from tests.helpers import ROOT

SAMPLE = ROOT / "scenarios" / "i80-sample"  # frames 1000..1299 at 0.1 s: 0..29.9 s, recording 100..129.9 s


def test_estimate_prints_the_window_in_both_clocks(tmp_path, capsys):
    out = tmp_path / "d.csv"
    assert main(["estimate", "--scenario", str(SAMPLE), "--window", "1:3", "--vehicles", "61,81",
                 "--particles", "20", "--final-moves", "0", "--out", str(out)]) == 0
    assert "t = 1..3 s from the scenario start (recording time 101..103 s)" in capsys.readouterr().out


@pytest.mark.parametrize("argv, option", [
    (["estimate", "--window", "101:103"], "--window 101:103 starts outside the scenario"),
    (["replay", "--t0", "101"], "--t0 101 s is outside the scenario"),
    (["replay", "--t1", "30.5"], "--t1 30.5 s is outside the scenario"),
    (["replay", "--t0", "5", "--t1", "3"], "--t1 3 s is before --t0 5 s")])
def test_time_outside_the_scenario_is_refused_naming_the_option(tmp_path, capsys, argv, option):
    extra = ["--out", str(tmp_path / "d.csv")] if argv[0] == "estimate" else []
    assert main([argv[0], "--scenario", str(SAMPLE), *argv[1:], *extra]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and option in err
    if "before" not in option:
        assert "0..29.9 s from its start (recording time 100..129.9 s)" in err
    assert not (tmp_path / "d.csv").exists()
