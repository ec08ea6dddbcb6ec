"""sumo_pf.atomic and sumo_pf.paths: outputs apart from inputs, all-or-nothing commits,
no silent replacement by a concurrent writer, stale temporaries of dead writers removed."""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import pytest

from sumo_pf import atomic, paths
from sumo_pf.atomic import Outputs, atomic_dir, atomic_file
from sumo_pf.errors import InputError


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


# --------------------------------------------------------------------------- overlap
@pytest.mark.parametrize("out, how", [("S", "is"), ("S/scenario.json", "is inside"),
                                      (".", "contains"), ("S/sub/x", "is inside")])
def test_an_output_touching_an_input_is_refused(tmp_path, out, how):
    (tmp_path / "S").mkdir()
    with pytest.raises(InputError, match=how):
        paths.check_outputs({"--out": tmp_path / out}, {"--scenario": tmp_path / "S"})


def test_outputs_apart_from_inputs_pass_and_symlinks_are_resolved(tmp_path):
    (tmp_path / "S").mkdir()
    paths.check_outputs({"--out": tmp_path / "S2", "--x": None}, {"--scenario": tmp_path / "S"})
    (tmp_path / "link").symlink_to(tmp_path / "S")
    with pytest.raises(InputError, match="is the input"):
        paths.check_outputs({"--out": tmp_path / "link"}, {"--scenario": tmp_path / "S"})


def test_two_outputs_on_one_path_are_refused(tmp_path):
    with pytest.raises(InputError, match="--history-out"):
        paths.check_outputs({"--out": tmp_path / "a.csv", "--history-out": tmp_path / "a.csv"}, {})


def test_several_inputs_are_all_checked(tmp_path):
    with pytest.raises(InputError, match="b.csv"):
        paths.check_outputs({"--out": tmp_path}, {"file": [Path("/elsewhere/a.csv"), tmp_path / "b.csv"]})


# --------------------------------------------------------------------------- commits
def test_existing_target_needs_force_and_force_replaces(tmp_path):
    t = tmp_path / "a.txt"
    t.write_text("old")
    with pytest.raises(InputError, match="--force"):
        with atomic_file(t, force=False) as tmp:
            tmp.write_text("new")
    assert t.read_text() == "old"
    with atomic_file(t, force=True) as tmp:
        tmp.write_text("new")
    assert t.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]


def test_a_failure_in_the_body_leaves_nothing(tmp_path):
    with pytest.raises(ValueError):
        with Outputs() as out:
            out.file(tmp_path / "a").write_text("a")
            out.dir(tmp_path / "b")
            raise ValueError("late")
    assert list(tmp_path.iterdir()) == []


def test_all_or_nothing_when_the_second_target_appears_at_the_commit(tmp_path):
    (tmp_path / "a").write_text("old a")
    out = Outputs(force=True)
    with pytest.raises(InputError, match="appeared"):
        with out:
            out.file(tmp_path / "a").write_text("new a")
            out.file(tmp_path / "b").write_text("new b")
            (tmp_path / "b").write_text("theirs")  # taken by someone else meanwhile
            out.force = False
    assert (tmp_path / "a").read_text() == "old a"
    assert (tmp_path / "b").read_text() == "theirs"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b"]


