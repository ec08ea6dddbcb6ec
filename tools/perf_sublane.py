"""Which sublane resolution the scenario's plain-SUMO replay (``scenario.sumocfg``) needs:
per-step cost, placement and collisions at ``--lateral-resolution`` 0.1 / 0.4 / 0.8 / off
on every real scene, and the choice by a declared rule.

Scenes: the 15 CommonRoad US-101 scenes, the two I-80 test fixtures (18-column,
Coifman-Li) and the bundled sample ``scenarios/i80-sample``, each converted with
``sumo-pf convert`` into ``--work``. Per scene and resolution, ``sumo -c scenario.sumocfg
--lateral-resolution X`` runs in libsumo in a fresh forked process (the fcd-replay device
does not load twice in one process), the configurations interleaved per scene so the
machine's load hits each alike: CPU time (``time.process_time``) per step, the distinct
collision pairs (``simulation.getCollisions``), and every vehicle's position from its
second frame on against the recording (its first is SUMO's insertion, on a lane centre).
The reference is ``sumo-pf replay`` (the recording's own collisions, libsumo with the
engine's shipped 0.1 m), its distinct pairs per scene.

Rule (declared before the run): the cheapest resolution (summed CPU over all scenes) whose
placement is exact (max position error < 1 mm on every scene) AND whose collision pairs
equal ``sumo-pf replay``'s on every scene; ties broken by the finer resolution.
Usage: ``python tools/perf_sublane.py [--work /tmp/sumo-pf-sublane] [--rounds 1]``
(tools/perf_sublane.txt: ``--rounds 1``; the machine was loaded, see the header line).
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
CONFIGS = {"0.1": ["--lateral-resolution", "0.1"], "0.4": ["--lateral-resolution", "0.4"],
           "0.8": ["--lateral-resolution", "0.8"], "off": ["--lateral-resolution", "-1"]}
SHARED = ROOT.parent / "shared" / "data"
#: placement counts as exact below this (m); the FCD file has 0.1 mm
EXACT = 1e-3


def scenes(work: Path) -> dict[str, Path]:
    """name -> scenario folder (converted here unless present)."""
    inputs = {p.stem: p for p in sorted((SHARED / "commonroad" / "us101").glob("*.xml"))}
    inputs["i80_18col_fixture"] = ROOT / "tests" / "fixtures" / "ngsim" / "i80_18col_40-46s.txt"
    inputs["i80_coifman-li_fixture"] = (ROOT / "tests" / "fixtures" / "ngsim"
                                        / "i80_coifman-li_frames1000-1299.csv")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = {}
    for name, src in inputs.items():
        sc = work / name
        if not (sc / "scenario.sumocfg").exists():
            subprocess.run([sys.executable, "-m", "sumo_pf.cli", "convert", str(src), "--out",
                            str(sc), "--force"], check=True, env=env, stdout=subprocess.DEVNULL)
        out[name] = sc
    out["i80-sample"] = ROOT / "scenarios" / "i80-sample"
    return out


def one_run(sc: Path, extra: list[str]) -> dict:
    import libsumo

    from sumo_pf.scenario.folder import Scenario

    tracks = Scenario.load(sc).tracks
    df = tracks.df.sort_values(["vehicle_id", "frame"])
    later = df[df.duplicated("vehicle_id")]
    want = {(int(f), str(v)): (s, d) for f, v, s, d in
            zip(later["frame"], later["vehicle_id"], later["s"], later["d"])}
    f0, f1 = tracks.frames
    libsumo.start(["sumo", "-c", str(sc / "scenario.sumocfg"), "--no-warnings", "true", *extra])
    cpu, n_veh, coll, err, seen = 0.0, [], set(), 0.0, 0
    steps = f1 - f0 + 1
    for k in range(steps):
        t = time.process_time()
        libsumo.simulationStep()
        cpu += time.process_time() - t
        ids = libsumo.vehicle.getIDList()
        n_veh.append(len(ids))
        for c in libsumo.simulation.getCollisions():
            coll.add(frozenset((c.collider, c.victim)))
        frame = f0 + k  # after step k + 1 SUMO is at frame f0 + k
        for i in ids:
            w = want.get((frame, i))
            if w is not None:
                x, y = libsumo.vehicle.getPosition(i)
                err = max(err, abs(x - w[0]), abs(y - w[1]))
                seen += 1
    libsumo.close()
    return {"step_ms": 1000 * cpu / steps, "cpu": cpu, "veh": float(np.mean(n_veh)), "steps": steps,
            "pairs": coll, "err": err, "missing": len(want) - seen}


def reference(sc: Path) -> set:
    """``sumo-pf replay``'s distinct collision pairs (the shipped engine)."""
    from sumo_pf.scenario.folder import Scenario
    from sumo_pf.sumo.replay import _run_replay
    from sumo_pf.sumo.window import window_frames

    s = Scenario.load(sc)
    f0, f1 = window_frames(s.tracks, None, None, ("t0", "t1"))
    _, _, coll = _run_replay(s.net_file, s.tracks, s.network, f0, f1, None, 42)
    return {frozenset((a, b)) for _, a, b in coll}


