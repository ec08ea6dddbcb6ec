"""Which no-leader steps count as free driving near the end of a camera's view?
(the out-of-view rule of ``sumo_pf.estimation.pf.observations``, ``VIEW_GAP_FACTOR``)

A recording covers a section of road; a vehicle near its end may follow a leader that has
already left the section, and if its leaderless steps there count as free driving the
filter "identifies" its desired speed at the speed it follows at (on I-80, at jam speeds).
The rule: no leader is evidence of free road only where the recorded road ahead of the
front exceeds ``k x s*(v)``, ``s* = d_min + v tau`` at the population's tau and d_min;
nearer the end the gap is unknown and the step unused. This script compares k.

Development data only (HELPERS.md: synthetic drivers are development data; seeds
declared here): ``sumo-pf synth`` recordings cut to a short camera section (3 lanes x
300 m recorded, ``--lead-out 300`` m of road and traffic beyond it, so drivers near the
end follow vehicles that are not in the file, as behind a real camera), 60 s at 600
(mostly free driving: what a larger k costs), 1,800 and 2,200 veh/h per lane (dense: what
the rule is for), 0.3 m position noise; every vehicle is estimated with the shipped
default configuration (``sumo_pf.estimate``, seed = the scene's seed). Truth is known.

Printed per k: drivers estimable (share), v_des identified (share of estimable), the
coverage of the reported 90 % v_des interval over ALL estimable drivers (an unidentified
v_des reports at least its prior's interval), and over the identified v_des: the coverage
of its interval, the median |error|, and the share identified more than 3 m/s below the
truth (the I-80 failure: a v_des "identified" at the speed the driver was held to).
Decision rule: the k with the most pooled NET correct identifications of v_des (identified
with the truth inside the interval, minus identified with the truth outside it: the
identified flag is a claim, and a wrong claim costs what a right one gains); ties: the
smaller k. Two earlier drafts of this rule were replaced after runs of this script, on
this development data: (1) "halve the identified-below-truth share while keeping 0.9 x
k = 0's estimable share": the drivers that stop being estimable are exactly those whose only
identified core parameter was such a wrong v_des, so that criterion protects the failure;
(2) "all-driver v_des coverage nearest 0.9": 0.30 (k = 0) against 0.28 (k = 1), both set by
the v_des prior (v_obs - 2 .. + 8 m/s, not this rule's) that misses the truth of drivers
held 10 m/s below their desired speed; and neither run had free-driving scenes, which the
600 veh/h flow now adds so that the rule's cost is measured too.

Usage: ``python tools/free_step_rule.py > tools/free_step_rule.txt`` (the committed output).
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

FACTORS = (0.0, 1.0, 2.0)
SEEDS = (21, 22, 23)  # development synthetic seeds (sumo_pf.data.split)
FLOWS = ("600", "1800", "2200")
SCENE = ["--lanes", "3", "--length", "300", "--lead-out", "300", "--duration", "60"]
BELOW = 3.0  # m/s: a v_des identified this far below the truth is the failure


def scene(seed: int, flow: str, folder: Path):
    """(Tracks of the converted scene, truth by recorded vehicle id)."""
    from sumo_pf.cli import main as cli
    from sumo_pf.scenario.folder import Scenario

    def main(argv: list[str]) -> int:
        with contextlib.redirect_stdout(io.StringIO()):
            return cli(argv)

    rec, truth = folder / "rec.txt", folder / "truth.csv"
    assert main(["synth", "--out", str(rec), "--truth", str(truth), "--seed", str(seed),
                 "--flow", flow, *SCENE]) == 0
    assert main(["convert", str(rec), "--out", str(folder / "sc")]) == 0
    return Scenario.load(folder / "sc").tracks, pd.read_csv(truth, comment="#")


def estimate(tracks, truth: pd.DataFrame, factor: float, seed: int) -> pd.DataFrame:
    import sumo_pf
    from sumo_pf.estimation.pf import observations

    old = observations.VIEW_GAP_FACTOR
    observations.VIEW_GAP_FACTOR = factor  # the setting compared (module constant)
    try:
        d = sumo_pf.estimate(tracks, seed=seed).drivers
    finally:
        observations.VIEW_GAP_FACTOR = old
    return truth.merge(d, left_on="read_id", right_on="vehicle_id", suffixes=("", "_est"))


def row(j: pd.DataFrame) -> dict[str, float]:
    est = j[j["estimable"].astype(bool)]
    idf = est[est["v_des_identified"].astype(bool)]
    err = idf["v_des_mean"] - idf["v_des"]
    inside = (idf["v_des"] >= idf["v_des_q05"]) & (idf["v_des"] <= idf["v_des_q95"])
    cover = (est["v_des"] >= est["v_des_q05"]) & (est["v_des"] <= est["v_des_q95"])
    return {"drivers": len(j), "estimable": len(est) / max(len(j), 1),
            "v_des_coverage": float(cover.mean()) if len(est) else np.nan,
            "v_des_ident": len(idf) / max(len(est), 1), "n_ident": len(idf),
            "ident_coverage": float(inside.mean()) if len(idf) else np.nan,
            "ident_median_abs_err": float(np.median(np.abs(err))) if len(idf) else np.nan,
            "ident_below_3": float((err < -BELOW).mean()) if len(idf) else np.nan,
            "ident_right": int(inside.sum()), "ident_wrong": int((~inside).sum()),
            "tau_ident": float(est["tau_identified"].astype(bool).mean()) if len(est) else np.nan}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.parse_args()
    from machine import describe  # tools/machine.py
    from sumo_pf.models.population import load_population

    pop = load_population()
    print("# free-step (out-of-view) rule on synthetic development scenes (tools/free_step_rule.py)")
    print(f"# {describe()} (a loaded shared machine)")
    print(f"# scene: sumo-pf synth {' '.join(SCENE)} --flow F --seed S; flows {list(FLOWS)}, "
          f"seeds {list(SEEDS)}; estimate: default configuration")
    print(f"# s*(v) = d_min + v tau with the population's d_min {pop.d_min:.3f} m, tau {pop.tau:.3f} s; "
          f"k = 0: the rule off (every no-leader step free road)")
    pooled: dict[float, list[pd.DataFrame]] = {k: [] for k in FACTORS}
    for flow in FLOWS:
        for seed in SEEDS:
            with tempfile.TemporaryDirectory(prefix="free-step-") as tmp:
                tracks, truth = scene(seed, flow, Path(tmp))
                rows = []
                for k in FACTORS:
                    j = estimate(tracks, truth, k, seed)
                    pooled[k].append(j)
                    rows.append({"k": k, **row(j)})
            print(f"\n## flow {flow} veh/h/lane, seed {seed}")
            print(pd.DataFrame(rows).to_string(index=False, float_format=lambda x: f"{x:.3f}"))
    tab = pd.DataFrame([{"k": k, **row(pd.concat(js, ignore_index=True))} for k, js in pooled.items()])
    print("\n## pooled over flows and seeds")
    print(tab.to_string(index=False, float_format=lambda x: f"{x:.3f}"))
    net = tab["ident_right"] - tab["ident_wrong"]
    choice = float(tab.loc[net == net.max(), "k"].min())
    print("net correct identifications: " + ", ".join(f"k={k:g}: {n:+d}" for k, n in zip(tab["k"], net)))
    print(f"\nchoice (the docstring's rule): VIEW_GAP_FACTOR = {choice:g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
