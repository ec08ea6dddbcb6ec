"""What a fuzz case is: a class, a name, the expected outcome and a recipe that writes its
inputs into a fresh folder and says what to run.

Why recipes and not files: the corpus is generated from a seed every run (nothing large is
committed), and every case gets its own folder so a case that destroys its input or leaves
litter cannot disturb the next one.
"""
from __future__ import annotations

import csv
import io
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

REFUSE, ACCEPT, STOP = "refuse", "accept", "stop"


@dataclass
class Plan:
    """One command under test. ``inputs`` must be byte-identical afterwards (pre-existing
    outputs that may not be replaced count as inputs); ``outputs`` are what the command
    would write; a refusal must mention one of ``names`` (a file name or the option)."""
    argv: list[str]
    inputs: list[Path] = field(default_factory=list)
    outputs: list[Path] = field(default_factory=list)
    names: tuple[str, ...] = ()
    #: for ``accept``: called in the child after exit 0 with the case folder; a problem or None
    verify: Callable[[Path], str | None] | None = None
    #: "fork" (in-process, crash-isolated, fast) or "subprocess" (a fresh interpreter)
    mode: str = "fork"
    #: copies started at once (two writers to one --out)
    parallel: int = 1
    #: (signal number, seconds after the start, whole process group?) or None
    signal: tuple[int, float, bool] | None = None
    #: send the signal as soon as this glob (relative to the case folder) matches, e.g. the
    #: temporary folder beside --out: a phase, not a time, so load cannot move the moment
    when: str | None = None
    #: folder put on sys.path / PYTHONPATH (plug-in models)
    path: Path | None = None
    timeout: float = 120.0


@dataclass(frozen=True)
class Case:
    cls: str
    name: str
    expect: str
    build: Callable[[Path], Plan]

    @property
    def id(self) -> str:
        return f"{self.cls}/{self.name}"


# ------------------------------------------------------------------ helpers for recipes
def copy_in(src: Path, work: Path, name: str | None = None) -> Path:
    """Copy ``src`` (file or folder) into ``work/in``; the copy's path."""
    dst = work / "in" / (name or src.name)
    dst.parent.mkdir(parents=True, exist_ok=True)
    if src.is_dir():
        shutil.copytree(src, dst)
    else:
        shutil.copyfile(src, dst)
    return dst


def read_rows(path: Path, delimiter: str = ",") -> list[list[str]]:
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.reader(f, delimiter=delimiter))


def write_rows(path: Path, rows: list[list[str]], delimiter: str = ",") -> None:
    buf = io.StringIO()
    csv.writer(buf, delimiter=delimiter, lineterminator="\n").writerows(rows)
    path.write_text(buf.getvalue(), encoding="utf-8")


def fmt(x: float | int | str) -> str:
    """A value as a data file would hold it (repr keeps big ints and floats exact)."""
    if isinstance(x, float) and (x != x or x in (float("inf"), float("-inf"))):
        return "nan" if x != x else ("inf" if x > 0 else "-inf")
    return repr(x) if isinstance(x, float) else str(x)
