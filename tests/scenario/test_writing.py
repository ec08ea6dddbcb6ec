"""convert's FCD formatted by two processes is the same bytes as by one, and an error
leaves no process and no temporary behind."""
from __future__ import annotations

import functools
import os

import pytest

import sumo_pf.scenario.writing as writing
import sumo_pf.sumo.files as files
from sumo_pf.scenario.folder import Scenario, convert

from tests.helpers import ROOT

SAMPLE = ROOT / "scenarios" / "i80-sample"


@functools.cache
def _sample() -> Scenario:
    return Scenario.load(SAMPLE)


def _rows():
    sc = _sample()
    f0, f1 = sc.tracks.frames
    return files.fcd_rows(sc.tracks.df, sc.network, f0, sc.dt, f1, sc.tracks.road), sc


@pytest.mark.parametrize("n", [1, 2, 3, 7])
def test_the_parts_joined_are_the_whole_text(monkeypatch, n):
    monkeypatch.setattr(files, "FCD_CHUNK_ROWS", 97)
    rows, sc = _rows()
    whole = "".join(files.fcd_text(rows))
    assert whole == sc.fcd_file.read_text(encoding="utf-8")
    assert "".join("".join(files.fcd_text(rows, (k, n))) for k in range(n)) == whole


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")
def test_two_processes_write_the_same_file(monkeypatch, tmp_path):
    monkeypatch.setattr(files, "FCD_CHUNK_ROWS", 101)
    monkeypatch.setattr(writing, "cpus", lambda: 2)
    monkeypatch.setattr(writing, "MIN_PIECES", 2)
    rows, sc = _rows()
    target = tmp_path / "x.fcd.xml"
    with writing.ParallelFCD() as fcd:
        fcd(target, rows)
        assert fcd._pid is not None  # the child was started
        fcd.finish()
    assert target.read_bytes() == sc.fcd_file.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.fcd.xml"]


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")
def test_an_error_before_finish_kills_the_child(monkeypatch, tmp_path):
    monkeypatch.setattr(files, "FCD_CHUNK_ROWS", 101)
    monkeypatch.setattr(writing, "cpus", lambda: 2)
    monkeypatch.setattr(writing, "MIN_PIECES", 2)
    rows, _ = _rows()
    with pytest.raises(RuntimeError):
        with writing.ParallelFCD() as fcd:
            fcd(tmp_path / "x.fcd.xml", rows)
            pid = fcd._pid
            raise RuntimeError("boom")
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)  # reaped


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")
def test_convert_with_the_parallel_writer_gives_the_same_folder(monkeypatch, tmp_path):
    """The whole scenario folder, every file, byte for byte, serial vs two processes."""
    src = ROOT / "tests" / "fixtures" / "ngsim" / "i80_coifman-li_frames1000-1299.csv"
    out, real_fork = {}, os.fork
    for label, min_pieces in (("serial", 10**9), ("parallel", 1)):
        monkeypatch.setattr(files, "FCD_CHUNK_ROWS", 333)
        monkeypatch.setattr(writing, "MIN_PIECES", min_pieces)
        monkeypatch.setattr(writing, "cpus", lambda: 2)
        d = tmp_path / label
        started = []
        monkeypatch.setattr(writing.os, "fork", lambda: started.append(1) or real_fork())
        convert([src], d, name="x")
        assert len(started) == (label == "parallel")
        out[label] = {p.name: p.read_bytes() for p in sorted(d.iterdir())}
    assert out["serial"].keys() == out["parallel"].keys()
    for name in out["serial"]:
        assert out["serial"][name] == out["parallel"][name], name


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")
def test_a_failed_child_is_an_error_not_a_short_file(monkeypatch, tmp_path):
    monkeypatch.setattr(files, "FCD_CHUNK_ROWS", 101)
    monkeypatch.setattr(writing, "cpus", lambda: 2)
    monkeypatch.setattr(writing, "MIN_PIECES", 2)
    rows, _ = _rows()
    real = writing.fcd_text

    def failing(rows, part):
        if part[0] >= writing.PARTS - writing.CHILD_PARTS:  # the child's parts
            raise MemoryError("no room")
        return real(rows, part)

    monkeypatch.setattr(writing, "fcd_text", failing)
    with pytest.raises(OSError, match="FCD formatting process failed"):
        with writing.ParallelFCD() as fcd:
            fcd(tmp_path / "x.fcd.xml", rows)
            fcd.finish()
