"""Run one case and say what happened.

A case runs in a forked child of a process that already imported sumo-pf and warmed numba
(fast: ~0.1-1 s a case) or, when the interpreter's own behaviour is under test (signals,
Ctrl-C during imports), in a fresh ``python -m sumo_pf.cli``. Either way the child has its
own process group, its own TMPDIR and a memory limit, so a segfault, a runaway allocation
or a leaked worker is observed instead of suffered.
"""
from __future__ import annotations

import hashlib
import re
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from tests.fuzz.case import ACCEPT, REFUSE, Case, Plan

ROOT = Path(__file__).resolve().parents[2]
MEMORY_LIMIT = 8 << 30  # address space of a case's process (a 7 TiB allocation must fail fast)
GOOD = {"clean refusal", "correct accept", "clean stop"}
#: worst first: the kind a case is counted under when several apply
ORDER = ["crash", "hang", "destroyed input", "traceback", "internal error", "bad exit code",
         "partial output", "leftovers", "silent wrong acceptance", "wrong output",
         "unclear refusal", "refused valid input", "clean refusal", "correct accept", "clean stop"]


@dataclass
class Outcome:
    case: str
    expect: str
    kind: str
    kinds: list[str]
    rc: list[int]
    stderr: str
    detail: str = ""
    argv: list[str] = field(default_factory=list)
    seconds: float = 0.0


def snapshot(paths: list[Path]) -> dict[str, str]:
    """sha256 of every file under ``paths`` (a missing path is recorded as absent)."""
    out: dict[str, str] = {}
    for p in paths:
        files = [p] if p.is_file() else sorted(q for q in p.rglob("*") if q.is_file()) if p.exists() else []
        if not p.exists():
            out[str(p)] = "absent"
        for f in files:
            out[str(f)] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


def _listing(work: Path) -> set[str]:
    return {str(p) for p in work.rglob("*")} if work.exists() else set()


def _child(plan: Plan, work: Path, tmp: Path, log: Path, n: int) -> None:
    """In the forked child: run sumo-pf's main as ``python -m sumo_pf.cli`` would; never returns."""
    rc = 1
    try:
        os.setpgid(0, 0)
        for fd, name in ((1, "stdout"), (2, "stderr")):
            f = os.open(log / f"{name}.{n}", os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            os.dup2(f, fd)
            os.close(f)
        # the parent's sys.stdout may not be fd 1 (pytest's capture): bind both to the files
        sys.stdout = open(1, "w", closefd=False, buffering=1, errors="backslashreplace")
        sys.stderr = open(2, "w", closefd=False, buffering=1, errors="backslashreplace")
        resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))
        os.environ["TMPDIR"] = str(tmp)
        tempfile.tempdir = None
        os.chdir(work)
        if plan.path is not None:
            sys.path.insert(0, str(plan.path))
        signal.signal(signal.SIGINT, signal.default_int_handler)
        from sumo_pf.cli.app import main
        try:
            rc = main(plan.argv)
        except SystemExit as exc:  # what the interpreter does with an escaped SystemExit
            code = exc.code
            rc = 0 if code is None else code if isinstance(code, int) else 1
            if not isinstance(code, (int, type(None))):
                print(code, file=sys.stderr)
        if rc == 0 and plan.verify is not None and n == 0:
            problem = plan.verify(work)
            if problem:
                (log / "verify").write_text(problem)
    except BaseException:
        traceback.print_exc()
        rc = 1
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(rc & 0xFF)


def _start(plan: Plan, work: Path, tmp: Path, log: Path, n: int) -> int:
    if plan.mode == "subprocess":
        env = dict(os.environ, TMPDIR=str(tmp), OMP_NUM_THREADS="1",
                   PYTHONPATH=os.pathsep.join(str(p) for p in (plan.path, ROOT) if p))
        with open(log / f"stdout.{n}", "wb") as out, open(log / f"stderr.{n}", "wb") as err:
            proc = subprocess.Popen([sys.executable, "-m", "sumo_pf.cli", *plan.argv], cwd=work,
                                    env=env, stdout=out, stderr=err, start_new_session=True,
                                    preexec_fn=lambda: resource.setrlimit(
                                        resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT)))
        return proc.pid
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:
        _child(plan, work, tmp, log, n)
    return pid


