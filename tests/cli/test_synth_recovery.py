"""Scene-level recovery: a synthetic recording with known drivers (`sumo-pf synth`: 3 lanes
x 300 m x 60 s, 1200 veh/h per lane, 0.3 m position noise), converted with `sumo-pf convert`
and estimated with `sumo-pf estimate --params all` (all six parameters, flat priors), is
checked against truth.csv for EVERY vehicle of the scene, leaders and the vehicles that
only enter or leave too.

The band: with n estimable drivers, a calibrated 90 % interval covers the truth for a
Binomial(n, 0.9) / n share; the bar is its lower 99 % limit, 0.9 - 2.58 sqrt(0.09 / n)
(0.80 for the ~55 estimable drivers here). Measured on this scene (seed 1): tau 0.93-0.98,
d_min 0.97-1.00, b_pref 0.97-1.00 pass; v_des 0.46-0.66, a_max 0.14-0.76 and sigma
0.53-0.83 do not (posterior means: v_des ~+8 m/s, a_max ~-0.5 m/s^2, sigma ~2-3x the
truth), although the generator's steps are the filter's model exactly (standardised
residuals under the true IDM: mean -0.02, std 1.00). tools/synth_recovery.txt (seeds 1-3,
178 estimable drivers) pools: tau 0.99, d_min 1.00, b_pref 1.00; v_des 0.43, a_max 0.73,
sigma 0.74 against a band of 0.84-0.96. That failure is kept as a strict xfail: it is a finding about
the filter on short whole-scene windows, for the interval calibration work (issue 13).
Since the out-of-view rule (observations.VIEW_GAP_FACTOR: leaderless steps near the
section's end are not free road) 26 of 71 drivers are estimable (54 before) and v_des
(0.81) and a_max (0.88) are inside the band (0.75); sigma (0.69) is not.
"""
from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
import pytest

from sumo_pf.cli import main

pytestmark = [pytest.mark.usefixtures("sumo"), pytest.mark.slow]
SCENE = ["--lanes", "3", "--length", "300", "--duration", "60", "--flow", "1200", "--seed", "1"]


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> pd.DataFrame:
    d: Path = tmp_path_factory.mktemp("synth-recovery")
    assert main(["synth", "--out", str(d / "rec.txt"), "--truth", str(d / "truth.csv"), *SCENE]) == 0
    assert main(["convert", str(d / "rec.txt"), "--out", str(d / "sc")]) == 0
    assert main(["estimate", "--scenario", str(d / "sc"), "--params", "all", "--seed", "1",
                 "--out", str(d / "drivers.csv")]) == 0
    truth = pd.read_csv(d / "truth.csv", comment="#")
    drivers = pd.read_csv(d / "drivers.csv")
    assert set(drivers["vehicle_id"]) == set(truth["read_id"])  # every vehicle of the scene
    return truth.merge(drivers, left_on="read_id", right_on="vehicle_id", suffixes=("", "_est"))


def _coverage(j: pd.DataFrame, p: str) -> tuple[float, float]:
    ok = j[j["estimable"]]
    inside = (ok[p] >= ok[f"{p}_q05"]) & (ok[p] <= ok[f"{p}_q95"])
    return float(inside.mean()), 0.9 - 2.58 * math.sqrt(0.09 / len(ok))


def test_every_vehicle_gets_a_row_and_most_are_estimable(scene) -> None:
    assert len(scene) >= 60
    # a vehicle seen for a few frames only (entering or leaving at the window's ends) is not.
    # 0.37 (was 0.76) since the out-of-view rule (observations.VIEW_GAP_FACTOR): the 30
    # drivers estimable only through leaderless steps near the section's end had v_des
    # "identified" +7.8 m/s (median) off the truth, 21 of 30 intervals missing it
    assert scene["estimable"].mean() >= 0.3
    short = scene[scene["n_frames"] < 10]
    assert not short["estimable"].any()


@pytest.mark.parametrize("p", ["tau", "d_min", "b_pref", "v_des", "a_max"])
def test_coverage_in_the_binomial_band(scene, p) -> None:
    cov, lo = _coverage(scene, p)
    assert cov >= lo, (p, cov, lo)


def test_headway_error_bound(scene) -> None:
    """The time headway is what car following identifies: for the drivers that follow a
    leader most of the time and whose tau is identified, the median error stays below
    0.35 s (the prior's range is 0.3-3 s; its midpoint would miss by ~0.4 s on average)."""
    ok = scene[scene["estimable"] & scene["tau_identified"]]
    assert len(ok) >= 15  # 19 since the out-of-view rule (22 before)
    assert (ok["tau_mean"] - ok["tau"]).abs().median() < 0.35


@pytest.mark.xfail(strict=True, reason="issue 13 finding: on 10-12 s whole-scene windows the "
                   "sigma intervals under-cover (v_des and a_max did too before the "
                   "out-of-view rule; see the module doc)")
@pytest.mark.parametrize("p", ["sigma"])
def test_coverage_in_the_band_known_failures(scene, p) -> None:
    cov, lo = _coverage(scene, p)
    assert cov >= lo, (p, cov, lo)
