"""Interruptions leave nothing behind (issue 12, item 6): SIGTERM cleans up on the way out,
what SIGKILL leaves is removed by the next start, Ctrl-C is one line, bench's workers die
with it. These start fresh interpreters, so they carry the ``slow`` marker."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from sumo_pf.cli import app, main

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow

#: a convert whose writing stops half-way with a signal to itself (no timing luck needed)
HALF_WAY = textwrap.dedent("""
    import os, signal, sys, tempfile, time
    import sumo_pf.scenario.folder as folder
    from sumo_pf.atomic import atomic_dir

    def convert(inputs, out, **kw):
        with atomic_dir(out, force=kw.get("force", False)) as tmp:
            (tmp / "half.bin").write_bytes(b"x" * 1000)
            tempfile.mkdtemp(prefix="sumo-pf-run-")
            os.kill(os.getpid(), getattr(signal, sys.argv[1]))
            time.sleep(30)

    folder.convert = convert
    from sumo_pf.cli import main
    sys.exit(main(["convert", sys.argv[2], "--out", sys.argv[3]]))
""")


def _run(tmp_path: Path, sig: str, out: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "TMPDIR": str(tmp_path / "tmp"), "PYTHONPATH": str(ROOT)}
    (tmp_path / "tmp").mkdir(exist_ok=True)
    src = tmp_path / "in.csv"
    src.write_text("x")
    return subprocess.run([sys.executable, "-c", HALF_WAY, sig, str(src), str(out)], env=env,
                          capture_output=True, text=True, timeout=300)


def test_sigterm_removes_the_temporaries_and_says_so(tmp_path):
    out = tmp_path / "o" / "sc"
    res = _run(tmp_path, "SIGTERM", out)
    assert res.returncode == 143, res.stderr
    assert res.stderr.strip() == "sumo-pf convert: terminated"
    assert list(out.parent.iterdir()) == [] and list((tmp_path / "tmp").iterdir()) == []


def test_what_sigkill_leaves_is_removed_by_the_next_start(tmp_path, ngsim, monkeypatch):
    out = tmp_path / "o" / "sc"
    res = _run(tmp_path, "SIGKILL", out)
    assert res.returncode == -signal.SIGKILL
    assert len(list(out.parent.iterdir())) == 1 and len(list((tmp_path / "tmp").iterdir())) == 1
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    assert main(["convert", str(ngsim), "--out", str(out)]) == 0
    assert [p.name for p in out.parent.iterdir()] == ["sc"]
    assert list((tmp_path / "tmp").iterdir()) == []


def test_ctrl_c_at_any_time_is_one_line_exit_130(monkeypatch, capsys):
    def interrupted() -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(app, "build_parser", interrupted)  # e.g. while importing numpy
    assert main(["run", "--out", "x"]) == 130
    assert capsys.readouterr().err.strip() == "sumo-pf run: interrupted"


WORKER_PARENT = textwrap.dedent("""
    import os, sys, time
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context
    from sumo_pf.evaluation.executors import _worker_init

    def task(path):
        open(path, "w").write(str(os.getpid()))
        time.sleep(120)

    if __name__ == "__main__":
        pool = ProcessPoolExecutor(1, mp_context=get_context("spawn"), initializer=_worker_init,
                                   initargs=(os.getpid(),))
        pool.submit(task, sys.argv[1])
        time.sleep(120)
""")


def test_bench_workers_die_with_their_parent(tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(WORKER_PARENT)
    pid_file = tmp_path / "worker.pid"
    parent = subprocess.Popen([sys.executable, str(script), str(pid_file)],
                              env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        deadline = time.monotonic() + 120
        while not (pid_file.exists() and pid_file.read_text()) and time.monotonic() < deadline:
            time.sleep(0.2)
        worker = int(pid_file.read_text())
    finally:
        parent.kill()
        parent.wait()
    deadline = time.monotonic() + 30
    while _alive(worker) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _alive(worker), "the worker outlived its parent"


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False
