"""`sumo-pf run` (in-process): outputs, summary, and one-line errors with exit 2 and no
partial output."""
from __future__ import annotations

import json
import shutil

import pytest

from sumo_pf.cli import main

pytestmark = pytest.mark.usefixtures("sumo")


@pytest.fixture(scope="module")
def scenario(fixtures, tmp_path_factory):
    from sumo_pf.scenario.folder import convert

    out = tmp_path_factory.mktemp("cli") / "ngsim"
    convert([fixtures / "ngsim" / "i80_coifman-li_frames1000-1299.csv"], out)
    return out


def test_run_writes_every_output_and_a_summary(scenario, tmp_path, capsys):
    out = tmp_path / "runs" / "a"
    rc = main(["run", "--scenario", str(scenario), "--model", "const-speed", "--targets", "5",
               "--history", "3", "--horizon", "5", "--seed", "1", "--out", str(out)])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "RMSE pos" in cap.out and "collisions" in cap.out
    m = json.loads((out / "metrics.json").read_text())
    for key in ("model", "scenario", "seed", "dt", "t0", "horizon", "targets", "rmse_position_m",
                "rmse_speed_mps", "mean_error_position_m", "collisions", "collision_vehicle_steps",
                "offroad", "hard_brakes", "emergency_braking", "events_per_step"):
        assert key in m
    assert "runtime_s" not in m  # wall-clock times live apart: timings.json
    assert json.loads((out / "timings.json").read_text())["runtime_s"]["total"] > 0
    assert m["model"] == "const-speed" and len(m["targets"]) == 5
    assert len(m["rmse_position_m"]) == 50
    for f in ("trajectories.parquet", "fcd.xml", "run.log", "rmse.png", "events.png"):
        assert (out / f).stat().st_size > 0
    # an existing --out needs --force
    again = main(["run", "--scenario", str(scenario), "--model", "const-speed", "--targets", "5",
                  "--seed", "1", "--out", str(out)])
    assert again == 2 and "--force" in capsys.readouterr().err


def _corrupt(scenario, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(scenario, bad)
    (bad / "scenario.json").write_text('{"name": "x", ', encoding="utf-8")
    return bad


@pytest.mark.parametrize("case,args,message", [
    ("no-dir", ["--scenario", "{tmp}/nowhere", "--model", "const-speed"], "no such scenario"),
    ("t0", ["--model", "const-speed", "--t0", "500"], "outside the data"),
    ("targets", ["--model", "const-speed", "--targets", "5000"], "no t0 has 5000 vehicle(s)"),
    ("model", ["--model", "no-such-model"], "unknown model"),
    ("manifest", ["--scenario", "{bad}", "--model", "const-speed"], "corrupt manifest"),
    ("ids", ["--model", "const-speed", "--target-ids", "999999"], "999999"),
])
def test_bad_input_is_one_line_exit_2_and_no_output(scenario, tmp_path, capsys, case, args, message):
    bad = _corrupt(scenario, tmp_path) if case == "manifest" else None
    argv = [a.format(tmp=tmp_path, bad=bad) for a in args]
    if "--scenario" not in argv:
        argv = ["--scenario", str(scenario), *argv]
    parent = tmp_path / "runs"
    parent.mkdir()
    rc = main(["run", *argv, "--out", str(parent / "r")])
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    assert message in lines[0]
    assert list(parent.iterdir()) == []  # nothing half-written, no temp dir left behind