def _child(conn, fn, *args) -> None:
    conn.send(fn(*args))
    conn.close()


def forked(fn, *args):
    import multiprocessing as mp

    ctx = mp.get_context("fork")  # libsumo is never started in this process
    a, b = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(b, fn, *args))
    proc.start()
    out = a.recv()
    proc.join()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/sumo-pf-sublane"))
    ap.add_argument("--rounds", type=int, default=1)
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    todo = scenes(args.work)
    print(f"# tools/perf_sublane.py on {describe()}; load average {os.getloadavg()[0]:.1f}")
    print(f"# {len(todo)} real scenes; plain SUMO (scenario.sumocfg) with --lateral-resolution "
          f"overridden, {args.rounds} round(s); reference: sumo-pf replay's collision pairs")
    print("| scene | vehicles per step | steps | sumo-pf replay pairs | "
          + " | ".join(f"{c}: ms/step, pairs, max err (m)" for c in CONFIGS) + " |")
    print("|---|---|---|---|" + "---|" * len(CONFIGS))
    total = {c: 0.0 for c in CONFIGS}
    ok = {c: True for c in CONFIGS}
    for name, sc in todo.items():
        ref = forked(reference, sc)
        runs: dict[str, list[dict]] = {c: [] for c in CONFIGS}
        for _ in range(args.rounds):
            for c, extra in CONFIGS.items():
                runs[c].append(forked(one_run, sc, extra))
        cells = []
        for c, rs in runs.items():
            r = rs[0]
            same = r["pairs"] == ref
            exact = r["err"] < EXACT and r["missing"] == 0
            ok[c] &= same and exact
            total[c] += float(np.mean([x["cpu"] for x in rs]))
            ms = "/".join(f"{x['step_ms']:.2f}" for x in rs)
            missing = f" ({r['missing']} rows missing)" if r["missing"] else ""
            cells.append(f"{ms}, {len(r['pairs'])}{'' if same else ' (differs)'}, "
                         f"{r['err']:.1e}{missing}")
        r0 = runs["0.1"][0]
        print(f"| {name} | {r0['veh']:.0f} | {r0['steps']} | {len(ref)} | " + " | ".join(cells) + " |")
    print()
    print("| lateral resolution | CPU s over all scenes | exact placement and the same pairs on every scene |")
    print("|---|---|---|")
    for c in CONFIGS:
        print(f"| {c} | {total[c]:.2f} | {'yes' if ok[c] else 'no'} |")
    good = [c for c in CONFIGS if ok[c]]
    if good:
        best = min(good, key=lambda c: (round(total[c], 2), float("inf") if c == "off" else float(c)))
        print(f"\nchoice (cheapest that keeps exact placement and sumo-pf replay's pairs on every "
              f"scene): --lateral-resolution {best}")
    else:
        print("\nchoice: none keeps both on every scene")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
