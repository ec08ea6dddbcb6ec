"""Cost per simulation step of live estimation against the bare stepping with the same
getters (``sumo-pf live``'s reading of every watched vehicle's state and leader).

A netgenerate road (5 lanes, 20 km) is filled at t = 0 with V vehicles (20 and 500),
spaced 30 m per lane, all watched. Per configuration, in one process and one run,
alternating (bare, live, bare, live, ...) so both see the same machine load:

* ``bare``: ``simulationStep()`` + the FrameReader getters, nothing else;
* ``live``: the same + ``LiveEstimator.feed`` (the online filter) in the same process;
* ``live, 2 processes``: ``sumo-pf live``'s own arrangement (SUMO in an isolated child
  streaming frames, the filter in the parent): wall time of a run to WARM + STEPS steps
  minus one to WARM steps, per step (one round, after the alternating ones).

Steps 0..WARM-1 (insertion, numba loading, each vehicle's warm-up) are not timed; the median of REPEAT rounds
is printed. Run: ``PYTHONPATH=. python tools/perf_live.py [--particles 500,100,20]``.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import machine  # noqa: E402

WARM = 60  # > a vehicle's 4 s warm-up (its buffered steps are filtered then)
STEPS = 200
REPEAT = 3


def make_study(folder: Path, n: int, lanes: int = 5, length: float = 20000.0) -> Path:
    from sumo_pf.sumo.live import write_demo_study

    cfg = write_demo_study(folder, vehicles=1, lanes=lanes, length=length, depart_until=1.0)
    rows = []
    for i in range(n):
        lane, k = i % lanes, i // lanes
        rows.append(f'  <vehicle id="v{i}" type="car" route="r" depart="0" departLane="{lane}" '
                    f'departPos="{20.0 + 30.0 * k:.1f}" departSpeed="0"/>')
    rou = (folder / "study.rou.xml").read_text()
    head = rou.split('  <flow')[0]
    (folder / "study.rou.xml").write_text(head + "\n".join(rows) + "\n</routes>\n")
    return cfg


def timed_run(cfg: Path, n_particles: int | None) -> tuple[float, int]:
    """Seconds per step over STEPS steps after WARM (libsumo in this process)."""
    import libsumo

    from sumo_pf.estimation.config import default_config
    from sumo_pf.evaluation.live import LiveEstimator
    from sumo_pf.sumo.live import FrameReader, sumo_command

    libsumo.start(sumo_command(str(cfg)))
    try:
        reader = FrameReader(libsumo)
        live = (LiveEstimator(None, default_config(n_particles=n_particles), dt=0.1)
                if n_particles else None)
        for k in range(WARM + STEPS):
            if k == WARM:
                t0 = time.perf_counter()
            libsumo.simulationStep()
            fr = reader.read()
            if live is not None:
                live.feed(fr)
        dt = (time.perf_counter() - t0) / STEPS
        return dt, len(fr.ids)
    finally:
        libsumo.close()


def child_run(cfg: Path, n_particles: int) -> float:
    """Wall seconds per step of run_live (two processes): a run to WARM + STEPS steps minus
    a run to WARM steps, over STEPS (start-up and warm-up cancel)."""
    from sumo_pf.estimation.config import default_config
    from sumo_pf.evaluation.live import run_live

    wall = []
    for steps in (WARM, WARM + STEPS):
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            run_live(cfg, out, every=1e9, end=steps * 0.1, config=default_config(n_particles=n_particles))
            wall.append(time.perf_counter() - t0)
    return (wall[1] - wall[0]) / STEPS


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", default="500,100,20")
    ap.add_argument("--vehicles", default="20,500")
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    print(f"machine: {machine.describe()} (shared; load average {os.getloadavg()[0]:.1f})")
    print(f"{STEPS} timed steps after {WARM}, dt 0.1 s, median of {REPEAT} alternating rounds")
    print("| watched | particles | bare ms/step | live ms/step | live / bare | 2 processes ms/step | 2 proc / bare |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    with tempfile.TemporaryDirectory() as tmp:
        for n in (int(x) for x in args.vehicles.split(",")):
            cfg = make_study(Path(tmp) / f"v{n}", n)
            timed_run(cfg, 20)  # numba's caches and SUMO's files warm
            for p in (int(x) for x in args.particles.split(",")):
                bare, live = [], []
                for _ in range(REPEAT):
                    b, seen = timed_run(cfg, None)
                    bare.append(b)
                    live.append(timed_run(cfg, p)[0])
                two = child_run(cfg, p)
                mb, ml = statistics.median(bare), statistics.median(live)
                print(f"| {seen} | {p} | {1e3 * mb:.2f} | {1e3 * ml:.2f} | {ml / mb:.2f}x | "
                      f"{1e3 * two:.2f} | {two / mb:.2f}x |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
