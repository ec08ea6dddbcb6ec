"""``run --noise`` / ``--lateral``: they reach the model (metrics.json says what drove the
targets) and are refused, in one line, for a model that would ignore them."""
from __future__ import annotations

import json

import pytest

from sumo_pf.cli import main
from tests.helpers import ROOT

pytestmark = pytest.mark.usefixtures("sumo")

SAMPLE = ROOT / "scenarios" / "i80-sample"
QUICK = ["run", "--scenario", str(SAMPLE), "--targets", "2", "--history", "1", "--horizon", "1",
         "--no-fcd", "--seed", "1"]


def test_lateral_none_keeps_the_offset_and_const_moves(tmp_path):
    assert main(QUICK + ["--model", "const-speed", "--lateral", "none", "--out",
                         str(tmp_path / "none")]) == 0
    assert main(QUICK + ["--model", "const-speed", "--out", str(tmp_path / "const")]) == 0
    none = json.loads((tmp_path / "none" / "metrics.json").read_text())
    const = json.loads((tmp_path / "const" / "metrics.json").read_text())
    assert none["lateral_model"] is None          # no lateral commands: t0 offset kept
    assert const["lateral_model"] is not None     # the default const model drove sideways


def test_noise_reaches_the_filter(tmp_path):
    assert main(QUICK + ["--model", "idm-pf", "--noise", "iid", "--particles", "30", "--out",
                         str(tmp_path / "iid")]) == 0
    info = json.loads((tmp_path / "iid" / "metrics.json").read_text())["model_info"]
    assert "memory" not in info                   # iid: no driver memory carried


@pytest.mark.parametrize("extra, option", [
    (["--model", "const-speed", "--noise", "iid"], "--noise"),
    (["--model", "idm-pf-paper", "--noise", "ar1"], "--noise"),
    (["--model", "blackbox", "--lateral", "none"], "--lateral"),
    (["--model", "idm-default", "--view-end", "free"], "--view-end"),
])
def test_an_option_the_model_ignores_is_refused(tmp_path, capsys, extra, option):
    out = tmp_path / "r"
    assert main(QUICK + extra + ["--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and option in err[0]
    assert not out.exists()
