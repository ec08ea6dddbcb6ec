"""Atomic outputs: a reader of DIR or FILE sees the old version or the whole new one.

Everything sumo-pf writes goes through these helpers, so a failure half-way (bad input
found late, Ctrl-C, SIGTERM, a SUMO error) never leaves a half-written scenario or run.
:class:`Outputs` commits several outputs together or none; the commit renames without
replacing (unless ``force``), so two writers to one path cannot silently replace each
other; temporaries are named ``.NAME.<pid>.<tag>.tmp`` so a killed writer's are removed by
the next one (:func:`sumo_pf.paths.remove_stale_beside`).
"""
from __future__ import annotations

import contextlib
import ctypes
import errno
import functools
import os
import signal
import tempfile
import threading
from pathlib import Path
from typing import Callable, Iterator

from sumo_pf.errors import InputError
from sumo_pf.paths import check_parents, remove_path, remove_stale_beside

_RENAME_NOREPLACE = 1
_AT_FDCWD = -100


@functools.lru_cache(maxsize=1)
def _renameat2() -> Callable[..., int] | None:
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    return fn


def rename_noreplace(src: Path, dst: Path) -> None:
    """Rename ``src`` to ``dst``; FileExistsError if ``dst`` exists (checked atomically).

    Linux's renameat2(RENAME_NOREPLACE) where the file system has it; otherwise a file is
    hard-linked (link fails on an existing name) and a folder renamed onto an empty folder
    reserved with mkdir (which fails on an existing name).
    """
    fn = _renameat2()
    if fn is not None:
        if fn(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), _RENAME_NOREPLACE) == 0:
            return
        err = ctypes.get_errno()
        if err == errno.EEXIST:
            raise FileExistsError(err, os.strerror(err), str(dst))
        if err not in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP):
            raise OSError(err, os.strerror(err), str(dst))
    if src.is_dir():
        os.mkdir(dst)  # the reservation: FileExistsError if someone has it
        try:
            os.rename(src, dst)  # onto our own empty folder
        except BaseException:
            os.rmdir(dst)
            raise
    else:
        os.link(src, dst)
        os.unlink(src)


def _prefix(target: Path) -> str:
    """``.NAME.<pid>.``: the owner's pid in the name lets a later writer judge it stale."""
    return f".{target.name}.{os.getpid()}."


def _cannot_write(target: Path, exc: OSError, tmp: Path | None = None) -> InputError:
    """One line for an OSError met while writing ``target`` (read-only, full disk, a file
    where a folder should be): the path the user gave and the system's reason."""
    name = getattr(exc, "filename", None)
    reason = " ".join(str(exc.strerror or exc).split())
    if name and tmp is not None and not str(name).startswith((str(tmp), str(target))):
        return InputError(f"{name}: {reason}")  # not the output: say which file it was
    return InputError(f"cannot write {target}: {reason}")


_held = {"depth": 0, "pending": None}  # the main thread's signals_deferred blocks


def held_signal(signum: int) -> bool:
    """For a signal handler: True while a :func:`signals_deferred` block runs (the signal is
    kept and delivered again when the block ends), False otherwise (act on it now)."""
    if _held["depth"]:
        if _held["pending"] is None:
            _held["pending"] = signum
        return True
    return False


