"""Whole recordings at scale: ``sumo-pf convert``, ``estimate`` (every driver, the whole
recording), ``replay`` and an all-simulated run on synthetic 15- and 45-minute, 5-lane NGSIM
recordings written by ``sumo-pf synth`` (~2,000 / ~6,000 vehicles, ~1.1 M / ~3.3 M rows).
Goals (issue 13): 15 minutes convert + estimate < 60 s wall on 2 cores, 45 minutes < 3
minutes, both < 2 GiB peak; replay and an all-simulated run of the whole 15 minutes < 5
minutes each.

Each command runs as its own process, as a user runs it; its wall time, CPU time and
peak RSS (``os.wait4``: the command's process and the children it waited for, e.g. the
SUMO child of ``replay``; the LARGEST single process, not their sum) are printed, with the
peak of the summed PSS of the whole process tree (sampled from /proc every 0.1 s: the
memory of ``estimate --workers N``'s N forked workers plus their parent, shared pages
counted once) with the CPU (tools/machine.py) and the load
average before and after (the machine may be shared: the figures are as measured).

"all-sim" is plain SUMO running the scenario's own rou.xml + vTypes (``sumo -n -a -r``:
every vehicle departs at its recorded entry state and is driven by SUMO's IDM for the rest
of the recording) with the options of every sumo-pf simulation
(:func:`sumo_pf.sumo.session.base_options`), once with the sublane model at the lateral
resolution the closed loop uses (0.1 m) and once without it: the whole recording
all-simulated, which ``sumo-pf run --others idm`` cannot be (its targets must be present
over the whole run window, and no vehicle is present for 15 minutes).

The recordings are generated once into ``--work`` (default /tmp/sumo-pf-scale; never into
the repository) and reused while their settings are unchanged.
``--workers 1,2`` runs ``estimate --workers N`` once per N (same drivers table, checked).
``--rows`` picks the rows to run (``convert15,estimate15,replay15,allsim15`` and the same
with 45; default: all but replay45 and allsim45, about 10 minutes on an idle 2-core machine
once the recordings exist; the two 45-minute SUMO rows add about 15). Every output's sha256 is printed (``--sha256``), and ``--reference GITREF`` converts
and estimates the first recording again with the code of that commit (``git archive`` into
``--work``) and says, per output file, whether the bytes are identical.
Usage: ``python tools/perf_scale.py [--work DIR] [--rows convert15,estimate15,...]
[--seed 7] [--workers 2] [--reference HEAD~1]``
(tools/perf_scale.txt: the run it names, with the load average it ran at: on a shared
machine wall times are the load's; CPU times and memory are the figures to compare)
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import describe  # noqa: E402  (tools/machine.py)

ROOT = Path(__file__).resolve().parents[1]
#: ~2,000 vehicles and ~1.1 M rows per 15 minutes: 5 lanes x 1600 veh/h, 1300 m recorded
SYNTH = ["--lanes", "5", "--length", "1300", "--flow", "1600"]
SUMO = Path(sys.executable).with_name("sumo")


def _tree_pss_mib(pid: int) -> float:
    """Summed PSS (MiB) of ``pid`` and its descendants, from /proc (0 where unreadable)."""
    total, todo = 0.0, [pid]
    while todo:
        p = todo.pop()
        try:
            for ln in Path(f"/proc/{p}/smaps_rollup").read_text().splitlines():
                if ln.startswith("Pss:"):
                    total += int(ln.split()[1]) / 1024
                    break
            todo += [int(c) for c in Path(f"/proc/{p}/task/{p}/children").read_text().split()]
        except (OSError, ValueError):
            continue
    return total


def _sample_peak(pid: int, stop: threading.Event, out: list[float]) -> None:
    while not stop.wait(0.1):
        out[0] = max(out[0], _tree_pss_mib(pid))


def run(label: str, args: list[str], cmd: list[str] | None = None, root: Path = ROOT,
        quiet: bool = False) -> dict[str, float]:
    """Run ``sumo-pf ARGS`` (or ``cmd``) in a fresh process with the code of ``root``;
    wall s, CPU s, peak RSS MiB."""
    env = {**os.environ, "PYTHONPATH": str(root), "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd or [sys.executable, "-m", "sumo_pf.cli", *args], cwd=root, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    peak, stop = [0.0], threading.Event()
    sampler = threading.Thread(target=_sample_peak, args=(proc.pid, stop, peak), daemon=True)
    sampler.start()
    out = proc.stdout.read() if proc.stdout else ""
    stop.set()
    sampler.join()
    _, status, ru = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{label} failed ({proc.returncode}):\n{out[-3000:]}")
    res = {"wall_s": wall, "cpu_s": ru.ru_utime + ru.ru_stime, "peak_mib": ru.ru_maxrss / 1024,
           "tree_pss_mib": peak[0], "load_before": load0, "load_after": os.getloadavg()[0]}
    if quiet:
        return res
    print(f"{label:<16} wall {wall:7.1f} s  cpu {res['cpu_s']:7.1f} s  peak RSS {res['peak_mib']:6.0f} MiB  "
          f"tree PSS {peak[0]:6.0f} MiB  "
          f"load {load0:.1f} -> {res['load_after']:.1f}", flush=True)
    last = [ln for ln in out.strip().splitlines() if ln.strip() and "note:" not in ln][-1:] or [""]
    print(f"{'':<16} {last[0][:160]}", flush=True)
    return res


def recording(w: Path, minutes: int, seed: str) -> tuple[Path, str]:
    """The synthetic recording of ``minutes`` (generated once per settings)."""
    rec, truth, stamp = w / f"rec{minutes}.txt", w / f"truth{minutes}.csv", w / f"settings{minutes}.txt"
    settings = " ".join([*SYNTH, "--duration", str(60 * minutes), "--seed", seed])
    if not rec.exists() or not stamp.exists() or stamp.read_text() != settings:
        run(f"synth {minutes} min", ["synth", "--out", str(rec), "--truth", str(truth), "--force",
                                     *settings.split()])
        stamp.write_text(settings)
    n_rows = sum(1 for _ in rec.open())
    n_veh = sum(1 for ln in truth.open() if not ln.startswith("#")) - 1
    print(f"# {minutes} min: sumo-pf synth {settings}: {n_rows} rows, {n_veh} vehicles, "
          f"{rec.stat().st_size / 2**20:.0f} MiB", flush=True)
    return rec, settings


def all_sim(sc: Path, lateral: float | None) -> list[str]:
    """Plain SUMO on the scenario's rou.xml: every vehicle from its recorded entry, SUMO's
    IDM, sumo-pf's options (see the module doc)."""
    from sumo_pf.sumo.session import base_options

    m = json.loads((sc / "scenario.json").read_text())
    f = m["files"]
    end = (m["frames"][1] - m["frames"][0] + 1) * m["dt"]
    return [str(SUMO), "-n", str(sc / f["net"]), "-a", str(sc / f["vtypes"]), "-r", str(sc / f["rou"]),
            "--end", f"{end:.3f}", "--no-warnings", "true", *base_options(m["dt"], 42, lateral)]


