"""``sumo-pf compare``: runs of the same targets on one figure and one table with the ratio
to constant speed; runs of different targets are refused; events.png says "no events"."""
from __future__ import annotations

import json

import pytest

from sumo_pf.cli import main
from sumo_pf.evaluation import plots

from tests.helpers import ROOT

SAMPLE = ROOT / "scenarios" / "i80-sample"
RUN = ["run", "--scenario", str(SAMPLE), "--targets", "3", "--history", "1", "--horizon", "1"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory, sumo):
    base = tmp_path_factory.mktemp("runs")
    for model, seed in (("const-speed", 1), ("const-accel", 1), ("const-speed", 2)):
        assert main([*RUN, "--model", model, "--seed", str(seed), "--no-fcd",
                     "--out", str(base / f"{model}-{seed}")]) == 0
    return base


def test_compare_writes_one_figure_and_the_ratio_to_const_speed(runs, tmp_path, capsys):
    capsys.readouterr()
    out = tmp_path / "cmp"
    assert main(["compare", str(runs / "const-accel-1"), str(runs / "const-speed-1"),
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "x constant speed" in text and "compare.png" in text
    rows = json.loads((out / "compare.json").read_text())
    m = {r["run"]: r for r in rows}
    cs = json.loads((runs / "const-speed-1" / "metrics.json").read_text())
    ca = json.loads((runs / "const-accel-1" / "metrics.json").read_text())
    assert m["const-speed"]["ratio_to_const_speed"] == 1.0
    assert m["const-accel"]["ratio_to_const_speed"] == pytest.approx(
        ca["rmse_position_m"][-1] / cs["rmse_position_m"][-1])
    assert (out / "compare.png").stat().st_size > 1000
    assert "| const-accel |" in (out / "compare.md").read_text()
    assert main(["compare", str(runs / "const-accel-1"), str(runs / "const-speed-1"),
                 "--out", str(out)]) == 2  # no --force: refused


def test_runs_of_other_targets_are_refused(runs, tmp_path, capsys):
    capsys.readouterr()
    assert main(["compare", str(runs / "const-speed-1"), str(runs / "const-speed-2"),
                 "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert "differ in" in err and "--seed" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "c").exists()
    (tmp_path / "empty").mkdir()
    assert main(["compare", str(tmp_path / "empty"), "--out", str(tmp_path / "c")]) == 2
    assert "not a sumo-pf run folder" in capsys.readouterr().err


def _text(fig_path, monkeypatch, m) -> tuple[list[str], int]:
    """The texts and legend labels a figure draws (by capturing the Figure before saving)."""
    seen = []
    monkeypatch.setattr(plots.Figure, "savefig", lambda self, *a, **k: seen.append(self))
    plots.cumulative_events(m, fig_path)
    fig = seen[0]
    ax = fig.axes[0]
    legend = ax.get_legend()
    return ([t.get_text() for t in ax.texts] + [ax.get_title()]
            + ([t.get_text() for t in legend.get_texts()] if legend else [])), len(ax.lines)


def test_events_figure_draws_what_happened_or_says_no_events(tmp_path, monkeypatch):
    zero = [0] * 10
    m = {"model": "x", "dt": 0.1, "time_s": [0.1 * (k + 1) for k in range(10)],
         "rmse_position_m": zero, "events_per_step": {k: zero for k in
                                                       ("collisions", "offroad", "hard_brakes", "emergency_braking")}}
    texts, lines = _text(tmp_path / "e.png", monkeypatch, m)
    assert lines == 0 and any("no events in the 1 s horizon" in t for t in texts)
    m["events_per_step"]["hard_brakes"] = [0] * 5 + [1] * 3 + [2] * 2
    texts, lines = _text(tmp_path / "e.png", monkeypatch, m)
    assert lines == 1 and "hard braking (vehicle-steps): 2" in texts
    assert any("none: collisions, off-road, SUMO emergency braking" in t for t in texts)


def test_compile_note_only_when_the_kernels_are_not_cached(tmp_path, monkeypatch, capsys):
    import os

    from sumo_pf.cli import run

    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    for src in {*run.KERNELS["default"], *run.KERNELS["paper"]}:
        (tmp_path / f"{src}.py").write_text("")
    assert not run.kernels_compiled("default", tmp_path)  # a fresh install: no cache
    (tmp_path / "__pycache__").mkdir()
    for src in run.KERNELS["default"]:
        (tmp_path / "__pycache__" / f"{src}.f-1.py311.nbi").write_text("")
    assert run.kernels_compiled("default", tmp_path)
    os.utime(tmp_path / "ekf.py", (2e9, 2e9))  # a source newer than its cache: recompiled
    assert not run.kernels_compiled("default", tmp_path)
    assert not run.kernels_compiled("paper", tmp_path)  # the paper kernels were never compiled
    run.compile_note(None, "run")  # no filter: no note
    assert capsys.readouterr().err == ""
