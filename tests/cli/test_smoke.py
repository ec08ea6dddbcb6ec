"""The installed command as a user runs it: one subprocess per sub-command (exit code and
one line of output); everything else about the CLI is tested in-process through
``sumo_pf.cli.main``. Also: ``--help`` loads nothing heavy and shows every default."""
from __future__ import annotations

import argparse
import subprocess

import pytest

from sumo_pf.cli import main
from sumo_pf.cli.app import build_parser
from tests.helpers import FIXTURES, ROOT

pytestmark = pytest.mark.usefixtures("sumo")

SAMPLE = ROOT / "scenarios" / "i80-sample"
#: the command as a user runs it, for run_process
CLI = ("-m", "sumo_pf.cli")
CSV = FIXTURES / "ngsim" / "i80_coifman-li_frames1000-1299.csv"


def _ok(res: subprocess.CompletedProcess, expect: str) -> None:
    assert res.returncode == 0, res.stderr
    assert any(expect in line for line in res.stdout.splitlines()), res.stdout


def test_convert(ngsim, tmp_path, run_process):
    _ok(run_process(*CLI, "convert", str(ngsim), "--out", str(tmp_path / "sc")), "vehicles")


def test_replay(run_process):
    _ok(run_process(*CLI, "replay", "--scenario", str(SAMPLE)), "replayed")


def test_estimate(tmp_path, run_process):
    _ok(run_process(*CLI, "estimate", "--scenario", str(SAMPLE), "--window", "0:1", "--particles", "50",
                 "--out", str(tmp_path / "d.csv")), "estimated")


def test_fit(shared_data, tmp_path, run_process):
    from sumo_pf.data.pairs import pair_files

    pair = pair_files(shared_data / "cf_pairs" / "i80_teryzh")[0]
    _ok(run_process(*CLI, "fit", "--pairs", str(pair), "--starts", "1", "--out", str(tmp_path / "p.json")),
        "population of 1 drivers")


def test_export_vtypes(tmp_path, run_process):
    drivers = tmp_path / "d.csv"
    assert main(["estimate", "--scenario", str(SAMPLE), "--window", "0:1", "--particles", "50",
                 "--out", str(drivers)]) == 0
    _ok(run_process(*CLI, "export-vtypes", str(drivers), "--out", str(tmp_path / "d.add.xml"),
                    "--scenario", str(SAMPLE), "--speed-limit", "29.06"),
        "driver type(s)")


def test_run(tmp_path, run_process):
    _ok(run_process(*CLI, "run", "--model", "const-speed", "--targets", "2", "--history", "1",
                 "--horizon", "1", "--no-fcd", "--out", str(tmp_path / "r")), "RMSE pos")


def test_bench(tmp_path, run_process):
    _ok(run_process(*CLI, "bench", "--dataset", f"i80={CSV}", "--scenarios", "1", "--targets", "2",
                 "--models", "const-speed", "--others", "replay", "--no-progress",
                 "--out", str(tmp_path / "b")), "report:")


def test_help_loads_nothing_heavy(run_process):
    """``sumo-pf --help`` builds every sub-command's parser without numpy, pandas, numba,
    scipy or matplotlib (it took 1.2 s and ~250 MB when each command imported them)."""
    code = ("import sys; from sumo_pf.cli.app import build_parser; build_parser(); "
            "print(sorted(m for m in ('numpy', 'pandas', 'numba', 'scipy', 'matplotlib', "
            "'libsumo') if m in sys.modules))")
    res = run_process("-c", code, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]"


def test_help_lists_every_model():
    """``run --help`` and ``bench --models`` name the models without importing the
    controllers; the list must be the controllers' own."""
    from sumo_pf.evaluation.controllers import MODELS as CONTROLLERS
    from sumo_pf.evaluation.results import MODELS

    assert set(CONTROLLERS) == set(MODELS) | {"replay"}


def _options() -> list[tuple[str, argparse.Action]]:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return [(f"{name} {action.option_strings[-1]}", action)
            for name, parser in sub.choices.items() for action in parser._actions
            if action.option_strings and not isinstance(action, argparse._HelpAction)]


@pytest.mark.parametrize("name,action", _options(), ids=lambda x: x if isinstance(x, str) else None)
def test_every_option_shows_its_default(name, action):
    if action.required:
        return  # nothing to default to
    assert action.help and "default" in action.help, f"{name}: {action.help!r}"


def test_python_api_names_resolve():
    import sumo_pf
    from sumo_pf.data.readers import read
    from sumo_pf.data.tracks import Tracks
    from sumo_pf.errors import InputError
    from sumo_pf.estimation.config import FilterConfig, default_config
    from sumo_pf.estimation.pf.estimate import estimate
    from sumo_pf.models.idm import PRESETS, IDMParams
    from sumo_pf.scenario.folder import Scenario

    assert (sumo_pf.read, sumo_pf.Tracks, sumo_pf.Scenario, sumo_pf.estimate) == (read, Tracks, Scenario, estimate)
    assert (sumo_pf.default_config, sumo_pf.FilterConfig) == (default_config, FilterConfig)
    assert (sumo_pf.InputError, sumo_pf.IDMParams, sumo_pf.PRESETS) == (InputError, IDMParams, PRESETS)
    assert "predict" in sumo_pf.__all__ and "predict" in dir(sumo_pf)
    with pytest.raises(AttributeError):
        sumo_pf.no_such_name  # noqa: B018