ROWS = ("convert", "estimate", "replay", "allsim")
#: issue 13.4: wall-time goals (s) on 2 cores; peak memory < 2 GiB for convert + estimate
GOALS = {15: 60.0, 45: 180.0}
REPLAY_GOAL = 300.0


def goals(done: dict[tuple[str, int], dict[str, float]]) -> None:
    """The goal lines: convert + estimate (wall, CPU, largest tree PSS) and replay / all-sim."""
    for minutes, goal in GOALS.items():
        parts = [done.get((k, minutes)) for k in ("convert", "estimate")]
        if all(parts):
            wall = sum(p["wall_s"] for p in parts)
            cpu = sum(p["cpu_s"] for p in parts)
            pss = max(p["tree_pss_mib"] for p in parts)
            print(f"# goal {minutes} min convert + estimate: wall {wall:.1f} s (goal < {goal:.0f} s: "
                  f"{'met' if wall < goal else 'NOT met'} at this load), CPU {cpu:.1f} s, peak tree "
                  f"PSS {pss:.0f} MiB (goal < 2048: {'met' if pss < 2048 else 'NOT met'})", flush=True)
        for k in ("replay", "allsim"):
            r = done.get((k, minutes))
            if r and minutes == 15:
                print(f"# goal {minutes} min {k}: wall {r['wall_s']:.1f} s, CPU {r['cpu_s']:.1f} s "
                      f"(goal < {REPLAY_GOAL:.0f} s: {'met' if r['wall_s'] < REPLAY_GOAL else 'NOT met'} "
                      "at this load)", flush=True)


def sha256(path: Path) -> dict[str, str]:
    """name -> sha256 of a file, or of every file of a folder."""
    files = sorted(path.iterdir()) if path.is_dir() else [path]
    out = {}
    for f in files:
        with f.open("rb") as fh:
            out[f.name] = hashlib.file_digest(fh, "sha256").hexdigest()
    return out


def print_sha(label: str, path: Path) -> None:
    for name, digest in sha256(path).items():
        print(f"{'':<16} sha256 {digest[:16]}  {name}", flush=True)


def reference_code(w: Path, ref: str) -> tuple[Path, str]:
    """The code of commit ``ref`` (git archive) under ``w``; its full hash."""
    full = subprocess.run(["git", "rev-parse", ref], cwd=ROOT, check=True, capture_output=True,
                          text=True).stdout.strip()
    tree = w / f"code-{full[:12]}"
    if not (tree / "sumo_pf").is_dir():
        tree.mkdir(parents=True, exist_ok=True)
        arc = subprocess.run(["git", "archive", full], cwd=ROOT, check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(tree)], input=arc, check=True)
    return tree, full