def _wait(pids: list[int], plan: Plan, t0: float, work: Path) -> tuple[list[int], bool]:
    """Exit codes (negative = killed by that signal); whether the timeout hit."""
    rcs: dict[int, int] = {}
    sent, hung = False, False
    while len(rcs) < len(pids):
        for pid in pids:
            if pid in rcs:
                continue
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                rcs[pid] = -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)
        elapsed = time.monotonic() - t0
        due = (next(work.glob(plan.when), None) is not None) if plan.when else elapsed >= plan.signal[1] if plan.signal else False
        if plan.signal and not sent and due:
            sent = True
            for pid in pids:
                if pid not in rcs:
                    with _quiet():
                        (os.killpg if plan.signal[2] else os.kill)(pid, plan.signal[0])
        if elapsed > plan.timeout and not hung:
            hung = True
            for pid in pids:
                with _quiet():
                    os.killpg(pid, signal.SIGKILL)
        time.sleep(0.002 if plan.when else 0.01)
    return [rcs[p] for p in pids], hung


class _quiet:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc) -> bool:
        return exc[0] is not None and issubclass(exc[0], ProcessLookupError)


def orphans(pgids: list[int]) -> list[int]:
    """Live processes still in the case's process groups (workers that outlived their parent)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z" and int(fields[2]) in pgids:
            found.append(int(stat.parent.name))
    return found


def run_case(case: Case, root: Path) -> Outcome:
    """Build ``case`` in ``root/<case id>``, run it, judge it; the folder is removed after
    a good outcome and kept (to reproduce) after a bad one."""
    base = root / re.sub(r"[^A-Za-z0-9._-]+", "_", case.id.replace("/", "__"))
    shutil.rmtree(base, ignore_errors=True)
    work, tmp, log = base / "work", base / "tmp", base / "log"
    for d in (work / "out", tmp, log):
        d.mkdir(parents=True)
    t0 = time.monotonic()
    try:
        plan = case.build(work)
    except Exception as exc:  # a bug of the corpus, not of sumo-pf: visible, never hidden
        return Outcome(case.id, case.expect, "corpus error", ["corpus error"], [], "",
                       f"{type(exc).__name__}: {exc}")
    protected = snapshot(plan.inputs)
    before = _listing(work)
    pids = [_start(plan, work, tmp, log, n) for n in range(plan.parallel)]
    rcs, hung = _wait(pids, plan, time.monotonic(), work)
    if plan.signal or any(a == "bench" for a in plan.argv[:1]):
        time.sleep(1.0)  # let leaked workers show
    left = orphans(pids)
    for pid in left:
        with _quiet():
            os.kill(pid, signal.SIGKILL)
    errs = [(log / f"stderr.{n}").read_text(errors="replace") for n in range(plan.parallel)]
    verify = (log / "verify").read_text() if (log / "verify").exists() else ""
    kinds, detail = judge(case, plan, rcs, hung, errs, verify, protected, before, work, tmp, left)
    kind = min(kinds, key=ORDER.index)
    rel = [a.replace(f"{work}{os.sep}", "") for a in plan.argv]  # as typed inside the case folder
    out = Outcome(case.id, case.expect, kind, sorted(set(kinds), key=ORDER.index), rcs,
                  "".join(errs)[-2000:], detail.replace(f"{work}{os.sep}", ""), rel, time.monotonic() - t0)
    if kind in GOOD:
        _rmtree(base)
    return out


def _rmtree(path: Path) -> None:
    for p in [path, *path.rglob("*")]:  # read-only folders of the output cases
        with _quiet():
            if p.is_dir() and not p.is_symlink():
                os.chmod(p, 0o755)
    shutil.rmtree(path, ignore_errors=True)


#: command -> the files its --out folder holds when the command finished (a folder output
#: committed by one rename holds all of them; one killed while writing in place would not)
WHOLE: dict[str, tuple[str, ...]] = {
    "run": ("metrics.json", "trajectories.parquet", "fcd.xml", "run.log", "timings.json"),
    "convert": ("scenario.json", "tracks.parquet", "scenario.sumocfg", "scenario.fcd.xml"),
    "bench": ("REPORT.md",),
}


def _whole(out: Path, command: str) -> bool:
    """Is ``out`` a finished output of ``command`` (a file: it exists, files are renamed
    into place whole; a folder: every file of :data:`WHOLE`, no temporary inside)?"""
    if not out.exists():
        return False
    if out.is_file():
        return True
    names = {p.name for p in out.iterdir()}
    return set(WHOLE.get(command, ("\0",))) <= names and not any(".tmp" in n for n in names)


def _message_lines(err: str) -> list[str]:
    """stderr without argparse's usage block (``usage:`` and its indented continuation)."""
    return [l for l in err.splitlines() if l.strip() and not l.startswith(("usage:", " "))]


