"""What the sublane model costs in a replay, and what it changes: the scenario's own plain-SUMO
replay (``scenario.sumocfg``: the fcd-replay device places every vehicle at its recorded x, y)
stepped in libsumo with ``--lateral-resolution`` 0.1 (the shipped configuration), 0.8 and
off, interleaved (A B C A B C ...) so the machine's load hits each alike, each run in a
fresh forked process (the fcd-replay device does not load twice in one process);
CPU time (``time.process_time``) per step, and every vehicle's position each step compared
with the first configuration's (the lateral offsets are what the sublane model is for).

The scenario is a cut of the synthetic 15-minute recording (``sumo-pf convert --time-range``),
so the FCD loading (whole file at the start, see ``sumo_pf.sumo.files.sumocfg_xml``) stays
small; load and stepping are timed apart.
Second table: ``sumo-pf replay``'s own engine on the same cut with the sublane model on
(0.1 m, shipped) and off, set for the measurement only (the engine is not changed here).
Usage: ``python tools/perf_sublane.py [--work /tmp/sumo-pf-scale] [--seconds 120] [--rounds 2]``
(tools/perf_sublane.txt: ``--seconds 40 --rounds 1``, on a machine at load 12-20)
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import describe  # noqa: E402  (tools/machine.py)

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = {"0.1": ["--lateral-resolution", "0.1"], "0.8": ["--lateral-resolution", "0.8"],
           "off": ["--lateral-resolution", "-1"]}


def one_run(cfg: Path, extra: list[str], steps: int) -> dict:
    import libsumo

    t = time.process_time()
    libsumo.start(["sumo", "-c", str(cfg), "--no-warnings", "true", *extra])
    load = time.process_time() - t
    pos, step_cpu, n_veh, coll = {}, 0.0, [], set()
    for k in range(steps):
        t = time.process_time()
        libsumo.simulationStep()
        step_cpu += time.process_time() - t
        ids = libsumo.vehicle.getIDList()
        n_veh.append(len(ids))
        for c in libsumo.simulation.getCollisions():
            coll.add(tuple(sorted((c.collider, c.victim))))
        for i in ids:
            pos[(k, i)] = libsumo.vehicle.getPosition(i)
    libsumo.close()
    return {"load": load, "step_ms": 1000 * step_cpu / steps, "pos": pos,
            "veh": float(np.mean(n_veh)), "collisions": len(coll)}


def _child(conn, cfg: Path, extra: list[str], steps: int) -> None:
    conn.send(one_run(cfg, extra, steps))
    conn.close()


def forked_run(cfg: Path, extra: list[str], steps: int) -> dict:
    import multiprocessing as mp

    ctx = mp.get_context("fork")  # libsumo is not started in this process
    a, b = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(b, cfg, extra, steps))
    proc.start()
    out = a.recv()
    proc.join()
    return out


def engine_run(sc: Path, lateral: float | None) -> dict:
    """``sumo-pf replay``'s engine (:func:`sumo_pf.sumo.replay.replay`, in this process) with
    the session's lateral resolution set to ``lateral`` (None: no sublane model) for this
    measurement only; CPU s, the replay's counters and SUMO's positions."""
    import functools

    from sumo_pf.scenario.folder import Scenario
    from sumo_pf.sumo import session as S
    from sumo_pf.sumo.replay import replay

    S.SumoSession.start = functools.partialmethod(S.SumoSession.start, lateral_resolution=lateral)
    sc_ = Scenario.load(sc)
    t = time.process_time()
    res = replay(sc_, isolate=False)
    cpu = time.process_time() - t
    a = res.attrs
    return {"cpu": cpu, "max_error": a["max_error"], "collisions": a["collisions"],
            "lane_mismatch": a["lane_mismatch"], "rows": len(res),
            "d": res.set_index(["vehicle_id", "frame"])[["s_sumo", "d_sumo"]]}


def _engine_child(conn, sc: Path, lateral: float | None) -> None:
    conn.send(engine_run(sc, lateral))
    conn.close()


def forked_engine(sc: Path, lateral: float | None) -> dict:
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    a, b = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_engine_child, args=(b, sc, lateral))
    proc.start()
    out = a.recv()
    proc.join()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/sumo-pf-scale"))
    ap.add_argument("--seconds", type=float, default=120.0)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    rec = args.work / "rec15.txt"
    if not rec.exists():
        raise SystemExit(f"{rec} missing: run tools/perf_scale.py first (it writes the recording)")
    sc = args.work / f"cut{int(args.seconds)}"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    subprocess.run([sys.executable, "-m", "sumo_pf.cli", "convert", str(rec), "--out", str(sc),
                    "--time-range", f"0:{args.seconds:g}", "--force"], check=True, env=env,
                   stdout=subprocess.DEVNULL)
    steps = int(round(args.seconds / 0.1)) - 1
    print(f"# tools/perf_sublane.py on {describe()}; load average {os.getloadavg()[0]:.1f}")
    print(f"# scenario: {rec.name} cut to 0..{args.seconds:g} s (sumo-pf convert --time-range), "
          f"{steps} steps of plain-SUMO replay (scenario.sumocfg) per run, {args.rounds} rounds")
    runs: dict[str, list[dict]] = {k: [] for k in CONFIGS}
    for _ in range(args.rounds):
        for name, extra in CONFIGS.items():
            runs[name].append(forked_run(sc / "scenario.sumocfg", extra, steps))
    ref = runs["0.1"][0]["pos"]
    print("| lateral resolution | vehicles per step | CPU ms per step (each round) | load s | "
          "collision pairs | max |dx| vs 0.1 (m) | max |dy| vs 0.1 (m) | vehicle-steps compared |")
    print("|---|---|---|---|---|---|---|---|")
    for name, rs in runs.items():
        p = rs[0]["pos"]
        keys = [k for k in ref if k in p]
        dx = max((abs(ref[k][0] - p[k][0]) for k in keys), default=float("nan"))
        dy = max((abs(ref[k][1] - p[k][1]) for k in keys), default=float("nan"))
        ms = ", ".join(f"{r['step_ms']:.2f}" for r in rs)
        print(f"| {name} | {rs[0]['veh']:.0f} | {ms} | {np.mean([r['load'] for r in rs]):.2f} | "
              f"{rs[0]['collisions']} | {dx:.3g} | {dy:.3g} | {len(keys)} of {len(ref)} |")
    print()
    print("# sumo-pf replay's engine (sumo_pf.sumo.replay.replay: moveToXY keepRoute=2 + setSpeed "
          "each step) on the same cut, the session's --lateral-resolution 0.1 (shipped) and off")
    print("| lateral resolution | CPU s (each round) | rows | max position error (m) | collisions "
          "| rows with SUMO's lane != data's | max |ds|, |dd| vs 0.1 (m) |")
    print("|---|---|---|---|---|---|---|")
    eng: dict[str, list[dict]] = {"0.1": [], "off": []}
    for _ in range(args.rounds):
        for name, lat in (("0.1", 0.1), ("off", None)):
            eng[name].append(forked_engine(sc, lat))
    ref_d = eng["0.1"][0]["d"]
    for name, rs in eng.items():
        r = rs[0]
        diff = (r["d"] - ref_d.reindex(r["d"].index)).abs().max()
        cpus = ", ".join(f"{x['cpu']:.1f}" for x in rs)
        print(f"| {name} | {cpus} | {r['rows']} | "
              f"{r['max_error']:.3g} | {r['collisions']} | {r['lane_mismatch']} | "
              f"{diff['s_sumo']:.3g}, {diff['d_sumo']:.3g} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