def test_a_failed_rename_undoes_the_earlier_ones(tmp_path, monkeypatch):
    (tmp_path / "a").write_text("old a")
    real = atomic.rename_noreplace
    calls = []

    def flaky(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise OSError(28, "No space left on device", str(dst))
        real(src, dst)

    monkeypatch.setattr(atomic, "rename_noreplace", flaky)
    with pytest.raises(InputError, match="No space left"):
        with Outputs(force=True) as out:
            out.file(tmp_path / "a").write_text("new a")
            out.file(tmp_path / "b").write_text("new b")
    assert (tmp_path / "a").read_text() == "old a"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a"]


@pytest.mark.parametrize("kind", ["dir", "file"])
@pytest.mark.parametrize("native", [True, False])
def test_two_concurrent_writers_one_wins_one_is_refused(tmp_path, monkeypatch, kind, native):
    if not native:  # the portable fallback: link for files, mkdir reservation for folders
        monkeypatch.setattr(atomic, "_renameat2", lambda: None)
    target = tmp_path / "out"
    both_inside = threading.Barrier(2)
    results: dict[str, str] = {}

    def writer(name: str) -> None:
        try:
            with Outputs() as out:
                tmp = out.dir(target) if kind == "dir" else out.file(target)
                (tmp / "who" if kind == "dir" else tmp).write_text(name)
                both_inside.wait(timeout=30)  # both passed the entry check
            results[name] = "ok"
        except InputError as exc:
            results[name] = str(exc)

    threads = [threading.Thread(target=writer, args=(n,)) for n in ("A", "B")]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    ok = [n for n, r in results.items() if r == "ok"]
    assert len(ok) == 1, results
    loser = ({"A", "B"} - set(ok)).pop()
    assert "appeared" in results[loser]
    assert (target / "who" if kind == "dir" else target).read_text() == ok[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_an_output_under_a_file_is_one_clear_line(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(InputError, match="is a file, not a folder"):
        with atomic_file(tmp_path / "f" / "a.csv"):
            pass


def test_an_oserror_while_writing_names_the_output(tmp_path):
    with pytest.raises(InputError, match=r"cannot write .*out.*No space left"):
        with atomic_dir(tmp_path / "out") as tmp:
            raise OSError(28, "No space left on device", str(tmp / "x"))
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- litter
def test_stale_temporaries_of_dead_writers_are_removed_live_ones_kept(tmp_path):
    dead, live = _dead_pid(), os.getppid()
    (tmp_path / f".out.{dead}.abc.tmp").mkdir()
    (tmp_path / f".out.{live}.abc.tmp").mkdir()
    (tmp_path / f".other.{dead}.abc.tmp").write_text("")  # another output's: not ours to judge
    with atomic_dir(tmp_path / "out") as tmp:
        (tmp / "x").write_text("x")
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(["out", f".out.{live}.abc.tmp", f".other.{dead}.abc.tmp"])


def test_an_old_version_set_aside_by_a_killed_writer_comes_back(tmp_path):
    old = tmp_path / f".out.{_dead_pid()}.beef.old"
    old.mkdir()
    (old / "data").write_text("the user's")
    assert paths.remove_stale_beside(tmp_path / "out") == 0
    assert (tmp_path / "out" / "data").read_text() == "the user's"


def test_process_tempdir_is_per_process_restored_and_cleans_dead_ones(tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    stale = tmp_path / f"sumo-pf-{_dead_pid()}-abc"
    (stale / "sumo-pf-run-x").mkdir(parents=True)
    before = os.environ.get("TMPDIR")
    with paths.process_tempdir() as mine:
        assert mine.name.startswith(f"sumo-pf-{os.getpid()}-")
        assert tempfile.gettempdir() == str(mine) and os.environ["TMPDIR"] == str(mine)
        Path(tempfile.mkdtemp(prefix="sumo-pf-run-"))
    assert tempfile.tempdir == str(tmp_path) and os.environ.get("TMPDIR") == before
    assert list(tmp_path.iterdir()) == []


class _Stop(Exception):
    pass


@pytest.fixture
def sigterm_raises():
    import signal

    def handler(signum, frame):  # as the CLI's: a held signal waits
        if atomic.held_signal(signum):
            return
        raise _Stop

    old = signal.signal(signal.SIGTERM, handler)
    yield
    signal.signal(signal.SIGTERM, old)


def test_a_signal_inside_signals_deferred_arrives_when_it_ends(sigterm_raises):
    import os
    import signal

    from sumo_pf.atomic import signals_deferred

    done = []
    with pytest.raises(_Stop):
        with signals_deferred():
            os.kill(os.getpid(), signal.SIGTERM)
            done.append("the block ran to its end")
    assert done == ["the block ran to its end"]


def test_sigterm_during_the_commit_leaves_no_temporary(tmp_path, monkeypatch, sigterm_raises):
    """A SIGTERM landing between the renames of a commit: the outputs are whole, no
    temporary is left, and the signal still stops the command (the fuzz corpus's case)."""
    import os
    import signal

    from sumo_pf import atomic

    real = atomic._commit_one

    def commit_then_signal(target, tmp, force):
        os.kill(os.getpid(), signal.SIGTERM)
        return real(target, tmp, force)

    monkeypatch.setattr(atomic, "_commit_one", commit_then_signal)
    with pytest.raises(_Stop):
        with atomic.Outputs() as out:
            out.file(tmp_path / "a.csv").write_text("a")
            out.file(tmp_path / "b.csv").write_text("b")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv", "b.csv"]
