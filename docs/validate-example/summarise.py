"""The table of the validation runs of run.sh: per scene, KS and Wasserstein of speed and
time headway per study (mean over seeds), and the goal ratios (ours / SUMO default).
Usage: python docs/validate-example/summarise.py /tmp/validate/v-*"""
from __future__ import annotations

import json
import sys
from pathlib import Path

MODELS = ("per-driver", "distribution", "population", "sumo-default", "idm-default")


def main(dirs: list[str]) -> None:
    print("| scene | veh (own/drawn) | quantity | " + " | ".join(MODELS) + " | ratio ours/default | goal |")
    print("|---|---|---|" + "---|" * len(MODELS) + "---|---|")
    met = total = 0
    ratios: dict[str, list[float]] = {}
    for d in dirs:
        m = json.loads((Path(d) / "metrics.json").read_text())
        info = m["info"]
        for k in ("speed", "headway"):
            for dn in ("ks", "wasserstein"):
                cells = []
                for mod in MODELS:
                    v = m["models"][mod][k][dn]
                    cells.append("n/a" if v is None else f"{v['mean']:.3f}")
                c = m["goal"]["checks"][f"{k}.{dn}"]
                total += 1
                met += bool(c and c["met"])
                if c is not None:
                    ratios.setdefault(f"{k} {dn}", []).append(c["ratio"])
                ratio = "n/a" if c is None else f"{c['ratio']:.2f}"
                print(f"| {Path(d).name} | {info['with_own_type']}/{info['from_distribution']} | "
                      f"{k} {dn} | " + " | ".join(cells) + f" | {ratio} | "
                      f"{'yes' if c and c['met'] else 'no'} |")
    print(f"\ngoal checks met: {met} of {total}")
    print("\nmean over these scenes (each scene's mean over seeds):\n")
    print("| quantity | " + " | ".join(MODELS) + " | ratio ours/default |")
    print("|---|" + "---|" * len(MODELS) + "---|")
    for k in ("speed", "headway"):
        for dn in ("ks", "wasserstein"):
            vals = {mod: [json.loads((Path(d) / "metrics.json").read_text())["models"][mod][k][dn]
                          for d in dirs] for mod in MODELS}
            mean = {mod: sum(v["mean"] for v in vs if v) / max(1, sum(1 for v in vs if v))
                    for mod, vs in vals.items()}
            print(f"| {k} {dn} | " + " | ".join(f"{mean[mod]:.3f}" for mod in MODELS)
                  + f" | {mean['per-driver'] / mean['sumo-default']:.2f} |")
    for name, r in ratios.items():
        r = sorted(r)
        print(f"{name}: ratio ours/default median {r[len(r) // 2]:.2f} (range {r[0]:.2f}-{r[-1]:.2f}), "
              f"goal met in {sum(x <= 0.5 for x in r)} of {len(r)} scenes")


if __name__ == "__main__":
    main(sys.argv[1:])
