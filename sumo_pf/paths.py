"""Where outputs may go and what litter may be removed: the checks every command shares.

Why one module: the rules "an output never is, contains or lies inside an input" and "a
temporary belongs to a live process or to nobody" must be the same for every command, or
one command will be the one that deletes a scenario. Only :mod:`sumo_pf.errors` is
imported (a base module).
"""
from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Iterable, Iterator, Mapping

from sumo_pf.errors import InputError

#: the temporary names this package makes carry the owner's pid: ``.NAME.<pid>.<tag>.tmp``
_TMP_RE = re.compile(r"\.(?P<name>.+)\.(?P<pid>\d+)\.[A-Za-z0-9_]+\.(?:tmp|old)$")
#: the per-process temporary folder in the system temp dir: ``sumo-pf-<pid>-<tag>``
_PROC_RE = re.compile(r"^sumo-pf-(?P<pid>\d+)-[A-Za-z0-9_]+$")


def real(path: str | Path) -> Path:
    """The absolute path with every symlink resolved (the file that would be written)."""
    return Path(os.path.realpath(os.path.expanduser(os.fspath(path))))


def _related(a: Path, b: Path) -> str | None:
    if a == b:
        return "is"
    if b in a.parents:
        return "is inside"
    if a in b.parents:
        return "contains"
    return None


def check_outputs(outputs: Mapping[str, str | Path | None],
                  inputs: Mapping[str, str | Path | Iterable[str | Path] | None]) -> None:
    """Refuse any output that is, contains or lies inside an input, or another output.

    ``outputs`` maps an option name (``--out``) to its path, ``inputs`` a label (``--scenario``,
    ``input``) to a path or several; None entries are skipped. Paths are compared after
    resolving symlinks, so a link cannot smuggle an input in.
    """
    ins: list[tuple[str, Path]] = []
    for label, value in inputs.items():
        if value is None:
            continue
        values = [value] if isinstance(value, (str, os.PathLike)) else list(value)
        ins += [(label, real(v)) for v in values]
    outs = [(flag, real(p)) for flag, p in outputs.items() if p is not None]
    for i, (flag, out) in enumerate(outs):
        for label, inp in ins:
            how = _related(out, inp)
            if how:
                raise InputError(f"{flag} {out} {how} the input {label} {inp}; "
                                 "choose an output apart from the inputs")
        for other, path in outs[i + 1:]:
            how = _related(out, path)
            if how:
                raise InputError(f"{flag} {out} {how} {other} {path}; give each output its own path")


def check_parents(target: Path) -> None:
    """Refuse an output under a file (``--out notes.txt/drivers.csv``) in plain words."""
    for parent in Path(target).absolute().parents:
        if os.path.lexists(parent):
            if not parent.is_dir():
                raise InputError(f"cannot write {target}: {parent} is a file, not a folder")
            return


def check_new(path: str | Path | None, flag: str, force: bool) -> None:
    """Fail early (before the slow part) if ``path`` exists and ``force`` is not given, or
    if it lies under a file (it could never be written)."""
    if path is None:
        return
    if os.path.lexists(path) and not force:
        raise InputError(f"{flag} {path} exists; pass --force to replace it")
    check_parents(Path(path))


def pid_alive(pid: int) -> bool:
    """True if a process ``pid`` exists (another user's process counts as alive)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def remove_path(path: Path) -> None:
    """Remove a file or a folder tree; what is already gone is fine."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(OSError):
            path.unlink()


def remove_stale_beside(target: Path) -> int:
    """Remove ``.NAME.<pid>.*.tmp`` / ``.old`` beside ``target`` whose owner is dead.

    These are what a SIGKILL (or a power cut) leaves of an atomic write; a live owner's are
    never touched. Returns how many were removed.
    """
    n = 0
    try:
        entries = list(os.scandir(target.parent))
    except OSError:
        return 0
    for e in entries:
        m = _TMP_RE.match(e.name)
        if not (m and m["name"] == target.name and int(m["pid"]) != os.getpid()
                and not pid_alive(int(m["pid"]))):
            continue
        if e.name.endswith(".old") and not os.path.lexists(target):
            # killed between setting the old version aside and putting the new one in
            # place: the old one is the user's data, so it goes back
            with contextlib.suppress(OSError):
                os.rename(e.path, target)
                continue
        remove_path(Path(e.path))
        n += 1
    return n


def remove_stale_tempdirs(root: str | Path | None = None) -> int:
    """Remove ``sumo-pf-<pid>-*`` folders in the temp dir whose owner process is dead."""
    root = Path(root or tempfile.gettempdir())
    n = 0
    try:
        entries = list(os.scandir(root))
    except OSError:
        return 0
    for e in entries:
        m = _PROC_RE.match(e.name)
        if m and int(m["pid"]) != os.getpid() and not pid_alive(int(m["pid"])):
            remove_path(Path(e.path))
            n += 1
    return n


@contextlib.contextmanager
def process_tempdir() -> Iterator[Path]:
    """Run the body with the temp dir set to a folder named after this process.

    Why: every temporary a command makes (SUMO's run folders, sumocfgs) then lives under
    ``sumo-pf-<pid>-*``, so what a killed process leaves is recognisably its own and the
    next start removes it (:func:`remove_stale_tempdirs`). The previous temp dir setting
    (``tempfile.tempdir``, ``TMPDIR``) is restored afterwards and the folder removed.
    """
    base = tempfile.gettempdir()
    remove_stale_tempdirs(base)
    mine = Path(tempfile.mkdtemp(prefix=f"sumo-pf-{os.getpid()}-", dir=base))
    old_dir, old_env = tempfile.tempdir, os.environ.get("TMPDIR")
    tempfile.tempdir = str(mine)
    os.environ["TMPDIR"] = str(mine)  # child processes (SUMO, workers) inherit it
    try:
        yield mine
    finally:
        tempfile.tempdir = old_dir
        if old_env is None:
            os.environ.pop("TMPDIR", None)
        else:
            os.environ["TMPDIR"] = old_env
        shutil.rmtree(mine, ignore_errors=True)
