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


def test_compile_note_iff_numba_compiles(capfd):
    """The note fires on a real compile (a cache miss), once however many kernels and
    forked workers compile, and not for a run whose kernels are loaded (a warm user of
    any configuration, e.g. --noise ar1 whose kernels the default mode never calls)."""
    import numba
    import numpy as np

    from sumo_pf.cli import run
    from sumo_pf.estimation.config import default_config
    from sumo_pf.estimation.pf.estimate import estimate_observations
    from sumo_pf.estimation.pf.observations import from_arrays
    from sumo_pf.workers import map_processes

    t = np.arange(30) * 0.1
    obs = from_arrays(10.0 * t, np.full(30, 10.0), 0.1, lead_s=30.0 + 12.0 * t,
                      lead_v=np.full(30, 12.0), lead_length=4.5)
    cfg = default_config("default", n_particles=16, noise="ar1")
    estimate_observations(obs, config=cfg, seed=0)  # warm: compiled or loaded from the cache
    capfd.readouterr()
    with run.compile_note("default", "estimate"):
        estimate_observations(obs, config=cfg, seed=1)
    assert capfd.readouterr().err == ""  # nothing compiled: no note

    with run.compile_note("default", "estimate"):  # kernels never compiled before
        map_processes(_call_fresh, [0, 0], 2, method="fork")  # both workers compile
        _FRESH[1](1.0)
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "numba is compiling" in err[0] and "once" in err[0], err
    assert f"about {run.COMPILE_SECONDS['default']} s" in err[0]
    with run.compile_note(None, "run"):  # no filter: no listener
        numba.njit(lambda x: x * 3)(1.0)
    assert capfd.readouterr().err == ""


def _fresh(k: int):
    import numba

    return numba.njit(lambda x: x + k)


_FRESH = [_fresh(0), _fresh(1)]


def _call_fresh(i: int) -> float:
    return _FRESH[i](1.0)
