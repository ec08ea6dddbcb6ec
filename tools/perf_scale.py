"""Whole recordings at scale: ``sumo-pf convert``, ``estimate`` (every driver, the whole
recording) and ``replay`` on a synthetic 15-minute, 5-lane NGSIM recording written by
``sumo-pf synth`` (~2,000 vehicles, ~1.2 M rows). Goals (issue 13): convert + estimate
< 60 s wall on 2 cores and < 2 GiB peak; replay of the whole 15 minutes < 5 minutes.

Each command runs as its own process, as a user runs it; its wall time, CPU time and
peak RSS (``os.wait4``: the command's process and the children it waited for, e.g. the
SUMO child of ``replay``; the LARGEST single process, not their sum) are printed, with the
peak of the summed PSS of the whole process tree (sampled from /proc every 0.1 s: the
memory of ``estimate --workers N``'s N forked workers plus their parent, shared pages
counted once) with the CPU (tools/machine.py) and the load
average before and after (the machine may be shared: the figures are as measured).

The recording is generated once into ``--work`` (default /tmp/sumo-pf-scale; never into
the repository) and reused while its settings are unchanged.
``--workers 1,2`` runs ``estimate --workers N`` once per N (same drivers table, checked).
Usage: ``python tools/perf_scale.py [--work DIR] [--skip replay] [--seed 7] [--workers 1,2]``
(tools/perf_scale.txt: ``--skip replay --workers 1,2 > tools/perf_scale.txt``)
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import describe  # noqa: E402  (tools/machine.py)

ROOT = Path(__file__).resolve().parents[1]
#: ~2,000 vehicles and ~1.2 M rows: 5 lanes x 1600 veh/h x 15 min, 1300 m recorded
SYNTH = ["--lanes", "5", "--length", "1300", "--duration", "900", "--flow", "1600"]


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


def run(label: str, args: list[str]) -> dict[str, float]:
    """Run ``sumo-pf ARGS`` in a fresh interpreter; wall s, CPU s, peak RSS MiB."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "sumo_pf.cli", *args], cwd=ROOT, env=env,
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
        raise SystemExit(f"{label} failed ({proc.returncode}):\n{out}")
    res = {"wall_s": wall, "cpu_s": ru.ru_utime + ru.ru_stime, "peak_mib": ru.ru_maxrss / 1024,
           "tree_pss_mib": peak[0], "load_before": load0, "load_after": os.getloadavg()[0]}
    print(f"{label:<12} wall {wall:7.1f} s  cpu {res['cpu_s']:7.1f} s  peak RSS {res['peak_mib']:7.0f} MiB  "
          f"tree PSS {peak[0]:6.0f} MiB  "
          f"load {load0:.1f} -> {res['load_after']:.1f}", flush=True)
    last = [ln for ln in out.strip().splitlines() if ln.strip()][-1:] or [""]
    print(f"{'':<12} {last[0][:160]}", flush=True)
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/sumo-pf-scale"))
    ap.add_argument("--seed", default="7")
    ap.add_argument("--skip", default="", help="comma-separated: convert, estimate, replay")
    ap.add_argument("--estimate-args", default="", help="extra flags for estimate")
    ap.add_argument("--workers", default="1", help="comma-separated: estimate --workers N, each N")
    args = ap.parse_args()
    skip = set(filter(None, args.skip.split(",")))
    w = args.work
    w.mkdir(parents=True, exist_ok=True)
    rec, truth, stamp = w / "rec15.txt", w / "truth15.csv", w / "settings.txt"
    settings = " ".join([*SYNTH, "--seed", args.seed])
    print(f"# tools/perf_scale.py on {describe()}, {os.cpu_count()} CPUs, "
          f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}")
    if not rec.exists() or not stamp.exists() or stamp.read_text() != settings:
        run("synth", ["synth", "--out", str(rec), "--truth", str(truth), "--force", *settings.split()])
        stamp.write_text(settings)
    n_rows = sum(1 for _ in rec.open())
    n_veh = sum(1 for ln in truth.open() if not ln.startswith("#")) - 1
    print(f"# recording: sumo-pf synth {settings}: {n_rows} rows, {n_veh} vehicles, "
          f"{rec.stat().st_size / 2**20:.0f} MiB")
    sc = w / "sc"
    if "convert" not in skip:
        run("convert", ["convert", str(rec), "--out", str(sc), "--force"])
    if "estimate" not in skip:
        tables = []
        for n in [int(x) for x in args.workers.split(",")]:
            out = w / f"drivers-w{n}.csv"
            run(f"estimate -w{n}", ["estimate", "--scenario", str(sc), "--out", str(out), "--force",
                                    "--workers", str(n), *args.estimate_args.split()])
            tables.append(out.read_bytes())
        if len(tables) > 1:
            print(f"# drivers tables of --workers {args.workers}: "
                  f"{'identical' if all(t == tables[0] for t in tables) else 'DIFFERENT'}")
    if "replay" not in skip:
        run("replay", ["replay", "--scenario", str(sc)])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
