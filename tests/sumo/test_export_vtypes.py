"""Exported driver types in a network sumo-pf did not make (netgenerate), loaded with the
plain ``sumo -n -r -a`` binary: no warnings, the drivers keep their estimated spread of
free-flow speeds under a lower and a higher limit than the recorded one, car-following is
sumo-pf's IDM; the step length and the bad inputs of issue 11. The figures with more
drivers, seeds and the noise hook are in tools/vtypes_sumo_check.txt."""
from __future__ import annotations

import importlib.util
import shutil

import numpy as np
import pandas as pd
import pytest
from lxml import etree

from sumo_pf import cli
from sumo_pf.errors import InputError
from sumo_pf.models import idm
from sumo_pf.models.population import load_population
from sumo_pf.sumo.vtypes import export_vtypes
from tests.helpers import ROOT, SAMPLE

_spec = importlib.util.spec_from_file_location("vtypes_sumo_check", ROOT / "tools" / "vtypes_sumo_check.py")
check = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(check)

LIMIT = check.RECORDED_LIMIT
needs_sumo = pytest.mark.skipif(shutil.which(check.sumo_bin("sumo")) is None
                                and not __import__("os").path.exists(check.sumo_bin("sumo")),
                                reason="the sumo binary is not installed")


def _drivers(n: int = 6) -> pd.DataFrame:
    return check.synthetic_drivers(n=n, seed=check.SEED)


@needs_sumo
@pytest.mark.slow
@pytest.mark.parametrize("limit", [13.89, 40.0])
def test_free_flow_keeps_the_estimated_spread_under_another_limit(tmp_path, limit):
    d = _drivers()
    add, info = check.export(tmp_path, d, "rel", speed_limit=LIMIT)
    assert not info.warnings
    meas, warnings = check.spread_study(tmp_path, d, add, limit)
    assert warnings == []
    v_des = d["v_des_mean"].to_numpy()
    # each driver at limit x v_des / recorded limit (the IDM's free-road equilibrium is a
    # few 1e-4 below v_des at the gaps of the study; 2e-3 is 10x that)
    np.testing.assert_allclose(meas, limit * v_des / LIMIT, rtol=2e-3)
    cv = lambda a: a.std() / a.mean()  # noqa: E731
    assert abs(cv(meas) / cv(v_des) - 1) < 0.01


@needs_sumo
@pytest.mark.slow
def test_absolute_speed_loses_the_spread_on_a_lower_limit(tmp_path):
    """The contrast that makes relative the default (issue 11: all at 13.89 m/s)."""
    d = _drivers()
    add, _ = check.export(tmp_path, d, "abs", speed="absolute")
    meas, _ = check.spread_study(tmp_path, d, add, 13.89)
    assert meas.max() - meas.min() < 0.05 and np.all(meas <= 13.89 + 1e-6)


@needs_sumo
@pytest.mark.slow
def test_car_following_in_sumo_is_sumo_pfs_idm(tmp_path):
    d = _drivers()
    add, _ = check.export(tmp_path, d, "cf", speed_limit=LIMIT)
    net = check.netgenerate(tmp_path, 20.0)
    v = d["v_des_mean"].to_numpy()
    slow, fast = d.iloc[int(np.argmin(v))], d.iloc[int(np.argmax(v))]
    rou = check.routes(tmp_path / "cf.rou.xml", [("lead", f"driver_{slow.vehicle_id}", 0.0),
                                                 ("foll", f"driver_{fast.vehicle_id}", 3.0)])
    fcd, warnings = check.run(tmp_path, net, rou, add, 0.1, end=100.0)
    assert warnings == []
    vt = etree.parse(str(add)).getroot().find(f"vType[@id='driver_{fast.vehicle_id}']")
    p = idm.IDMParams(v_des=20.0 * float(vt.get("speedFactor")), tau=float(vt.get("tau")),
                      d_min=float(vt.get("minGap")), a_max=float(vt.get("accel")),
                      b_pref=float(vt.get("decel")))
    f = fcd[fcd.id == "foll"].set_index("t")
    lead = fcd[fcd.id == "lead"].set_index("t").reindex(f.index)
    gap = (lead["x"] - float(vt.get("length")) - f["x"]).to_numpy()
    vf, vl = f["v"].to_numpy(), lead["v"].to_numpy()
    a_model = idm.clamp_accel(idm.idm_accel(vf[:-1], gap[:-1], vl[:-1], p), vf[:-1], 0.1, p)
    interacting = gap[:-1] < 100.0
    assert interacting.sum() > 200  # the follower did catch up and follow
    # tolerance: FCD's 10 significant digits, through (v' - v) / dt: 1e-3 m/s^2
    assert np.abs(np.diff(vf) / 0.1 - a_model).max() < 1e-3