def _hold_sigint(signum: int, frame: object) -> None:
    if not held_signal(signum):
        raise KeyboardInterrupt


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """Hold Ctrl-C, SIGTERM and SIGHUP while temporaries are created, committed or removed.

    The CLI turns these signals into exceptions, which can land between any two bytecodes;
    landing inside a commit's renames or the cleanup loop left a temporary behind (the fuzz
    corpus's estimate SIGTERM while writing). Handlers that call :func:`held_signal` (the
    CLI's, and Ctrl-C's while the block runs) keep the signal, which is raised again when
    the block ends: the command still stops at once, with its outputs whole or absent.
    Python-level, because an OS signal mask holds one thread only and another thread would
    take the signal."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old_int = None
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        old_int = signal.signal(signal.SIGINT, _hold_sigint)
    _held["depth"] += 1
    try:
        yield
    finally:
        _held["depth"] -= 1
        if old_int is not None:
            signal.signal(signal.SIGINT, old_int)
        if not _held["depth"] and _held["pending"] is not None:
            signum, _held["pending"] = _held["pending"], None
            signal.raise_signal(signum)


class Outputs:
    """A set of outputs that appear together or not at all.

    ``with Outputs(force) as out: tmp = out.dir(path); tmp2 = out.file(path2)`` gives
    temporaries beside each target; on a clean exit every target is checked (it must not
    exist unless ``force``) and they are committed one after another; if one commit fails,
    the ones before are undone (a replaced target gets its old version back).
    """

    def __init__(self, force: bool = False) -> None:
        self.force = force
        self._items: list[tuple[Path, Path, bool]] = []  # (target, tmp, is_dir)

    def _add(self, target: str | Path, is_dir: bool) -> Path:
        target = Path(target)
        if os.path.lexists(target) and not self.force:
            raise InputError(f"{target} exists; pass --force to replace it")
        if os.path.lexists(target) and target.is_dir() != is_dir:
            raise InputError(f"{target} exists and is not a {'directory' if is_dir else 'file'}")
        check_parents(target)
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            remove_stale_beside(target)
            # each temporary is registered the moment it exists, so that a SIGTERM
            # (Terminated) arriving during the chmod still has it removed on the way out
            # (it was left behind: the fuzz corpus's run SIGTERM while writing)
            if is_dir:
                with signals_deferred():  # created and registered as one step
                    tmp = Path(tempfile.mkdtemp(prefix=_prefix(target), suffix=".tmp",
                                                dir=target.parent))
                    self._items.append((target, tmp, is_dir))
                os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700
            else:
                with signals_deferred():
                    fd, name = tempfile.mkstemp(prefix=_prefix(target), suffix=".tmp",
                                                dir=target.parent)
                    tmp = Path(name)
                    self._items.append((target, tmp, is_dir))
                os.close(fd)
                os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600
        except OSError as exc:
            raise _cannot_write(target, exc) from None
        return tmp

    def dir(self, target: str | Path) -> Path:
        """A temporary folder that becomes ``target`` at the commit."""
        return self._add(target, True)

    def file(self, target: str | Path) -> Path:
        """A temporary file path that becomes ``target`` at the commit."""
        return self._add(target, False)

    def __enter__(self) -> "Outputs":
        return self

    def __exit__(self, kind: type | None, exc: BaseException | None, tb: object) -> None:
        with signals_deferred():  # a signal mid-commit or mid-cleanup left a temporary
            try:
                if kind is None:
                    self._commit()
                elif isinstance(exc, OSError) and self._items:
                    raise _cannot_write(self._items[0][0], exc, self._items[0][1]) from None
            finally:
                for _, tmp, _ in self._items:
                    remove_path(tmp)

    def _commit(self) -> None:
        for target, _, _ in self._items:  # nothing is renamed if one target is taken
            if os.path.lexists(target) and not self.force:
                raise InputError(f"{target} appeared while this command ran (another writer?); "
                                 "nothing was replaced; pass --force to replace it")
        done: list[tuple[Path, Path | None]] = []  # (target, its old version set aside)
        try:
            for target, tmp, _ in self._items:
                done.append((target, _commit_one(target, tmp, self.force)))
        except BaseException as exc:
            for target, old in reversed(done):  # undo: the earlier outputs as they were
                remove_path(target)
                if old is not None:
                    with contextlib.suppress(OSError):
                        os.rename(old, target)
            if isinstance(exc, FileExistsError):
                raise InputError(f"{exc.filename} appeared while this command ran (another "
                                 "writer?); nothing was replaced; pass --force to replace it") from None
            if isinstance(exc, OSError):
                raise _cannot_write(Path(exc.filename or self._items[0][0]), exc) from None
            raise
        for _, old in done:  # the old versions go only once every new one is in place
            if old is not None:
                remove_path(old)


def _commit_one(target: Path, tmp: Path, force: bool) -> Path | None:
    """Put ``tmp`` at ``target``; returns where an old ``target`` was set aside (or None)."""
    old: Path | None = None
    if force and os.path.lexists(target):
        old = target.with_name(f".{target.name}.{os.getpid()}.{os.urandom(4).hex()}.old")
        os.rename(target, old)
    try:
        rename_noreplace(tmp, target)
    except BaseException:
        if old is not None:
            os.rename(old, target)
        raise
    return old


@contextlib.contextmanager
def atomic_dir(target: str | Path, force: bool = False) -> Iterator[Path]:
    """Yield a temporary directory beside ``target``; on success it becomes ``target``.

    An existing ``target`` is an error unless ``force`` (checked on entry and again at the
    rename); with ``force`` it is replaced only after the new content is complete.
    """
    with Outputs(force) as out:
        yield out.dir(target)


@contextlib.contextmanager
def atomic_file(target: str | Path, mode: str = "w", force: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside ``target`` to write; it becomes ``target`` at the end
    (``mode`` is unused by the helper itself; the caller opens the path)."""
    with Outputs(force) as out:
        yield out.file(target)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(target: str | Path, text: str, force: bool = True) -> None:
    """``text`` into ``target`` atomically (UTF-8)."""
    with atomic_file(target, force=force) as tmp:
        tmp.write_text(text, encoding="utf-8")
