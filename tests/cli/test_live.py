"""`sumo-pf live` on a tiny netgenerate study: libsumo in a child, TraCI attached with
--port, the TraCI hook in a user's loop, and SUMO dying mid-run."""
from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from lxml import etree

from sumo_pf.cli import main

pytestmark = pytest.mark.usefixtures("sumo")
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    from sumo_pf.sumo.live import write_demo_study

    return write_demo_study(tmp_path_factory.mktemp("live") / "study", vehicles=8, length=600.0,
                            depart_until=10.0)


def _port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _sumo(study, port: int, end: float | None = None) -> subprocess.Popen:
    from sumo_pf.sumo.network import sumo_binary

    cmd = [sumo_binary("sumo"), "-c", str(study), "--remote-port", str(port), "--no-step-log", "true"]
    if end is not None:
        cmd += ["--end", repr(end)]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def test_live_writes_drivers_and_types_while_sumo_runs(study, tmp_path, capsys):
    out = tmp_path / "live"
    rc = main(["live", "-c", str(study), "--out", str(out), "--particles", "40", "--every", "5",
               "--end", "30"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    st = json.loads((out / "live.json").read_text())
    assert st["final"] and st["ended"] == "done" and st["steps"] == 300 and st["sumo_time"] == 30.0
    df = pd.read_csv(out / "drivers.csv")
    assert len(df) == st["vehicles_seen"] == 8
    assert set(df["vehicle_id"]) == {f"c.{i}" for i in range(6)} | {"t.0", "t.1"}
    assert df["estimable"].any() and (df.loc[df.estimable, "v_des_mean"] > 10).all()
    trucks = df[df.vehicle_id.str.startswith("t.")]
    assert (trucks["length"] == 12.0).all()
    root = etree.parse(str(out / "drivers.add.xml")).getroot()
    assert len(root.findall("vType")) == int(df["estimable"].sum())
    # same run, trucks only: each watched driver's row is the same (one stream per vehicle)
    rc = main(["live", "-c", str(study), "--out", str(tmp_path / "t"), "--particles", "40",
               "--end", "30", "--vtype", "truck"])
    assert rc == 0
    only = pd.read_csv(tmp_path / "t" / "drivers.csv")
    pd.testing.assert_frame_equal(only.reset_index(drop=True), trucks.reset_index(drop=True))


@pytest.mark.slow  # two SUMO processes and three runs (~5 s)
def test_traci_port_and_the_hook_give_the_libsumo_result(study, tmp_path):
    import traci

    from sumo_pf.estimation.config import default_config
    from sumo_pf.evaluation.live import LiveEstimator

    assert main(["live", "-c", str(study), "--out", str(tmp_path / "a"), "--particles", "30",
                 "--end", "20"]) == 0
    ref = pd.read_csv(tmp_path / "a" / "drivers.csv")
    port = _port()
    proc = _sumo(study, port)
    try:
        assert main(["live", "--port", str(port), "--out", str(tmp_path / "b"), "--particles", "30",
                     "--end", "20"]) == 0
    finally:
        proc.wait(timeout=60)
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "b" / "drivers.csv"), ref)
    # the hook in a user's own loop
    port = _port()
    proc = _sumo(study, port)
    traci.init(port=port, numRetries=20)
    try:
        live = LiveEstimator(traci, default_config(n_particles=30))
        while traci.simulation.getTime() < 20.0 - 1e-9:
            traci.simulationStep()
            live.step()
        live.write(tmp_path / "c", final=True)
    finally:
        traci.close()
        proc.wait(timeout=60)
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "c" / "drivers.csv"), ref)


@pytest.mark.slow  # a fresh interpreter and a SUMO process (~5 s)
def test_sumo_dying_mid_run_writes_what_it_has_and_one_line(tmp_path):
    from sumo_pf.sumo.live import write_demo_study

    long = write_demo_study(tmp_path / "long", vehicles=60, length=600.0, depart_until=600.0)
    port = _port()
    proc = _sumo(long, port)
    out = tmp_path / "live"
    cli = subprocess.Popen([sys.executable, "-m", "sumo_pf.cli", "live", "--port", str(port), "--out",
                            str(out), "--particles", "20", "--every", "1"], cwd=ROOT,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for _ in range(600):  # the first snapshot, then kill SUMO
            if (out / "live.json").exists():
                break
            time.sleep(0.05)
        proc.kill()
        _, err = cli.communicate(timeout=120)
    finally:
        proc.kill()
        cli.kill()
    lines = [x for x in err.splitlines() if x.strip()]
    assert cli.returncode == 2 and len(lines) == 1, err
    assert "SUMO disconnected" in lines[0] and "wrote what was estimated" in lines[0]
    st = json.loads((out / "live.json").read_text())
    assert st["final"] and "disconnected" in st["ended"]
    assert len(pd.read_csv(out / "drivers.csv")) >= 1


def test_bad_invocations_are_one_line_errors(study, tmp_path, capsys):
    assert main(["live", "--out", str(tmp_path / "x")]) == 2
    assert "either -c" in capsys.readouterr().err
    (tmp_path / "exists").mkdir()
    assert main(["live", "-c", str(study), "--out", str(tmp_path / "exists")]) == 2
    assert "--force" in capsys.readouterr().err
    bad = tmp_path / "bad.sumocfg"
    bad.write_text("<configuration><input><net-file value='nope.net.xml'/></input></configuration>")
    assert main(["live", "-c", str(bad), "--out", str(tmp_path / "y")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "SUMO could not start" in err[0], err


def test_sumo_crashing_in_the_child_writes_what_it_has(tmp_path, monkeypatch):
    import os
    import pickle
    import signal

    import sumo_pf.sumo.live as sumo_live
    from sumo_pf.errors import InputError
    from sumo_pf.estimation.config import default_config
    from sumo_pf.evaluation.live import run_live

    def crashing(send, *args):  # SUMO's side: 30 steps of two vehicles, then a hard crash
        send.send_bytes(pickle.dumps({"dt": 0.1}))
        for k in range(1, 31):
            t = 0.1 * k
            send.send_bytes(pickle.dumps(sumo_live.Frame(
                t, ["a", "b"], [10.0 * t, 40.0 + 10.0 * t], [10.0, 10.0], [40.0 + 10.0 * t, float("nan")],
                [10.0, float("nan")], [4.5, float("nan")], [4.5, 4.5])))
        os.kill(os.getpid(), signal.SIGKILL)

    monkeypatch.setattr(sumo_live, "stream_frames", crashing)
    out = tmp_path / "live"
    out.mkdir()
    with pytest.raises(InputError, match=r"SUMO crashed .* after 30 steps; wrote what was estimated"):
        run_live("unused.sumocfg", out, config=default_config(n_particles=20), every=1.0)
    st = json.loads((out / "live.json").read_text())
    assert st["final"] and st["steps"] == 30 and "crashed" in st["ended"]
    assert list(pd.read_csv(out / "drivers.csv")["vehicle_id"]) == ["a", "b"]
