"""predict runs SUMO in a child process: the same results bit for bit, a SUMO crash is a
one-line InputError that leaves no files behind, and SUMO's refusals carry no wrong hint."""
from __future__ import annotations

import tempfile
from dataclasses import replace
from pathlib import Path

import pandas as pd
import pytest

from sumo_pf.errors import InputError
from sumo_pf.evaluation.prediction import predict
from sumo_pf.scenario.folder import Scenario
from sumo_pf.sumo.isolation import SumoCrash

pytestmark = [pytest.mark.usefixtures("sumo"), pytest.mark.slow]  # whole replays in SUMO, one per case

SAMPLE = Path(__file__).resolve().parents[2] / "scenarios" / "i80-sample"
RUN = dict(targets=3, history=1.0, horizon=2.0, seed=1, progress=False)


@pytest.fixture(scope="module")
def sample() -> Scenario:
    return Scenario.load(SAMPLE)


def _ours() -> set[str]:
    return {p.name for p in Path(tempfile.gettempdir()).glob("sumo-pf-*")}


@pytest.mark.parametrize("others", ["replay", "idm"])
def test_isolated_run_equals_in_process_run(sample, others):
    a = predict(sample, "const-speed", others=others, isolate=True, **RUN)
    b = predict(sample, "const-speed", others=others, isolate=False, **RUN)
    pd.testing.assert_frame_equal(a.trajectories, b.trajectories, check_exact=True)
    drop = lambda m: {k: v for k, v in m.items() if k != "runtime_s"}  # noqa: E731
    assert drop(a.metrics) == drop(b.metrics)
    assert a.log == b.log and a.fcd == b.fcd


def test_sumo_crash_is_reported_and_contained(sample, tmp_path, monkeypatch):
    """The issue's reproducer (Local_X = 1e9 ft): every lateral position 3e8 m off the road
    makes libsumo segfault (SUMO 1.28, with the FCD output that ``out`` turns on)."""
    # a temp dir of this test's own: another sumo-pf process on the machine cannot add to it
    own_tmp = tmp_path / "tmp"
    own_tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(own_tmp))
    monkeypatch.setenv("TMPDIR", str(own_tmp))
    df = sample.tracks.df.copy()
    df["d"] = -3.048e8
    sc = replace(sample, tracks=replace(sample.tracks, df=df))
    before = _ours()
    out = tmp_path / "run"
    with pytest.raises(InputError) as info:
        predict(sc, "const-speed", out=out, **RUN)
    line = info.value.one_line()
    assert isinstance(info.value, SumoCrash) and "signal 11" in line, line
    assert "\n" not in line
    assert "far off the network" in line  # the checked cause
    assert "shorter --horizon" not in line
    assert not out.exists()
    assert not (_ours() - before)


def test_broken_network_has_sumo_text_and_no_wrong_hint(sample, tmp_path):
    text = sample.net_file.read_text()
    (tmp_path / "n.net.xml").write_text(text[: len(text) // 2])
    manifest = {**sample.manifest, "files": {**sample.manifest["files"], "net": "n.net.xml"}}
    sc = replace(sample, dir=tmp_path, manifest=manifest)
    assert sc.net_file == tmp_path / "n.net.xml"
    with pytest.raises(InputError) as info:
        predict(sc, "const-speed", **RUN)
    line = info.value.one_line()
    assert line.startswith(f"{tmp_path / 'n.net.xml'}: SUMO could not start: unexpected end")
    assert "left the network" not in line and "horizon" not in line


def test_a_probe_runs_in_this_process(sample):
    seen = []
    predict(sample, "const-speed", on_step=lambda ls, k: seen.append(k), **RUN)
    assert seen == list(range(int(round(RUN["horizon"] / sample.tracks.dt)) + 1))
