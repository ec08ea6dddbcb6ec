"""Lateral motion on a few real scenes, before / after (EVALUATION data: reports only).

Every model runs twice on the same scenes, t0 and targets (drawn from the seed): with its
lateral model (the default: ``const`` for const-speed / const-accel, ``intent`` for the
IDM models) and with ``lateral="none"`` (the targets keep their t0 lateral offset, the
behaviour before lateral motion). Printed per condition and model: the pooled 5 s
position RMSE (2-D), its longitudinal and lateral parts, lane changes (recorded /
predicted / true positives, precision, recall), off-road target-steps (recorded
alongside) and collisions with a target. Nothing here chose a setting
(tools/tune_lateral.py did, on development data).

  OMP_NUM_THREADS=1 python tools/lateral_scenes.py --shared ../shared/data \\
      --seeds 0,1,2 --out tools/lateral_scenes.txt --force
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from sumo_pf.atomic import atomic_file
from sumo_pf.errors import InputError
from sumo_pf.evaluation.metrics import precision_recall
from sumo_pf.evaluation.prediction import predict
from sumo_pf.scenario.folder import Scenario, convert

ROOT = Path(__file__).resolve().parents[1]
MODELS = ("const-speed", "const-accel", "idm-default", "idm-fit", "idm-pf", "idm-pf-paper")
#: the scenes: the bundled I-80 sample (Coifman-Li: lane centres only, no lateral
#: positions) and every US-101 CommonRoad scene (lateral positions recorded); a scene and
#: seed that cannot give ``--targets`` targets over 3 s + 5 s is skipped and listed
US101_GLOB = "USA_US101-*.xml"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", default=str(ROOT.parent / "shared" / "data"))
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--targets", type=int, default=10)
    ap.add_argument("--models", default=",".join(MODELS))
    ap.add_argument("--out", default=None)
    ap.add_argument("--force", action="store_true")
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    models = args.models.split(",")
    t_cpu = time.process_time()
    with tempfile.TemporaryDirectory(prefix="lateral-scenes-") as tmp:
        scenes = {"i80-sample": Scenario.load(ROOT / "scenarios" / "i80-sample")}
        for src in sorted((Path(args.shared) / "commonroad" / "us101").glob(US101_GLOB)):
            name = src.name.removesuffix(".xml")
            scenes[name] = convert([src], Path(tmp) / name)
        rows, skipped = [], []
        for sname, sc in scenes.items():
            ds = "i80" if sname.startswith("i80") else "us101"
            for seed in seeds:
                for model in models:
                    for lat in ("model", "none"):
                        opts = {} if lat == "model" else {"lateral": "none"}
                        try:
                            m = predict(sc, model, targets=args.targets, seed=seed, progress=False,
                                        fcd_output=False, model_options=opts, isolate=False).metrics
                        except InputError as exc:
                            if (sname, seed) not in skipped:
                                skipped.append((sname, seed))
                                print(f"skipped {sname} seed {seed}: {exc}", file=sys.stderr)
                            continue
                        rows.append({"dataset": ds, "scene": sname, "seed": seed, "model": model,
                                     "lateral": lat, "n": len(m["targets"]),
                                     "pos": m["rmse_position_m"][-1],
                                     "long": m["rmse_position_long_m"][-1],
                                     "lat": m["rmse_lateral_m"][-1], "lc": m["lane_changes"],
                                     "offroad": m["offroad"], "offroad_rec": m["recorded"]["offroad"],
                                     "coll": m["collisions_target"],
                                     "collider": m["collisions_target_collider"]})
    lines = ["# tools/lateral_scenes.py: lateral motion on evaluation scenes (report only)",
             f"command: python tools/lateral_scenes.py --seeds {args.seeds} --targets {args.targets}",
             f"scenes: {', '.join(scenes)}; seeds {seeds}; {args.targets} targets drawn per seed; "
             "3 s history, 5 s horizon, others replayed",
             f"skipped (too few targets over 3 s + 5 s): "
             f"{', '.join(f'{a} seed {b}' for a, b in skipped) or 'none'}",
             f"CPU time {time.process_time() - t_cpu:.0f} s (a loaded shared machine)", ""]
    for ds in ("i80", "us101"):
        sub = [r for r in rows if r["dataset"] == ds]
        if not sub:
            continue
        lines += [f"## {ds} ({len({(r['scene'], r['seed']) for r in sub})} scene x seed runs)", "",
                  "| model | lateral | targets | pos. RMSE 5 s pooled (m) | longitudinal | lateral | "
                  "LC rec / pred / TP | precision | recall | off-road model / rec | collisions with a target (collider) |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for model in models:
            for lat in ("none", "model"):
                g = [r for r in sub if r["model"] == model and r["lateral"] == lat]
                n = np.array([r["n"] for r in g], float)

                def pooled(key: str) -> float:
                    x = np.array([r[key] for r in g], float)
                    return float(np.sqrt(np.sum(n * x * x) / n.sum()))

                tot = {k: sum(r["lc"][k] for r in g) for k in ("recorded", "predicted", "true_positive")}
                p, rc = precision_recall(tot)
                label = "none (t0 offset)" if lat == "none" else "its own"
                lines.append(
                    f"| {model} | {label} | {int(n.sum())} | {pooled('pos'):.3f} | {pooled('long'):.3f} | "
                    f"{pooled('lat'):.3f} | {tot['recorded']} / {tot['predicted']} / {tot['true_positive']} | "
                    f"{p:.2f} | {rc:.2f} | {sum(r['offroad'] for r in g)} / {sum(r['offroad_rec'] for r in g)} | "
                    f"{sum(r['coll'] for r in g)} ({sum(r['collider'] for r in g)}) |")
        lines.append("")
    text = "\n".join(lines) + "\n"
    if args.out:
        if os.path.exists(args.out) and not args.force:
            print(f"lateral_scenes: {args.out} exists (use --force)", file=sys.stderr)
            return 2
        with atomic_file(args.out, force=True) as tmp_out:
            tmp_out.write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
