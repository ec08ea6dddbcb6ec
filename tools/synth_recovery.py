"""Scene-level recovery on synthetic recordings with known drivers (``sumo-pf synth``).

For each seed: a small NGSIM recording (3 lanes x 300 m x 60 s, 1200 veh/h per lane,
0.3 m position noise) is written by ``sumo-pf synth``, converted with ``sumo-pf
convert`` and estimated with ``sumo-pf estimate`` for EVERY vehicle of the scene (leaders
too), once with all six parameters estimated (``--params all``) and once with the shipped
default configuration (v_des, tau, d_min, sigma; a_max and b_pref held at 1.0 / 1.5, which
the synthetic drivers do not share: their a_max and b_pref come from the population).
Printed: per parameter the coverage of the 90 % interval over the estimable drivers,
with the binomial band a calibrated interval would fall in (0.9 +- 2.58 SE, 99 %), the
median absolute error of the posterior mean, and the share identified.

Usage: ``python tools/synth_recovery.py [--seeds 1,2,3] > tools/synth_recovery.txt``
(the committed output). Synthetic seeds are development data (HELPERS.md).
"""
from __future__ import annotations

import argparse
import contextlib
import io
import math
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

PARAMS = ("v_des", "tau", "d_min", "a_max", "b_pref", "sigma")
SCENE = ["--lanes", "3", "--length", "300", "--duration", "60", "--flow", "1200"]


def scene(seed: int, folder: Path, configs: dict[str, list[str]]) -> dict[str, pd.DataFrame]:
    """Truth joined to the drivers table of each configuration (one row per driver)."""
    from sumo_pf.cli import main as cli

    def main(argv: list[str]) -> int:  # the commands' own printing is not part of the table
        with contextlib.redirect_stdout(io.StringIO()):
            return cli(argv)

    rec, truth = folder / "rec.txt", folder / "truth.csv"
    assert main(["synth", "--out", str(rec), "--truth", str(truth), "--seed", str(seed), *SCENE]) == 0
    assert main(["convert", str(rec), "--out", str(folder / "sc")]) == 0
    t = pd.read_csv(truth, comment="#")
    out = {}
    for name, flags in configs.items():
        drivers = folder / f"drivers-{name}.csv"
        assert main(["estimate", "--scenario", str(folder / "sc"), "--out", str(drivers),
                     "--seed", str(seed), *flags]) == 0
        d = pd.read_csv(drivers)
        out[name] = t.merge(d, left_on="read_id", right_on="vehicle_id", suffixes=("", "_est"))
    return out


def table(joined: pd.DataFrame) -> pd.DataFrame:
    ok = joined[joined["estimable"]]
    rows = []
    for p in PARAMS:
        if f"{p}_q05" not in ok:
            continue
        inside = (ok[p] >= ok[f"{p}_q05"]) & (ok[p] <= ok[f"{p}_q95"])
        n = len(ok)
        se = math.sqrt(0.09 / n) if n else math.nan
        rows.append({"param": p, "n": n, "coverage": inside.mean(), "band_lo": 0.9 - 2.58 * se,
                     "band_hi": min(1.0, 0.9 + 2.58 * se),
                     "median_abs_err": float(np.median(np.abs(ok[f"{p}_mean"] - ok[p]))),
                     "identified": ok[f"{p}_identified"].mean()})
    return pd.DataFrame(rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2,3,4,5")
    args = ap.parse_args()
    from machine import describe  # tools/machine.py

    configs = {"all-six": ["--params", "all"], "default": []}
    seeds = [int(s) for s in args.seeds.split(",")]
    parts: dict[str, list[pd.DataFrame]] = {k: [] for k in configs}
    print("# synthetic scene recovery (tools/synth_recovery.py)")
    print(f"# {describe()}")
    print(f"# scene: sumo-pf synth {' '.join(SCENE)} --seed S; seeds {seeds}")
    for seed in seeds:
        with tempfile.TemporaryDirectory(prefix="synth-recovery-") as tmp:
            res = scene(seed, Path(tmp), configs)
        for name, j in res.items():
            parts[name].append(j.assign(seed=seed))
            tab = table(j)
            print(f"\n## seed {seed}, {name}: {len(j)} drivers in the scene, "
                  f"{int(j['estimable'].sum())} estimable")
            print(tab.to_string(index=False, float_format=lambda x: f"{x:.3f}"))
    for name, js in parts.items():
        j = pd.concat(js, ignore_index=True)
        tab = table(j)
        per_seed = pd.DataFrame([table(x).set_index("param")["coverage"] for x in js])
        tab["cov_seed_min"] = per_seed.min().reindex(tab["param"]).to_numpy()
        tab["cov_seed_max"] = per_seed.max().reindex(tab["param"]).to_numpy()
        print(f"\n## pooled over seeds, {name}: {len(j)} drivers, {int(j['estimable'].sum())} estimable")
        print(tab.to_string(index=False, float_format=lambda x: f"{x:.3f}"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
