"""``sumo-pf validate`` on synthetic (development) scenes: the settings of the study and of
the exported types, chosen where the drivers are known.

Development data only (HELPERS.md; seeds declared here): ``sumo-pf synth`` recordings of
3 lanes x 300 m recorded with ``--lead-out 300`` (traffic beyond the camera's view), 60 s,
1,800 veh/h per lane, 0.3 m position noise; converted, every driver estimated with the
shipped default configuration (``sumo-pf estimate``), exported with ``sumo-pf
export-vtypes --speed absolute`` (the synthetic road has no posted limit) and validated
with ``validate(..., repeats=1)`` on the per-driver, population and sumo-default studies
(the machine was shared by eight sessions: the lean set). Compared:

* ``--unidentified population`` (the shipped default) against ``posterior``: what a
  parameter the filter did not identify takes in the exported type;
* ``--downstream recorded`` against ``open``: the study's boundary beyond the section;
* ``truth``: a type file of the generator's own drivers (every parameter the truth, sigma
  in ``sigma_idm``, which SUMO's IDM ignores): what the best per-driver types reach.

Printed per scene and pooled (mean over scenes): KS and Wasserstein of speed and time
headway per study, and the goal ratio (per-driver / sumo-default; goal <= 0.5).
Decision rules (declared with the script): ``--downstream``: the boundary under which the
TRUTH types are nearer the recording (mean of the speed and headway KS of their
per-driver study: with the right drivers, the better boundary is the one whose study
reproduces the recording); ``--unidentified``: ``posterior``
replaces the default ``population`` if its mean goal ratio (four distances, scenes, under
the chosen boundary) is lower by more than 0.05.

Usage: ``python tools/validate_dev.py > tools/validate_dev.txt`` (the committed output).
"""
from __future__ import annotations

import argparse
import contextlib
import io
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

SEEDS = (31, 32)  # development synthetic seeds (sumo_pf.data.split)
SCENE = ["--lanes", "3", "--length", "300", "--lead-out", "300", "--duration", "60", "--flow", "1800"]
DISTANCES = [("speed", "ks"), ("headway", "ks"), ("speed", "wasserstein"), ("headway", "wasserstein")]
PARAMS = ("v_des", "tau", "d_min", "a_max", "b_pref", "sigma")


def cli(argv: list[str]) -> None:
    from sumo_pf.cli import main

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        rc = main(argv)
    if rc != 0:
        raise SystemExit(f"sumo-pf {' '.join(argv)} exited {rc}")


def truth_table(truth: pd.DataFrame, path: Path) -> None:
    """The generator's drivers as a drivers table (every parameter identified)."""
    d = pd.DataFrame({"vehicle_id": truth["read_id"], "n_obs": truth["n_frames"], "ess": 1.0,
                      "log_evidence": 0.0, "estimable": True})
    for p in PARAMS:
        d[f"{p}_mean"] = truth[p]
        d[f"{p}_identified"] = True
    d["length"], d["width"] = truth["length"], truth["width"]
    d.to_csv(path, index=False)


def run_scene(seed: int, folder: Path) -> list[dict]:
    from sumo_pf.evaluation.validation import validate

    rec, truth = folder / "rec.txt", folder / "truth.csv"
    cli(["synth", "--out", str(rec), "--truth", str(truth), "--seed", str(seed), *SCENE])
    sc = folder / "sc"
    cli(["convert", str(rec), "--out", str(sc)])
    cli(["estimate", "--scenario", str(sc), "--out", str(folder / "drivers.csv"), "--seed", str(seed)])
    truth_table(pd.read_csv(truth, comment="#"), folder / "truth_drivers.csv")
    types = {}
    for name, table, extra in (("population", "drivers.csv", []),
                               ("posterior", "drivers.csv", ["--unidentified", "posterior"]),
                               ("truth", "truth_drivers.csv", [])):
        types[name] = folder / f"{name}.types.xml"
        cli(["export-vtypes", str(folder / table), "--scenario", str(sc), "--speed", "absolute",
             "--out", str(types[name]), *extra])
    rows = []
    for name, tf in types.items():
        for down in ("recorded", "open"):
            res = validate(sc, tf, folder / f"v-{name}-{down}", seed=0, repeats=1, downstream=down,
                           models=("per-driver", "population", "sumo-default"))
            row = {"seed": seed, "types": name, "downstream": down,
                   "own": res["info"]["with_own_type"], "drawn": res["info"]["from_distribution"]}
            for q, dn in DISTANCES:
                for m in ("per-driver", "population", "sumo-default"):
                    v = res["models"][m][q][dn]
                    row[f"{m}|{q}.{dn}"] = np.nan if v is None else v["mean"]
                row[f"ratio|{q}.{dn}"] = row[f"per-driver|{q}.{dn}"] / row[f"sumo-default|{q}.{dn}"]
            rows.append(row)
    return rows


def show(df: pd.DataFrame) -> str:
    out = []
    for (t, down), g in df.groupby(["types", "downstream"], sort=False):
        r = g.mean(numeric_only=True)
        cells = []
        for q, dn in DISTANCES:
            k = f"{q}.{dn}"
            cells.append(f"{k}: ours {r[f'per-driver|{k}']:.3f} pop {r[f'population|{k}']:.3f} "
                         f"sumo {r[f'sumo-default|{k}']:.3f} ratio {r[f'ratio|{k}']:.2f}")
        out.append(f"types {t:<10} downstream {down:<8} (own {r['own']:.0f}, drawn {r['drawn']:.0f}); "
                   f"mean ratio {np.mean([r[f'ratio|{q}.{dn}'] for q, dn in DISTANCES]):.3f}\n    "
                   + "\n    ".join(cells))
    return "\n".join(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.parse_args()
    from machine import describe  # tools/machine.py

    print("# sumo-pf validate on synthetic development scenes (tools/validate_dev.py)")
    print(f"# {describe()} (a loaded shared machine)")
    print(f"# scene: sumo-pf synth {' '.join(SCENE)} --seed S; seeds {list(SEEDS)}")
    rows = []
    for seed in SEEDS:
        with tempfile.TemporaryDirectory(prefix="validate-dev-") as tmp:
            r = run_scene(seed, Path(tmp))
        rows += r
        print(f"\n## seed {seed}\n{show(pd.DataFrame(r))}")
    df = pd.DataFrame(rows)
    print(f"\n## mean over seeds {list(SEEDS)}\n{show(df)}")
    ratio_cols = [f"ratio|{q}.{dn}" for q, dn in DISTANCES]
    m = df.groupby(["types", "downstream"])[ratio_cols].mean().mean(axis=1)
    ks = df[df["types"] == "truth"].groupby("downstream")[
        ["per-driver|speed.ks", "per-driver|headway.ks"]].mean().mean(axis=1)
    print(f"\ntruth types, mean of speed and headway KS per downstream boundary:\n"
          f"{ks.to_string(float_format=lambda x: f'{x:.3f}')}")
    down = "recorded" if ks["recorded"] <= ks["open"] else "open"
    unid = "posterior" if m[("posterior", down)] < m[("population", down)] - 0.05 else "population"
    print(f"\nmean goal ratio per (types, downstream):\n{m.to_string(float_format=lambda x: f'{x:.3f}')}")
    print(f"\nchoice (the docstring's rules): --downstream {down}; --unidentified {unid}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