@needs_sumo
@pytest.mark.slow
def test_step_length_supported_silent_unsupported_named(tmp_path):
    d = _drivers()
    d["tau_mean"] = np.maximum(d["tau_mean"], 1.0)
    net = check.netgenerate(tmp_path, LIMIT)
    rou = check.routes(tmp_path / "r.rou.xml", [("a", "driver_1", 0.0)])
    add01, info01 = check.export(tmp_path, d, "s01", speed_limit=LIMIT)
    assert info01.warnings == ()
    assert check.run(tmp_path, net, rou, add01, 0.1, end=20.0)[1] == []
    # written for 0.1 s, loaded at SUMO's default 1 s: SUMO itself warns (the file says 0.1)
    assert check.run(tmp_path, net, rou, add01, 1.0, end=20.0)[1]
    root = etree.parse(str(add01)).getroot()
    assert root.find("vType/param[@key='sumo_pf.exact_step_length']").get("value") == "0.1"
    # written for 1 s: loads silently at 1 s, and the export names the step they need
    add1, info1 = check.export(tmp_path, d, "s1", speed_limit=LIMIT, step_length=1.0, data_step=0.1)
    assert len(info1.warnings) == 1 and "StepLengthWarning" in info1.warnings[0]
    assert "--step-length 0.1" in info1.warnings[0]
    assert check.run(tmp_path, net, rou, add1, 1.0, end=20.0)[1] == []
    vt = etree.parse(str(add1)).getroot().find("vType")
    assert (vt.get("actionStepLength"), vt.get("stepping")) == ("1.0", "0.1")


def test_step_longer_than_a_drivers_tau_is_refused_naming_the_row(tmp_path):
    d = _drivers()
    d.loc[3, "tau_mean"] = 0.7
    csv = tmp_path / "d.csv"
    d.to_csv(csv, index=False)
    with pytest.raises(InputError, match="at most 0.7 s") as e:
        export_vtypes(csv, tmp_path / "o.add.xml", speed_limit=LIMIT, step_length=1.0)
    assert e.value.row == 5 and not (tmp_path / "o.add.xml").exists()


def test_sources_intervals_and_population_for_unidentified(tmp_path):
    d = _drivers(3)
    d.loc[0, "v_des_identified"] = False
    d.loc[1, "d_min_identified"] = False
    d = d.drop(columns=[c for c in d.columns if c.startswith("a_max")])
    d["a_max_fixed"] = 1.0
    csv = tmp_path / "d.csv"
    d.to_csv(csv, index=False)
    out = tmp_path / "o.add.xml"
    export_vtypes(csv, out, speed_limit=LIMIT, distribution_id="i80_drivers",
                  unidentified="population")  # the default is the posterior mean
    root = etree.parse(str(out)).getroot()
    pop = load_population()
    t1, t2 = root.find("vType[@id='driver_1']"), root.find("vType[@id='driver_2']")
    par = lambda e, k: e.find(f"param[@key='{k}']").get("value")  # noqa: E731
    assert float(t1.get("speedFactor")) == pop.v_des / LIMIT  # not the prior mean, not v_des_mean
    assert par(t1, "speedFactor.source") == "population" and t1.find("param[@key='speedFactor.q05']") is None
    assert float(t2.get("minGap")) == pop.d_min and par(t2, "minGap.source") == "population"
    assert float(t2.get("speedFactor")) == d.loc[1, "v_des_mean"] / LIMIT
    assert par(t2, "speedFactor.source") == "estimate"
    assert float(par(t2, "speedFactor.q95")) == pytest.approx(d.loc[1, "v_des_q95"] / LIMIT)
    assert float(t2.get("accel")) == 1.0 and par(t2, "accel.source") == "fixed"
    assert par(t2, "sumo_pf.speed_limit") == repr(LIMIT) and par(t2, "sumo_pf.speed") == "relative"
    assert t2.get("speedDev") == "0"
    assert root.find("vTypeDistribution").get("id") == "i80_drivers"