def judge(case: Case, plan: Plan, rcs: list[int], hung: bool, errs: list[str], verify: str,
          protected: dict[str, str], before: set[str], work: Path, tmp: Path,
          left: list[int]) -> tuple[list[str], str]:
    """Every kind that applies, and a one-line detail for the reproducer."""
    kinds: list[str] = []
    sent = plan.signal[0] if plan.signal else None
    err = "".join(errs)
    if hung:
        kinds.append("hang")
    if any(rc < 0 and -rc != sent for rc in rcs) and not hung:  # our SIGKILL is no crash
        kinds.append("crash")
    if "Traceback (most recent call last)" in err:
        kinds.append("traceback")
    if "internal error" in err:
        kinds.append("internal error")
    changed = [p for p, h in snapshot([Path(p) for p in protected]).items() if protected.get(p) != h]
    changed += [p for p in protected if p not in snapshot([Path(p) for p in protected])]
    if changed:
        kinds.append("destroyed input")
    new = sorted(_listing(work) - before)
    outs = [str(p) for p in plan.outputs]
    made = [p for p in new if any(p == o or p.startswith(o + os.sep) for o in outs)]
    hidden = [p for p in new if Path(p).name.startswith(".") and (".tmp" in p or ".old." in p)]
    stray = hidden + [str(p) for p in tmp.iterdir()] + [f"pid {p}" for p in left]
    ok_rc = [rc for rc in rcs if rc == 0]
    lines = [_message_lines(e) for e in errs]
    if case.expect == REFUSE:
        if plan.parallel == 1 or len(ok_rc) != 1:
            stray += [p for p in new if p not in made and p not in hidden]
            if made and not ok_rc:
                kinds.append("partial output")
        if len(ok_rc) == len(rcs):
            kinds.append("silent wrong acceptance")
        for rc, ls in zip(rcs, lines):
            if rc == 2:
                named = not plan.names or any(n in ls[0] for n in plan.names) if len(ls) == 1 else False
                kinds.append("clean refusal" if named else "unclear refusal")
            elif rc not in (0,) and rc > 0 and "internal error" not in err:
                kinds.append("bad exit code")
    elif case.expect == ACCEPT:
        if all(rc == 0 for rc in rcs):
            missing = [o for o in outs if not Path(o).exists()]
            kinds.append("partial output" if missing else "wrong output" if verify else "correct accept")
        elif all(rc == 2 for rc in rcs):
            kinds.append("refused valid input")
        else:
            kinds.append("bad exit code")
    else:  # STOP: killed or stopped, nothing half-done
        if any(rc == 0 for rc in rcs):
            kinds.append("correct accept" if all(Path(o).exists() for o in outs) else "partial output")
        elif made:
            # the signal may land after the final rename, before the exit: every output
            # whole (each file a finished command writes) is a finished run, not a partial one
            whole = all(_whole(Path(o), plan.argv[0]) for o in outs)
            kinds.append("correct accept" if whole else "partial output")
        for rc, ls in zip(rcs, lines):
            if rc == 130 and len(ls) > 1:
                kinds.append("unclear refusal")
            elif rc not in (0, 130, 143, -sent if sent else 0) and rc > 0:
                kinds.append("bad exit code")
        kinds.append("clean stop")
    if stray:
        kinds.append("leftovers")
    detail = "; ".join(filter(None, [
        f"exit {rcs}", verify[:200], f"changed {[Path(p).name for p in changed][:3]}" if changed else "",
        f"left {[Path(p).name for p in stray][:3]}" if stray else "",
        (lines[0][-1][:240] if lines and lines[0] else "")]))
    return kinds, detail
