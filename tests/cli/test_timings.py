"""Identical runs give byte-identical results; wall-clock times live in timings.json
(issue 12, item 10); bench leaves no cache behind when it refuses its settings."""
from __future__ import annotations

import json

import pytest

from sumo_pf.cli import main

pytestmark = [pytest.mark.usefixtures("sumo"), pytest.mark.slow]  # two whole runs per test


def test_two_identical_runs_give_the_same_metrics_bytes(ngsim, tmp_path):
    sc = tmp_path / "sc"
    assert main(["convert", str(ngsim), "--out", str(sc)]) == 0
    for name in ("a", "b"):
        assert main(["run", "--scenario", str(sc), "--model", "const-speed", "--targets", "3",
                     "--history", "1", "--horizon", "2", "--seed", "4", "--out",
                     str(tmp_path / name)]) == 0
    a, b = tmp_path / "a", tmp_path / "b"
    assert (a / "metrics.json").read_bytes() == (b / "metrics.json").read_bytes()
    assert "runtime_s" in json.loads((a / "timings.json").read_text())


def test_two_identical_benches_give_the_same_report_bytes(ngsim, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv = ["bench", "--dataset", f"ngsim={ngsim}", "--scenarios", "1", "--targets", "2",
            "--history", "1", "--horizon", "1", "--models", "const-speed", "--others", "replay",
            "--no-progress"]
    files = ("REPORT.md", "results.csv", "summary.csv", "scenarios.csv")
    runs = []
    for _ in range(2):  # the same command twice (the command line is in the report)
        assert main(argv + ["--out", "r", "--force"]) == 0
        runs.append({f: (tmp_path / "r" / f).read_bytes() for f in files})
    for f in files:
        assert runs[0][f] == runs[1][f], f
    assert "convert" in json.loads((tmp_path / "r" / "timings.json").read_text())
    assert main(argv + ["--out", "r"]) == 2  # an existing report needs --force


def test_bench_refusing_its_settings_leaves_no_cache(ngsim, tmp_path, capsys):
    out = tmp_path / "b"
    rc = main(["bench", "--dataset", f"ngsim={ngsim}", "--history", "0.3", "--models",
               "const-speed", "--no-progress", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "--history" in err and len(err.strip().splitlines()) == 1, err
    assert list(tmp_path.iterdir()) == []