def _csv(tmp_path, **change) -> str:
    d = _drivers(2)
    for k, v in change.items():
        d.loc[1, k] = v
    p = tmp_path / "d.csv"
    d.to_csv(p, index=False)
    return str(p)


@pytest.mark.parametrize("argv,needle", [
    ([], "needs the recorded road's speed limit"),
    (["--scenario", "<arterial>"], "has no speed limit"),
    (["--speed-limit", "500"], "--speed-limit must be from"),
    (["--speed-limit", "29", "--distribution-id", "a b"], "--distribution-id"),
    (["--speed-limit", "29", "--distribution-id", "driver_1"], "also a driver's type id"),
    (["--scenario", str(SAMPLE), "--speed-limit", "29", "--data-step", "0.04"], "contradicts"),
])
def test_cli_bad_options_one_line_exit_2(tmp_path, capsys, fixtures, argv, needle):
    out = tmp_path / "o.add.xml"
    if "<arterial>" in argv:  # an NGSIM arterial: its posted limit is not known to the reader
        scen = tmp_path / "arterial"
        assert cli.main(["convert", str(fixtures / "ngsim" / "peachtree_dot-export_first200rows.csv"),
                         "--direction", "northbound", "--out", str(scen)]) == 0
        argv = [str(scen) if a == "<arterial>" else a for a in argv]
    assert cli.main(["export-vtypes", _csv(tmp_path), "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err
    assert not out.exists()


@pytest.mark.parametrize("column,value", [("tau_mean", -1.0), ("v_des_mean", 0.0),
                                          ("a_max_mean", float("nan")), ("v_des_identified", "perhaps")])
def test_cli_values_sumo_would_reject_one_line_exit_2(tmp_path, capsys, column, value):
    out = tmp_path / "o.add.xml"
    if column == "v_des_identified":
        d = pd.read_csv(_csv(tmp_path)).astype({column: object})
        d.loc[1, column] = value
        d.to_csv(tmp_path / "d.csv", index=False)
        path = str(tmp_path / "d.csv")
    else:
        path = _csv(tmp_path, **{column: value})
    assert cli.main(["export-vtypes", path, "--out", str(out), "--speed-limit", "29"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and column in err and "3" in err, err
    assert not out.exists()


def test_cli_scenario_absolute_and_step_warning(tmp_path, capsys):
    out = tmp_path / "o.add.xml"
    assert cli.main(["export-vtypes", _csv(tmp_path), "--out", str(out), "--scenario", str(SAMPLE),
                     "--speed", "absolute"]) == 0
    vt = etree.parse(str(out)).getroot().find("vType")
    assert vt.get("speedFactor") == "1" and float(vt.get("desiredMaxSpeed")) > 0
    out2 = tmp_path / "o2.add.xml"
    d = _drivers(2)
    d["tau_mean"] = 1.2
    d.to_csv(tmp_path / "t.csv", index=False)
    assert cli.main(["export-vtypes", str(tmp_path / "t.csv"), "--out", str(out2),
                     "--speed-limit", "29", "--step-length", "1"]) == 0
    err = capsys.readouterr().err
    assert "StepLengthWarning" in err and "--step-length 0.1" in err


@pytest.mark.slow
def test_noise_hook_gives_sumos_idm_the_estimated_acceleration_noise(tmp_path, sumo):
    """IDMNoise: SUMO's acceleration minus the noise-free IDM has std sigma (10 %), and the
    same seed gives the same speeds."""
    from sumo_pf.sumo.vtypes import IDMNoise

    d = _drivers(1)
    d["sigma_mean"] = 0.5
    add, _ = check.export(tmp_path, d, "n", speed_limit=LIMIT)
    net = check.netgenerate(tmp_path, LIMIT, length=30000.0)
    vt = etree.parse(str(add)).getroot().find("vType")
    p = idm.IDMParams(v_des=LIMIT * float(vt.get("speedFactor")), tau=float(vt.get("tau")),
                      d_min=float(vt.get("minGap")), a_max=float(vt.get("accel")),
                      b_pref=float(vt.get("decel")))

    def speeds(seed: int) -> np.ndarray:
        sumo.start([check.sumo_bin("sumo"), "-n", str(net), "-a", str(add), "--step-length", "0.1",
                    "--step-method.ballistic", "true", "--no-step-log", "true", "--no-warnings", "true"])
        try:
            sumo.route.add("r", [check.EDGE])
            sumo.vehicle.add("a", "r", typeID="driver_1", depart="now", departSpeed="desired")
            hook, v = IDMNoise(0.1, seed=seed), np.empty(800)
            for k in range(800):
                sumo.simulationStep()
                hook.apply(sumo)
                v[k] = sumo.vehicle.getSpeed("a")
        finally:
            sumo.close()
        return v

    v = speeds(3)
    res = np.diff(v) / 0.1 - idm.clamp_accel(idm.idm_accel(v[:-1], np.inf, 0.0, p), v[:-1], 0.1, p)
    assert abs(res.std() / 0.5 - 1) < 0.1
    assert np.array_equal(v, speeds(3)) and not np.array_equal(v, speeds(4))


def test_cli_and_api_share_the_defaults():
    import inspect

    from sumo_pf.cli import export_vtypes as cmd
    from sumo_pf.sumo import vtypes

    sig = inspect.signature(vtypes.vtypes_tree).parameters
    assert sig["speed"].default == cmd.SPEED_DEFAULT == "relative"
    assert sig["distribution_id"].default == cmd.DISTRIBUTION_DEFAULT == vtypes.DISTRIBUTION_ID


def _vdes_params(vt) -> dict[str, str]:
    return {p.get("key"): p.get("value") for p in vt.findall("param")}


def test_desired_speed_below_the_recorded_maximum_is_raised_or_replaced(tmp_path):
    """Issue 11 on I-80: a v_des estimated in a jam, below the speed the driver entered at,
    makes SUMO brake it at once. Driver 1: interval just admits its recorded max -> raised
    to it + the margin; driver 2: interval wholly below it (a jam) -> the population's;
    driver 3: identified well above its recorded speeds -> unchanged."""
    d = _drivers(4)
    d.loc[0, ["v_des_mean", "v_des_q05", "v_des_q95"]] = (7.0, 6.6, 7.5)
    d.loc[1, ["v_des_mean", "v_des_q05", "v_des_q95"]] = (6.96, 6.73, 7.32)
    d.loc[2, ["v_des_mean", "v_des_q05", "v_des_q95"]] = (30.0, 29.0, 31.0)
    d.loc[3, "v_des_identified"] = False  # population, far above its speeds: unchanged
    csv = tmp_path / "d.csv"
    d.to_csv(csv, index=False)
    v_max = {"1": 7.4, "2": 7.9, "3": 27.0, "4": 12.0}
    out = tmp_path / "o.add.xml"
    info = export_vtypes(csv, out, speed_limit=LIMIT, recorded_max=v_max, unidentified="population")
    assert info.v_des_checked
    assert sorted(info.v_des_changes) == [("1", "recorded-max", "below-recorded-max"),
                                          ("2", "population", "jam")]
    root = etree.parse(str(out)).getroot()
    t = {i: root.find(f"vType[@id='driver_{i}']") for i in (1, 2, 3, 4)}
    p = {i: _vdes_params(t[i]) for i in t}
    pop = load_population()
    assert float(t[1].get("speedFactor")) == pytest.approx(7.4 * 1.02 / LIMIT)
    assert p[1]["speedFactor.source"] == "recorded-max" and "raised" in p[1]["speedFactor.reason"]
    assert float(p[1]["speedFactor.estimate"]) == pytest.approx(7.0 / LIMIT)
    assert float(t[2].get("speedFactor")) == pop.v_des / LIMIT > 7.9 / LIMIT
    assert p[2]["speedFactor.source"] == "population" and "wholly below" in p[2]["speedFactor.reason"]
    assert float(p[2]["sumo_pf.recorded_max_speed"]) == 7.9
    for i, v in ((3, 30.0), (4, pop.v_des)):
        assert float(t[i].get("speedFactor")) == v / LIMIT
        assert "speedFactor.reason" not in p[i] and "speedFactor.estimate" not in p[i]
    assert p[3]["speedFactor.source"] == "estimate" and p[4]["speedFactor.source"] == "population"
    # no check without the recorded speeds: the jam value stands, the Export says so
    info = export_vtypes(csv, tmp_path / "n.add.xml", speed_limit=LIMIT)
    assert not info.v_des_checked and info.v_des_changes == ()
    t2 = etree.parse(str(tmp_path / "n.add.xml")).getroot().find("vType[@id='driver_2']")
    assert float(t2.get("speedFactor")) == 6.96 / LIMIT


def test_desired_speed_the_recorded_speeds_cannot_inform_takes_the_population(tmp_path):
    d = _drivers(1)
    d.loc[0, ["v_des_mean", "v_des_q05", "v_des_q95"]] = (20.0, 18.0, 22.0)
    d.loc[0, "v_des_identified"] = True
    csv = tmp_path / "d.csv"
    d.to_csv(csv, index=False)
    # (9 / 18)^4 = 0.06 < 0.1: the IDM's free-road term never mattered at its speeds
    info = export_vtypes(csv, tmp_path / "o.add.xml", speed_limit=LIMIT, recorded_max={"1": 9.0})
    assert info.v_des_changes == (("1", "population", "never-free"),)
    info = export_vtypes(csv, tmp_path / "p.add.xml", speed_limit=LIMIT, recorded_max={"7": 9.0})
    assert info.v_des_changes == () and info.v_des_unchecked == ("1",)


def test_cli_with_scenario_counts_the_changes_without_notes_the_missing_check(tmp_path, capsys):
    from sumo_pf.scenario.folder import Scenario

    v_max = Scenario.load(SAMPLE).tracks.df.groupby("vehicle_id")["v"].max()
    d = _drivers(2)
    d["vehicle_id"] = v_max.index[:2]
    d.loc[0, ["v_des_mean", "v_des_q05", "v_des_q95"]] = v_max.iloc[0] * np.array([0.99, 0.95, 1.03])
    d.loc[1, ["v_des_mean", "v_des_q05", "v_des_q95"]] = v_max.iloc[1] * np.array([1.5, 1.4, 1.6])
    d.to_csv(tmp_path / "d.csv", index=False)
    out = tmp_path / "o.add.xml"
    argv = ["export-vtypes", str(tmp_path / "d.csv"), "--speed-limit", "29", "--out", str(out)]
    assert cli.main(argv + ["--scenario", str(SAMPLE)]) == 0
    assert "1 changed (0 estimated in a jam and 0 never near it" in capsys.readouterr().out
    vt = etree.parse(str(out)).getroot().find(f"vType[@id='driver_{v_max.index[0]}']")
    assert float(vt.get("speedFactor")) == pytest.approx(v_max.iloc[0] * 1.02 / 29)
    assert cli.main(argv + ["--force"]) == 0
    assert "not checked against the recorded speeds (that needs --scenario)" in capsys.readouterr().err


def test_unidentified_takes_the_population_or_the_posterior(tmp_path):
    from sumo_pf.sumo.vtypes import population_values, vtypes_tree

    d = _drivers(2)
    d["v_des_identified"] = [True, False]
    pop = population_values()
    for mode, want, source in (("population", pop["v_des"], "population"),
                               ("posterior", d.loc[1, "v_des_mean"], "posterior")):
        tree, _ = vtypes_tree(d, "d.csv", speed="absolute", unidentified=mode)
        t2 = tree.getroot().findall("vType")[1]
        par = {p.get("key"): p.get("value") for p in t2.iter("param")}
        assert float(t2.get("desiredMaxSpeed")) == want and par["desiredMaxSpeed.source"] == source
    with pytest.raises(InputError, match="--unidentified"):
        vtypes_tree(d, "d.csv", speed="absolute", unidentified="prior")


def _steady_table(tau: float, d_min: float, v_des: float, speeds, n: int = 30) -> pd.DataFrame:
    """A Tracks-like table: one follower per speed, n frames at its IDM equilibrium gap
    behind a leader at the same speed (plus rows steady_rows must drop)."""
    rows = []
    for i, v in enumerate(speeds):
        gap = (d_min + v * tau) / np.sqrt(1 - (v / v_des) ** 4)
        for f in range(n):
            lead, fol = 1000 + i, i
            rows.append(dict(vehicle_id=lead, frame=f, s=gap + 5.0 + v * f * 0.1, v=v, a=0.0,
                             length=5.0, leader_id=-1))
            rows.append(dict(vehicle_id=fol, frame=f, s=v * f * 0.1, v=v, a=0.0, length=5.0,
                             leader_id=lead))
    return pd.DataFrame(rows)


def test_equilibrium_fit_recovers_the_gap_law_and_needs_enough_rows():
    from sumo_pf.sumo.vtypes import STEADY_MIN_ROWS, equilibrium_fit

    v = np.linspace(5, 20, 40)
    gap = (2.5 + 1.4 * v) / np.sqrt(1 - (v / 30.0) ** 4)
    tau, d0, n = equilibrium_fit(v, gap, 30.0, 1.0, "tau-dmin")
    assert (tau, d0, n) == (pytest.approx(1.4), pytest.approx(2.5), 40)
    tau, d0, _ = equilibrium_fit(v, gap, 30.0, 2.5, "tau")  # d_min kept: tau exact
    assert (tau, d0) == (pytest.approx(1.4), 2.5)
    tau, _, _ = equilibrium_fit(v, gap, 30.0, 1.0, "tau")  # a wrong d_min: tau absorbs it
    assert tau > 1.4
    assert equilibrium_fit(v[:STEADY_MIN_ROWS - 1], gap[:STEADY_MIN_ROWS - 1], 30.0, 2.0, "tau") is None
    # rows near the desired speed say nothing about tau (free-road term): cut, so None
    assert equilibrium_fit(np.full(40, 29.5), np.full(40, 60.0), 30.0, 2.0, "tau") is None


def test_steady_rows_keep_only_steady_car_following():
    from sumo_pf.sumo.vtypes import steady_rows

    df = _steady_table(1.2, 2.0, 33.0, [10.0, 15.0])
    df.loc[(df.vehicle_id == 0) & (df.frame < 5), "a"] = 1.0  # accelerating: not steady
    df.loc[(df.vehicle_id == 1) & (df.frame < 3), "v"] = 13.0  # 2 m/s slower than its leader
    st = steady_rows(df)
    assert set(st) == {"0", "1"}  # leaders have no leader
    assert len(st["0"][0]) == 25 and len(st["1"][0]) == 27
    v, gap = st["1"]
    assert np.allclose(gap, (2.0 + 15.0 * 1.2) / np.sqrt(1 - (15.0 / 33.0) ** 4))


def test_refitted_tau_drives_at_the_recorded_gaps_the_filters_did_not(tmp_path):
    """A driver keeping 1.6 s whose filter tau is 0.8: the refitted type, behind a leader at
    the recorded speed, settles at the recorded gap; the filter's type closes it."""
    from sumo_pf.models.follower import simulate_follower
    from sumo_pf.sumo.vtypes import steady_rows, vtypes_tree

    d = _drivers(1)
    d["vehicle_id"] = 0
    d["tau_mean"], d["d_min_mean"], d["v_des_mean"] = 0.8, 2.0, 30.0
    st = steady_rows(_steady_table(1.6, 2.0, 30.0, [8.0, 12.0, 16.0]))
    # one driver seen at three speeds
    steady = {"0": tuple(np.concatenate([st[k][i] for k in ("0", "1", "2")]) for i in (0, 1))}
    gaps = {}
    for mode in ("filter", "tau"):
        tree, info = vtypes_tree(d, "d.csv", speed="absolute", steady=steady, equilibrium=mode)
        vt = tree.getroot().find("vType")
        par = {p.get("key"): p.get("value") for p in vt.iter("param")}
        p = idm.IDMParams(v_des=float(vt.get("desiredMaxSpeed")), tau=float(vt.get("tau")),
                          d_min=float(vt.get("minGap")), a_max=float(vt.get("accel")),
                          b_pref=float(vt.get("decel")))
        t = np.arange(1200) * 0.1
        s, _, _ = simulate_follower(100.0 + 12.0 * t, np.full(1200, 12.0), 5.0, 0.0, 12.0, p, 0.1)
        gaps[mode] = float(100.0 + 12.0 * t[-1] - 5.0 - np.ravel(s)[-1])
        if mode == "tau":
            assert par["tau.source"] == "equilibrium" and float(par["tau.filter"]) == 0.8
            assert par["tau.steady_rows"] == "90" and info.equilibrium_refits == 1
        else:
            assert par["tau.source"] == "estimate" and float(vt.get("tau")) == 0.8
    want = (2.0 + 12.0 * 1.6) / np.sqrt(1 - (12.0 / 30.0) ** 4)
    assert gaps["tau"] == pytest.approx(want, rel=0.01)
    assert gaps["filter"] < 0.7 * want
    with pytest.raises(InputError, match="--equilibrium"):
        vtypes_tree(d, "d.csv", speed="absolute", equilibrium="steady")


def test_cli_equilibrium_default_is_the_apis_and_needs_the_scenario(tmp_path, capsys):
    import inspect

    from sumo_pf.cli import export_vtypes as cmd
    from sumo_pf.sumo import vtypes

    assert inspect.signature(vtypes.vtypes_tree).parameters["equilibrium"].default == \
        vtypes.EQUILIBRIUM_DEFAULT == cmd.EQUILIBRIUM_DEFAULT
    out = tmp_path / "o.add.xml"
    assert cli.main(["export-vtypes", _csv(tmp_path), "--out", str(out), "--speed-limit", "29",
                     "--equilibrium", "tau"]) == 0
    assert "--equilibrium tau needs --scenario" in capsys.readouterr().err
    assert cli.main(["export-vtypes", _csv(tmp_path), "--out", str(out), "--scenario", str(SAMPLE),
                     "--speed", "absolute", "--force", "--equilibrium", "tau"]) == 0
    assert "refitted to the recorded steady-state gaps for" in capsys.readouterr().out


def test_unidentified_recorded_max_sets_an_unidentified_v_des_to_the_recorded_maximum(tmp_path):
    """--unidentified recorded-max: an unidentified v_des -> recorded max + 2 %, an
    identified one keeps its estimate; without the recorded speeds it is refused."""
    from sumo_pf.cli import export_vtypes as cmd
    from sumo_pf.sumo import vtypes

    assert vtypes.UNIDENTIFIED == cmd.UNIDENTIFIED
    assert inspect_default("unidentified") == vtypes.UNIDENTIFIED_DEFAULT == cmd.UNIDENTIFIED_DEFAULT
    d = _drivers(2)
    d.loc[0, ["v_des_mean", "v_des_q05", "v_des_q95"]] = (30.0, 29.0, 31.0)
    d.loc[1, "v_des_identified"] = False
    csv = tmp_path / "d.csv"
    d.to_csv(csv, index=False)
    v_max = {"1": 27.0, "2": 12.0}
    out = tmp_path / "o.add.xml"
    info = export_vtypes(csv, out, speed_limit=LIMIT, recorded_max=v_max, unidentified="recorded-max")
    assert info.v_des_changes == (("2", "recorded-max", "not-identified"),)
    root = etree.parse(str(out)).getroot()
    t1, t2 = (root.find(f"vType[@id='driver_{i}']") for i in (1, 2))
    assert float(t1.get("speedFactor")) == 30.0 / LIMIT
    assert float(t2.get("speedFactor")) == pytest.approx(12.0 * 1.02 / LIMIT)
    p2 = _vdes_params(t2)
    assert p2["speedFactor.source"] == "recorded-max" and "not identified" in p2["speedFactor.reason"]
    with pytest.raises(InputError, match="recorded-max needs"):
        export_vtypes(csv, tmp_path / "p.add.xml", speed_limit=LIMIT, unidentified="recorded-max")


def inspect_default(name: str):
    import inspect

    from sumo_pf.sumo import vtypes
    return inspect.signature(vtypes.vtypes_tree).parameters[name].default
