"""The FCD file of a whole recording formatted by two processes: convert on both cores.

Formatting the FCD text is the largest single cost of writing a scenario (a 45-minute
NGSIM-sized recording: 3.3 M rows, ~420 MB of text, about a third of convert's CPU time)
and is pure Python string work, so it runs in one forked child for the later pieces
(:func:`sumo_pf.sumo.files.fcd_text`'s parts) while this process writes the network's
other files, the table and the first pieces; the child's part is then appended. The file
is the same bytes as one process writes (tests/scenario/test_writing.py).
"""
from __future__ import annotations

import os
import shutil
import signal
from pathlib import Path
from types import TracebackType
from typing import Iterator

import numpy as np

from sumo_pf.sumo import files as sumo_files
from sumo_pf.sumo.files import fcd_text, write_fcd_text

#: the child formats this many of :data:`PARTS` consecutive parts, this process the rest
#: (it also writes vtypes, routes, sumocfg and tracks.parquet meanwhile)
PARTS, CHILD_PARTS = 5, 3
#: below this many FCD pieces the fork costs more than it saves: one process writes it
MIN_PIECES = 8


def cpus() -> int:
    """CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


class ParallelFCD:
    """``write_fcd`` for :func:`sumo_pf.sumo.files.write_all`: called, it forks the child
    that formats the FCD's later parts into a temporary file beside the target and
    returns; :meth:`finish` writes the first parts here, waits for the child and appends
    its part. As a context manager, an error or a signal here kills the child and its
    temporary goes with the output folder's (``atomic_dir``). Without fork, two CPUs or a
    large enough file, everything is written here, as before."""

    def __init__(self) -> None:
        self._pid: int | None = None
        self._path: Path | None = None
        self._rows: tuple[np.ndarray, ...] | None = None

    def _part_file(self) -> Path:
        assert self._path is not None
        return self._path.with_name(f".{self._path.name}.{os.getpid()}.part.tmp")

    def __call__(self, path: Path, rows: tuple[np.ndarray, ...]) -> None:
        self._path, self._rows = path, rows
        pieces = -(-len(rows[0]) // sumo_files.FCD_CHUNK_ROWS)
        if pieces < MIN_PIECES or cpus() < 2 or not hasattr(os, "fork"):
            return
        part = self._part_file()
        pid = os.fork()
        if pid == 0:  # the child: format its parts, never return into the caller's code
            code = 1
            try:
                signal.signal(signal.SIGINT, signal.SIG_DFL)
                signal.signal(signal.SIGTERM, signal.SIG_DFL)
                with open(part, "w", encoding="utf-8") as f:
                    for k in range(PARTS - CHILD_PARTS, PARTS):
                        for piece in _text(rows, k):
                            f.write(piece)
                code = 0
            except BaseException as exc:  # said here, the parent raises on the status
                os.write(2, f"sumo-pf: the FCD formatting process failed: {exc!r}\n".encode())
            finally:
                os._exit(code)
        self._pid = pid

    def finish(self) -> None:
        """Write this process's parts, wait for the child's and append them."""
        if self._path is None or self._rows is None:
            return
        path, rows, self._rows = self._path, self._rows, None
        if self._pid is None:
            write_fcd_text(path, rows)
            return
        with open(path, "w", encoding="utf-8") as f:
            for k in range(PARTS - CHILD_PARTS):
                for piece in _text(rows, k):
                    f.write(piece)
        del rows
        pid, self._pid = self._pid, None
        _, status = os.waitpid(pid, 0)
        if os.waitstatus_to_exitcode(status) != 0:
            raise OSError(f"the FCD formatting process failed (status {status}) writing {path}")
        part = self._part_file()
        with open(path, "ab") as dst, open(part, "rb") as src:
            shutil.copyfileobj(src, dst, 16 << 20)
        part.unlink()

    def __enter__(self) -> "ParallelFCD":
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self._pid is not None:  # an error before finish: the child is not needed
            try:
                os.kill(self._pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            os.waitpid(self._pid, 0)
            self._pid = None
        self._rows = None


def _text(rows: tuple[np.ndarray, ...], k: int) -> Iterator[str]:
    return fcd_text(rows, (k, PARTS))
