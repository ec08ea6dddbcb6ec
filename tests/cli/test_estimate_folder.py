"""`sumo-pf estimate` over a folder of scenario folders: each scenario one unit, locally or
as a Dask task, with the same bytes as estimating each scenario on its own."""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from sumo_pf.cli import main

from tests.helpers import ROOT

SAMPLE = ROOT / "scenarios" / "i80-sample"
#: small and fast: two seconds of every driver of each scenario, few particles
ARGS = ["--window", "0:2", "--particles", "64", "--seed", "3"]


@pytest.fixture(scope="module")
def folder(tmp_path_factory, ngsim) -> Path:
    """Two different scenarios: the bundled sample and the committed NGSIM cut."""
    root = tmp_path_factory.mktemp("folder") / "scenarios"
    root.mkdir()
    shutil.copytree(SAMPLE, root / "a-sample")
    assert main(["convert", str(ngsim), "--out", str(root / "b-cut")]) == 0
    (root / "not-a-scenario").mkdir()  # subfolders without scenario.json are not units
    return root


@pytest.fixture(scope="module")
def one_by_one(folder, tmp_path_factory) -> dict[str, bytes]:
    """Each scenario estimated on its own, as before folder runs existed."""
    out = tmp_path_factory.mktemp("single")
    tables = {}
    for name in ("a-sample", "b-cut"):
        assert main(["estimate", "--scenario", str(folder / name), *ARGS,
                     "--out", str(out / f"{name}.csv")]) == 0
        tables[name] = (out / f"{name}.csv").read_bytes()
    return tables


def _tables(out: Path) -> dict[str, bytes]:
    return {p.stem: p.read_bytes() for p in sorted(out.iterdir())}


def test_folder_run_equals_each_scenario_on_its_own(folder, one_by_one, tmp_path, capsys):
    out = tmp_path / "drivers"
    assert main(["estimate", "--scenario", str(folder), *ARGS, "--workers", "2",
                 "--out", str(out)]) == 0
    assert _tables(out) == one_by_one
    text = capsys.readouterr().out
    assert "a-sample: estimated" in text and "2 scenario(s) on this machine" in text


def test_dask_run_equals_the_local_run(folder, one_by_one, tmp_path, capsys):
    """A real Dask scheduler and worker (in this process: its address is inproc://); the
    CLI connects to it by address, as to a remote cluster."""
    distributed = pytest.importorskip("distributed", reason="the 'dask' extra is not installed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        out = tmp_path / "dask"
        assert main(["estimate", "--scenario", str(folder), *ARGS, "--dask",
                     cluster.scheduler_address, "--out", str(out)]) == 0
    assert _tables(out) == one_by_one
    assert f"on Dask at {cluster.scheduler_address}" in capsys.readouterr().out


@pytest.mark.parametrize("extra, says", [
    (["--vehicles", "1"], "--vehicles applies to one scenario"),
    (["--history-out", "h.csv"], "--history-out applies to one scenario"),
])
def test_folder_refuses_per_scenario_options(folder, tmp_path, capsys, extra, says):
    extra = [str(tmp_path / e) if e.endswith(".csv") else e for e in extra]
    rc = main(["estimate", "--scenario", str(folder), *extra, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and says in err
    assert not (tmp_path / "o").exists()


def test_dask_on_one_scenario_is_refused(tmp_path, capsys):
    rc = main(["estimate", "--scenario", str(SAMPLE), "--dask", "tcp://127.0.0.1:1",
               "--out", str(tmp_path / "d.csv")])
    err = capsys.readouterr().err
    assert rc == 2 and "--dask runs a folder of scenarios" in err
    assert not (tmp_path / "d.csv").exists()