def compare(label: str, ours: Path, theirs: Path) -> bool:
    a, b = sha256(ours), sha256(theirs)
    same = a == b
    diff = sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))
    print(f"# {label}: {'identical bytes' if same else 'DIFFERENT: ' + ', '.join(diff)} "
          f"({len(a)} file(s))", flush=True)
    return same


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/sumo-pf-scale"))
    ap.add_argument("--seed", default="7")
    ap.add_argument("--rows", default="convert15,estimate15,replay15,allsim15,convert45,estimate45",
                    help="comma-separated rows to run: convert, estimate, replay, allsim followed "
                         "by the recording's minutes (15, 45); estimate, replay and allsim need "
                         "the scenario of convert (run before, or earlier with the same --work)")
    ap.add_argument("--estimate-args", default="", help="extra flags for estimate")
    ap.add_argument("--workers", default="2", help="comma-separated: estimate --workers N, each N")
    ap.add_argument("--sha256", action="store_true", help="print every output file's sha256")
    ap.add_argument("--reference", metavar="GITREF", default=None,
                    help="also convert and estimate the first recording of --rows with this "
                         "commit's code and compare every output's bytes")
    args = ap.parse_args()
    w = args.work
    w.mkdir(parents=True, exist_ok=True)
    rows: list[tuple[str, int]] = []
    for item in filter(None, (x.strip() for x in args.rows.split(","))):
        kind, minutes = item.rstrip("0123456789"), item[len(item.rstrip("0123456789")):]
        if kind not in ROWS or not minutes:
            raise SystemExit(f"--rows: {item!r} is not one of {', '.join(ROWS)} + minutes")
        rows.append((kind, int(minutes)))
    load0 = os.getloadavg()
    print("# $ python tools/perf_scale.py " + " ".join(sys.argv[1:]), flush=True)
    print(f"# tools/perf_scale.py on {describe()}, {os.cpu_count()} CPUs, "
          f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}, "
          f"load average {load0[0]:.1f} {load0[1]:.1f} {load0[2]:.1f} at the start", flush=True)
    seen: dict[int, Path] = {}
    done: dict[tuple[str, int], dict[str, float]] = {}
    for kind, minutes in rows:
        if minutes not in seen:
            seen[minutes], _ = recording(w, minutes, args.seed)
        rec, sc = seen[minutes], w / f"sc{minutes}"
        if kind == "convert":
            done[kind, minutes] = run(f"convert {minutes}", ["convert", str(rec), "--out", str(sc), "--force"])
            if args.sha256:
                print_sha("convert", sc)
        elif kind == "estimate":
            tables = []
            for n in [int(x) for x in args.workers.split(",")]:
                out = w / f"drivers{minutes}-w{n}.csv"
                done[kind, minutes] = run(f"estimate {minutes} -w{n}", ["estimate", "--scenario", str(sc), "--out", str(out),
                                                  "--force", "--workers", str(n),
                                                  *args.estimate_args.split()])
                tables.append(out.read_bytes())
                if args.sha256:
                    print_sha("estimate", out)
            if len(tables) > 1:
                print(f"# drivers tables of --workers {args.workers}: "
                      f"{'identical' if all(t == tables[0] for t in tables) else 'DIFFERENT'}")
        elif kind == "replay":
            done[kind, minutes] = run(f"replay {minutes}", ["replay", "--scenario", str(sc)])
        else:
            for lateral in (0.1, None):
                tag = "sublane 0.1" if lateral else "no sublane"
                res = run(f"all-sim {minutes}", [], cmd=all_sim(sc, lateral))
                done.setdefault((kind, minutes), res)  # the sublane run: the closed loop's
                print(f"{'':<16} (plain SUMO, rou.xml, {tag})", flush=True)
    if args.reference and rows:
        minutes = rows[0][1]
        tree, full = reference_code(w, args.reference)
        rsc, rdr = w / f"ref-sc{minutes}", w / f"ref-drivers{minutes}.csv"
        print(f"# reference: the code of {args.reference} = {full[:12]} on the {minutes}-minute "
              f"recording (convert, estimate --workers {args.workers.split(',')[0]})", flush=True)
        run("ref convert", ["convert", str(seen[minutes]), "--out", str(rsc), "--force"], root=tree)
        compare(f"convert {minutes} vs {full[:12]}", w / f"sc{minutes}", rsc)
        if ("estimate", minutes) in rows:
            run("ref estimate", ["estimate", "--scenario", str(rsc), "--out", str(rdr), "--force",
                                 "--workers", args.workers.split(",")[0], *args.estimate_args.split()],
                root=tree)
            compare(f"estimate {minutes} vs {full[:12]}",
                    w / f"drivers{minutes}-w{args.workers.split(',')[0]}.csv", rdr)
    goals(done)
    load1 = os.getloadavg()
    print(f"# load average {load1[0]:.1f} {load1[1]:.1f} {load1[2]:.1f} at the end", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
