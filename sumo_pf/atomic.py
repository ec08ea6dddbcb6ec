"""Atomic outputs: a reader of DIR or FILE sees the old version or the whole new one.

Everything sumo-pf writes goes through these helpers, so a failure half-way (bad input
found late, Ctrl-C, a SUMO error) never leaves a half-written scenario or run behind.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path
from typing import Iterator

from sumo_pf.errors import InputError


@contextlib.contextmanager
def atomic_dir(target: str | Path, force: bool = False) -> Iterator[Path]:
    """Yield a temporary directory beside ``target``; on success rename it to ``target``.

    An existing ``target`` is an error unless ``force``; with ``force`` it is replaced only
    after the new content is complete. On any exception the temporary directory is removed.
    """
    target = Path(target)
    if target.exists() and not force:
        raise InputError(f"{target} exists; pass --force to replace it")
    if target.exists() and not target.is_dir():
        raise InputError(f"{target} exists and is not a directory")
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700; outputs get the usual mode
    try:
        yield tmp
        if target.exists():
            old = target.with_name(f".{target.name}.old.{os.getpid()}")
            os.replace(target, old)
            os.replace(tmp, target)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


@contextlib.contextmanager
def atomic_file(target: str | Path, mode: str = "w", force: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside ``target`` to write; rename it over ``target`` at the
    end (``mode`` is unused by the helper itself; the caller opens the path)."""
    target = Path(target)
    if target.exists() and not force:
        raise InputError(f"{target} exists; pass --force to replace it")
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    tmp = Path(name)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; outputs get the usual mode
    try:
        yield tmp
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(target: str | Path, text: str) -> None:
    with atomic_file(target) as tmp:
        tmp.write_text(text, encoding="utf-8")
