"""Cost per simulation step of live estimation against the bare stepping with the same
getters (``sumo-pf live``'s reading of every watched vehicle's state and leader).

A netgenerate road (5 lanes, 20 km) is filled at t = 0 with V vehicles (20 and 500),
spaced 30 m per lane, all watched. Per configuration, in one process and one run,
alternating (bare, live, bare, live, ...) so both see the same machine load:

* ``bare``: ``simulationStep()`` + the FrameReader getters, nothing else;
* ``live, one thread``: the same + ``LiveEstimator.feed`` (the online filter) in the same
  thread (``background=False``);
* ``live, worker thread``: the same with the filter in LiveEstimator's worker thread
  (``background=True``, the default): the update of step k beside SUMO's step k + 1;
* ``live, 2 processes``: ``sumo-pf live``'s own arrangement (SUMO in an isolated child
  streaming frames, the filter in the parent): wall time of a run to WARM + STEPS steps
  minus one to WARM steps, per step (one round, after the alternating ones).

Steps 0..WARM-1 (insertion, numba loading, each vehicle's warm-up) are not timed; the median of REPEAT rounds
is printed, wall and CPU time per step (the wall is what a user waits for; on a machine
shared with other jobs it is inflated, the CPU time much less). The last column is the
filter's own CPU time (one thread minus bare) per vehicle and particle. The last line: does
libsumo's simulationStep release the GIL (:func:`gil_probe`).
Run: ``PYTHONPATH=. python tools/perf_live.py [--particles 500,100] [--vehicles 20,500]``.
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


def timed_run(cfg: Path, n_particles: int | None, background: bool = False) -> tuple[float, float, int]:
    """Wall and CPU seconds per step over STEPS steps after WARM (libsumo in this process;
    CPU = all of this process's threads); ``background``: the filter in LiveEstimator's
    worker thread (the clock stops once it has applied the last frame)."""
    import libsumo

    from sumo_pf.estimation.config import default_config
    from sumo_pf.evaluation.live import LiveEstimator
    from sumo_pf.sumo.live import FrameReader, sumo_command

    libsumo.start(sumo_command(str(cfg)))
    try:
        reader = FrameReader(libsumo)
        live = (LiveEstimator(None, default_config(n_particles=n_particles), dt=0.1, background=background)
                if n_particles else None)
        for k in range(WARM + STEPS):
            if k == WARM:
                if live is not None:
                    live.sync()
                t0, c0 = time.perf_counter(), time.process_time()
            libsumo.simulationStep()
            fr = reader.read()
            if live is not None:
                live.feed(fr)
        if live is not None:
            live.sync()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        return wall / STEPS, cpu / STEPS, len(fr.ids)
    finally:
        libsumo.close()


def child_run(cfg: Path, n_particles: int) -> tuple[float, float]:
    """Wall and CPU seconds per step of run_live (two processes; CPU: this process and its
    reaped children, so the SUMO child's share may be missing): a run to
    WARM + STEPS steps minus a run to WARM steps, over STEPS (start-up and warm-up cancel)."""
    import resource

    from sumo_pf.estimation.config import default_config
    from sumo_pf.evaluation.live import run_live

    wall, cpu = [], []
    for steps in (WARM, WARM + STEPS):
        with tempfile.TemporaryDirectory() as out:
            ch = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0, c0 = time.perf_counter(), time.process_time() + ch.ru_utime + ch.ru_stime
            run_live(cfg, out, every=1e9, end=steps * 0.1, config=default_config(n_particles=n_particles))
            ch = resource.getrusage(resource.RUSAGE_CHILDREN)
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() + ch.ru_utime + ch.ru_stime - c0)
    return (wall[1] - wall[0]) / STEPS, (cpu[1] - cpu[0]) / STEPS


def gil_probe(cfg: Path, steps: int = 100) -> str:
    """Does libsumo's simulationStep release the GIL? A pure-Python thread counts while the
    main thread (a) sleeps, (b) runs simulationStep, for the same wall time: counts per
    second in (b) near 0 = the GIL is held. And a numba ``nogil`` kernel spinning in a
    thread during (b): the work it gets done per second against alone (overlap)."""
    import threading

    import libsumo
    import numba

    @numba.njit(nogil=True, cache=False)
    def spin(n: int) -> float:
        x = 0.0
        for i in range(n):
            x = x * 0.999999 + 1.0
        return x

    spin(10)
    libsumo.start(sumo_command_of(cfg))
    try:
        for _ in range(WARM):
            libsumo.simulationStep()
        count, stop = [0], [False]

        def py_counter() -> None:
            while not stop[0]:
                count[0] += 1

        def counted(body) -> tuple[float, int]:
            stop[0], count[0] = False, 0
            th = threading.Thread(target=py_counter)
            th.start()
            t0 = time.perf_counter()
            body()
            dt = time.perf_counter() - t0
            stop[0] = True
            th.join()
            return dt, count[0]

        t_step, n_step = counted(lambda: [libsumo.simulationStep() for _ in range(steps)])
        t_sleep, n_sleep = counted(lambda: time.sleep(t_step))
        chunk = 2_000_000
        done = [0]

        def nb_spinner() -> None:
            while not stop[0]:
                spin(chunk)
                done[0] += 1

        t0 = time.perf_counter()
        for _ in range(20):
            spin(chunk)
        alone = 20 / (time.perf_counter() - t0)
        stop[0], done[0] = False, 0
        th = threading.Thread(target=nb_spinner)
        th.start()
        t0 = time.perf_counter()
        for _ in range(steps):
            libsumo.simulationStep()
        during = done[0] / (time.perf_counter() - t0)
        stop[0] = True
        th.join()
    finally:
        libsumo.close()
    so = Path(sys.modules["libsumo._libsumo"].__file__)
    # a SWIG module built without -threads never calls PyEval_SaveThread (the GIL stays held)
    saves = b"PyEval_SaveThread" in so.read_bytes()
    return (f"libsumo {'imports' if saves else 'does not import'} PyEval_SaveThread "
            f"({'may release' if saves else 'never releases'} the GIL). "
            f"GIL probe ({steps} simulationStep calls, {t_step / steps * 1e3:.2f} ms each): a Python "
            f"thread counted {n_step / t_step:,.0f}/s while they ran, {n_sleep / t_sleep:,.0f}/s while "
            f"the main thread slept; a numba nogil kernel ran {during:.1f} chunks/s during them, "
            f"{alone:.1f}/s alone")


def sumo_command_of(cfg: Path) -> list[str]:
    from sumo_pf.sumo.live import sumo_command

    return sumo_command(str(cfg))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", default="500,100")
    ap.add_argument("--vehicles", default="20,500")
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    print("command: PYTHONPATH=. python tools/perf_live.py " + " ".join(sys.argv[1:]))
    print(f"machine: {machine.describe()} (shared with other jobs: load average "
          f"{os.getloadavg()[0]:.1f} at the start)")
    print(f"{STEPS} timed steps after {WARM}, dt 0.1 s, median of {REPEAT} alternating rounds; "
          "each cell wall / CPU ms per step (CPU: every thread and process of the run); "
          "x = wall against the bare stepping's wall")
    print("2-core bounds from the CPU times (what two idle cores would give): pipelined = "
          "max(bare, filter) / bare, shared = max(bare, (bare + filter) / 2) / bare, filter = "
          "one thread's CPU - bare's CPU")
    print("| watched | particles | bare | live, one thread | x | live, worker thread | x | "
          "2 processes | x | filter CPU ns / particle-update | 2-core bound pipelined / shared |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    probe = ""
    with tempfile.TemporaryDirectory() as tmp:
        for n in (int(x) for x in args.vehicles.split(",")):
            cfg = make_study(Path(tmp) / f"v{n}", n)
            timed_run(cfg, 20)  # numba's caches and SUMO's files warm
            for p in (int(x) for x in args.particles.split(",")):
                runs: dict[str, list[tuple[float, float]]] = {"bare": [], "one": [], "worker": []}
                for _ in range(REPEAT):
                    b = timed_run(cfg, None)
                    seen = b[2]
                    runs["bare"].append(b[:2])
                    runs["one"].append(timed_run(cfg, p)[:2])
                    runs["worker"].append(timed_run(cfg, p, background=True)[:2])
                med = {k: tuple(statistics.median(x[i] for x in v) for i in (0, 1)) for k, v in runs.items()}
                two = child_run(cfg, p)
                bw = med["bare"][0]

                def cell(x: tuple[float, float]) -> str:
                    return f"{1e3 * x[0]:.2f} / {1e3 * x[1]:.2f}"

                bc, fc = med["bare"][1], med["one"][1] - med["bare"][1]
                ns = fc / (seen * p) * 1e9
                bound = f"{max(bc, fc) / bc:.2f}x / {max(bc, (bc + fc) / 2) / bc:.2f}x"
                print(f"| {seen} | {p} | {cell(med['bare'])} | {cell(med['one'])} | {med['one'][0] / bw:.2f}x | "
                      f"{cell(med['worker'])} | {med['worker'][0] / bw:.2f}x | {cell(two)} | "
                      f"{two[0] / bw:.2f}x | {ns:.0f} | {bound} |", flush=True)
            if n == max(int(x) for x in args.vehicles.split(",")):
                probe = gil_probe(cfg)
    print(f"load average at the end: {os.getloadavg()[0]:.1f}")
    print(probe)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
