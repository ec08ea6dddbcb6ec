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
    import threading
    from sumo_pf.workers import map_processes

    def task(path):
        open(path, "w").write(str(os.getpid()))
        time.sleep(120)

    if __name__ == "__main__":
        threading.Thread(target=map_processes, args=(task, [sys.argv[1]], 1), daemon=True).start()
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


#: ``estimate --workers 2`` whose blocks never end on their own: each worker records its
#: pid, then sleeps with the signals held off, as inside a nogil numba kernel (a Python
#: signal handler runs only when the kernel returns)
ESTIMATE_STUCK = textwrap.dedent("""
    import os, signal, sys, time
    import sumo_pf.estimation.pf.estimate as E

    def stuck(job, b):
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        open(os.path.join(sys.argv[3], str(os.getpid())), "w").close()
        time.sleep(300)

    E._run_block = stuck
    from sumo_pf.cli import main
    sys.exit(main(["estimate", "--scenario", sys.argv[1], "--out", sys.argv[2], "--workers", "2"]))
""")


@pytest.mark.parametrize("sig, code, word, group", [("SIGTERM", 143, "terminated", False),
                                                    ("SIGINT", 130, "interrupted", True)])
def test_estimate_workers_stop_with_the_parent_on_a_signal(tmp_path, sig, code, word, group):
    """A signal to the parent (``kill PID``) or to the whole process group (a terminal's
    Ctrl-C): the parent kills its workers instead of waiting for their blocks, writes
    nothing, prints one line (no worker traceback) and exits 130 / 143."""
    pids, out = tmp_path / "pids", tmp_path / "drivers.csv"
    pids.mkdir()
    proc = subprocess.Popen([sys.executable, "-c", ESTIMATE_STUCK, str(ROOT / "scenarios" / "i80-sample"),
                             str(out), str(pids)], env={**os.environ, "PYTHONPATH": str(ROOT)},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while len(list(pids.iterdir())) < 2 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.1)
        workers = [int(p.name) for p in pids.iterdir()]
        assert len(workers) == 2, proc.stderr.read() if proc.poll() is not None else "no workers"
        (os.killpg if group else os.kill)(proc.pid, getattr(signal, sig))
        _, err = proc.communicate(timeout=60)  # before: waited for the 300 s blocks
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == code, err
    assert err.strip().splitlines()[-1] == f"sumo-pf estimate: {word}"
    assert "Traceback" not in err and len(err.strip().splitlines()) <= 2, err  # (+ compile note)
    assert not any(_alive(w) for w in workers), "a worker outlived the command"
    assert list(tmp_path.iterdir()) == [pids], "a (half-)written output was left"
