"""run_isolated: results and errors cross back intact, a crash is a one-line InputError and
leaves no temp folder, SUMO's raw stderr is condensed, isolation is never nested."""
from __future__ import annotations

import os
import signal
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from sumo_pf.errors import InputError
from sumo_pf.sumo import isolation
from sumo_pf.sumo.errors import condense
from sumo_pf.sumo.isolation import SumoCrash, run_isolated, should_isolate

NET_ERROR = ("Error: unexpected end of input\n In file '/x/a.net.xml'\n At line/column 11/73.\n"
             "Error: Quitting (on error).\n")


@dataclass
class _Result:
    a: np.ndarray
    label: str


def _make(n: int) -> _Result:
    return _Result(np.arange(n, dtype=float) / 3, "x" * n)


def _fail_input() -> None:
    raise InputError("bad thing", file="f.csv", row=3, column="v")


def _fail_bug() -> None:
    raise ValueError("a bug")


def _segfault(t: float, scratch_file: bool, stderr_text: str = "") -> None:
    isolation.note_time(t)
    if scratch_file:  # a temp folder the child made: must not survive the crash
        Path(tempfile.mkdtemp(prefix="sumo-pf-run-")).joinpath("x").write_text("x")
    if stderr_text:
        os.write(2, stderr_text.encode())
    os.kill(os.getpid(), signal.SIGSEGV)


def _exit(code: int) -> None:
    os._exit(code)


def _write_fd2(text: str) -> int:
    os.write(2, text.encode())
    return 7


def _child_view() -> tuple[bool, bool, str]:
    return should_isolate(None), isolation.in_child(), tempfile.gettempdir()


def _ours() -> set[str]:
    tmp = Path(tempfile.gettempdir())
    return {p.name for p in tmp.glob("sumo-pf-*")}


def test_result_comes_back_equal():
    got = run_isolated(_make, 5)
    want = _make(5)
    assert got.label == want.label
    assert np.array_equal(got.a, want.a) and got.a.tobytes() == want.a.tobytes()


def test_input_error_keeps_its_location():
    with pytest.raises(InputError) as info:
        run_isolated(_fail_input)
    assert info.value.one_line() == "f.csv, row 3, column v: bad thing"
    assert info.value.file == "f.csv" and info.value.row == 3


def test_other_exception_keeps_type_and_child_traceback():
    with pytest.raises(ValueError, match="a bug") as info:
        run_isolated(_fail_bug)
    notes = "".join(getattr(info.value, "__notes__", []))
    assert "_fail_bug" in notes


def test_segfault_is_one_line_input_error_without_leftovers(tmp_path, monkeypatch):
    # a temp dir of this test's own, so another sumo-pf process on the machine (a second
    # test run, a demo) cannot add folders to what is compared; the forked child inherits it
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    before = _ours()
    with pytest.raises(SumoCrash) as info:
        run_isolated(_segfault, 12.5, True, NET_ERROR)
    msg = info.value.one_line()
    assert isinstance(info.value, InputError)
    assert "SUMO crashed at t=12.5 s" in msg and "signal 11" in msg and "SIGSEGV" in msg
    assert "unexpected end of input" in msg and info.value.file == "/x/a.net.xml"
    assert "\n" not in msg
    assert not (_ours() - before)  # nothing new


def test_crash_hint_only_from_diagnose():
    with pytest.raises(SumoCrash) as plain:
        run_isolated(_segfault, 1.0, False)
    assert "check the recording" not in plain.value.one_line()
    with pytest.raises(SumoCrash) as hinted:
        run_isolated(_segfault, 1.0, False, diagnose=lambda: "check the recording")
    assert "check the recording" in hinted.value.one_line()


def test_exit_without_result_is_reported():
    with pytest.raises(SumoCrash, match="exit status 3"):
        run_isolated(_exit, 3)


def test_child_stderr_is_passed_on_after_success(capfd):
    assert run_isolated(_write_fd2, "Warning: something\n") == 7
    assert "Warning: something" in capfd.readouterr().err


def test_isolation_is_not_nested_and_temp_files_are_scratch():
    nested, inside, tmp = run_isolated(_child_view)
    assert inside and not nested
    assert Path(tmp).name.startswith(isolation.SCRATCH_PREFIX)
    assert not Path(tmp).exists()  # removed by the parent
    assert should_isolate(None) is (not isolation.in_child())
    assert should_isolate(False) is False and should_isolate(True) is True


def test_condense_keeps_reason_and_file():
    line, file = condense(NET_ERROR)
    assert file == "/x/a.net.xml"
    assert line == "unexpected end of input; At line/column 11/73."
    assert condense("Warning: only a warning\n") == ("", None)
    line, _ = condense("Error: While processing option 'seed':\n '9' is not a valid integer.\n")
    assert line == "While processing option 'seed':; '9' is not a valid integer."


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork start method")
def test_closures_work_on_linux():
    seen = [1, 2]
    assert run_isolated(lambda: sum(seen)) == 3
