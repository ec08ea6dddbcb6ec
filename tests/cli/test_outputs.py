"""Every command: outputs never touch inputs, existing outputs need --force, multi-file
outputs appear together or not at all, a plug-in's failure is one line (issue 12)."""
from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import pytest

from sumo_pf.cli import main


def _digest(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def scenario(ngsim, tmp_path_factory):
    root = tmp_path_factory.mktemp("out")
    (root / "in.csv").write_bytes(ngsim.read_bytes())
    assert main(["convert", str(root / "in.csv"), "--out", str(root / "S")]) == 0
    return root / "S"


def _one_line_error(capsys, code: int, expect: str) -> None:
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and expect in err, err
    assert "internal error" not in err and "Traceback" not in err


@pytest.mark.parametrize("argv, expect", [
    (["estimate", "--scenario", "{S}", "--out", "{S}/scenario.json"], "is inside"),
    (["estimate", "--scenario", "{S}", "--out", "{R}/d.csv", "--history-out", "{S}/h.csv"], "is inside"),
    (["run", "--scenario", "{S}", "--out", "{S}", "--force"], "is the input"),
    (["run", "--scenario", "{S}", "--out", "{R}", "--force"], "contains"),
    (["replay", "--scenario", "{S}", "--out", "{S}/tracks.parquet", "--force"], "is inside"),
    (["convert", "{R}/in.csv", "--out", "{R}", "--force"], "contains"),
    (["convert", "{R}/in.csv", "--out", "{R}/in.csv", "--force"], "is the input"),
    (["export-vtypes", "{R}/in.csv", "--out", "{R}/in.csv", "--force"], "is the input"),
    (["fit", "--pairs", "{R}/in.csv", "--out", "{R}", "--force"], "contains"),
    (["estimate", "--scenario", "{S}", "--out", "{R}/d.csv", "--particles-out", "{R}/d.csv"],
     "its own path"),
])
def test_an_output_over_an_input_is_refused_and_the_input_survives(scenario, capsys, argv, expect):
    root = scenario.parent
    before = _digest(root)
    argv = [a.format(S=scenario, R=root) for a in argv]
    _one_line_error(capsys, main(argv), expect)
    assert _digest(root) == before


def test_estimate_needs_force_and_writes_all_outputs_or_none(scenario, tmp_path, capsys):
    out, hist, parts = tmp_path / "d.csv", tmp_path / "h.csv", tmp_path / "p.parquet"
    base = ["estimate", "--scenario", str(scenario), "--window", "0:2", "--particles", "50",
            "--final-moves", "0", "--out", str(out)]
    out.write_text("mine")
    _one_line_error(capsys, main(base), "--force")
    assert out.read_text() == "mine"
    (tmp_path / "f").write_text("a file")
    bad = base + ["--force", "--history-out", str(hist), "--particles-out", str(tmp_path / "f" / "p")]
    _one_line_error(capsys, main(bad), "is a file, not a folder")
    assert out.read_text() == "mine" and not hist.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.csv", "f"]
    assert main(base + ["--force", "--history-out", str(hist), "--particles-out", str(parts)]) == 0
    assert out.read_text().startswith("vehicle_id") and hist.exists() and parts.exists()


def test_fit_needs_force_and_commits_population_and_table_together(shared_data, tmp_path, capsys):
    pairs = sorted((shared_data / "cf_pairs" / "i80_teryzh" / "train").glob("*.csv"))[:2]
    out, per = tmp_path / "pop.json", tmp_path / "per.csv"
    base = ["fit", "--pairs", *map(str, pairs), "--starts", "1", "--out", str(out)]
    per.write_text("mine")
    _one_line_error(capsys, main(base + ["--per-driver", str(per)]), "--force")
    assert not out.exists() and per.read_text() == "mine"
    assert main(base + ["--per-driver", str(per), "--force"]) == 0
    assert out.exists() and per.read_text() != "mine"
    _one_line_error(capsys, main(base), "--force")


def test_export_vtypes_refuses_to_overwrite_without_force(tmp_path, capsys):
    drivers = tmp_path / "d.csv"
    drivers.write_text("vehicle_id,estimable,v_des_mean,tau_mean\n1,True,30,1.2\n")
    out = tmp_path / "v.add.xml"
    out.write_text("mine")
    _one_line_error(capsys, main(["export-vtypes", str(drivers), "--out", str(out)]), "--force")
    assert out.read_text() == "mine"


PLUGIN = '''
import sys
class InCtor:
    def __init__(self, **kw): raise ValueError("bad option")
    def prepare(self, *a): pass
    def accelerations(self, inp): pass
class InPrepare(InCtor):
    def __init__(self, **kw): pass
    def prepare(self, *a): raise RuntimeError("cannot prepare")
class Exits(InPrepare):
    def prepare(self, *a): sys.exit(7)
class NanAccel:
    def __init__(self, **kw): pass
    def prepare(self, history, ids, rng): self.n = len(ids)
    def accelerations(self, inp): return [float("nan")] * self.n
'''


@pytest.mark.parametrize("cls, expect", [("InCtor", "ValueError: bad option"),
                                         ("InPrepare", "RuntimeError: cannot prepare in prepare()"),
                                         ("Exits", "called exit(7) in prepare()"),
                                         ("NanAccel", "'myplug:NanAccel' returned a non-finite acceleration at step 0")])
def test_a_plugin_failure_is_one_line_exit_2(scenario, tmp_path, monkeypatch, capsys, cls, expect):
    (tmp_path / "myplug.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    sys.modules.pop("myplug", None)
    rc = main(["run", "--scenario", str(scenario), "--model", f"myplug:{cls}", "--targets", "2",
               "--history", "1", "--horizon", "1", "--out", str(tmp_path / "r")])
    _one_line_error(capsys, rc, expect)
    assert not (tmp_path / "r").exists()
