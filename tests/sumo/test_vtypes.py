"""sumo_pf.sumo.vtypes / ``sumo-pf export-vtypes``: drivers table -> SUMO IDM vTypes.

Round trip: a driver fitted on a real I-80 pair, exported, loaded into SUMO with ``-a``
and driven behind the recorded leader reproduces ``carfollowing.simulate_follower``.
"""
from __future__ import annotations


import numpy as np
import pandas as pd
import pytest
from lxml import etree

from sumo_pf.data.pairs import load_pairs, pair_files
from sumo_pf.models import follower as cf
from sumo_pf import cli
from sumo_pf.estimation import calibration as fit
from sumo_pf.cli.fit import driver_rows
from sumo_pf.errors import InputError
from sumo_pf.sumo.vtypes import export_vtypes, read_drivers

from tests.helpers import run_sumo


def _table(rows: list[dict]) -> pd.DataFrame:
    return pd.DataFrame(rows)


def _row(vid, estimable=True, n_obs=100, **p):
    base = {"vehicle_id": vid, "n_obs": n_obs, "ess": 50.0, "log_evidence": -12.5,
            "estimable": estimable}
    for k, v in p.items():
        base.update({f"{k}_mean": v, f"{k}_std": 0.1, f"{k}_q05": v * 0.9, f"{k}_q95": v * 1.1})
    return base


@pytest.mark.parametrize("dt", [0.1])
def test_roundtrip_exported_type_in_sumo_matches_numpy(tmp_path, shared_data, dt):
    pair = load_pairs(pair_files(shared_data / "cf_pairs" / "i80_teryzh")[4:5])[0]
    first, _ = cf.split_halves(pair)
    res = fit.fit_driver(first, n_starts=1)
    drivers = tmp_path / "drivers.csv"
    driver_rows([first], [res]).to_csv(drivers, index=False, float_format="%.17g")
    add = tmp_path / "drivers.add.xml"
    info = export_vtypes(drivers, add, step_length=dt, length=4.5, speed="absolute")
    assert info.type_ids == ("driver_0",)
    p = res.params
    L = float(pair.leader_length[0])
    sumo = run_sumo(tmp_path, dt, add, "driver_0", pair.s_f[0], pair.v_f[0], pair.n,
                    (pair.s_l, pair.v_l), L, v_cap=p.v_des)
    s, v, _ = cf.simulate_pair(pair, p)
    assert np.abs(s[0] - sumo["fs"]).max() < 1e-6
    assert np.abs(v[0] - sumo["fv"]).max() < 1e-6


def test_document_content_skips_and_defaults(tmp_path):
    csv = tmp_path / "d.csv"
    _table([_row(7, v_des=25.0, tau=1.1, b_pref=2.1, sigma=0.4, d_min=2.5),
            _row(8, estimable=False, v_des=20.0),
            _row(9, n_obs=300, v_des=28.0, tau=0.9, d_min=1.5, b_pref=1.9, sigma=0.2)]).to_csv(
        csv, index=False)
    info = export_vtypes(csv, tmp_path / "o.add.xml", weights="n_obs", speed="absolute")
    assert info.type_ids == ("driver_7", "driver_9") and info.skipped == (("8", "not estimable"),)
    root = etree.parse(str(tmp_path / "o.add.xml")).getroot()
    v9 = root.find("vType[@id='driver_9']")
    assert v9.get("carFollowModel") == "IDM" and float(v9.get("tau")) == 0.9
    # missing a_max -> the idm-fit population's value, said so in a param
    from sumo_pf.models.population import load_population
    assert float(v9.get("accel")) == load_population().a_max
    assert v9.find("param[@key='accel.source']").get("value") == "population"
    assert v9.find("param[@key='tau.source']").get("value") == "estimate"
    assert float(root.find("vType[@id='driver_7']/param[@key='sigma_idm']").get("value")) == 0.4
    probs = [float(m.get("probability")) for m in root.find("vTypeDistribution")]
    assert probs == pytest.approx([0.25, 0.75])
    assert "d.csv" in root[0].text  # the comment names the source


@pytest.mark.parametrize("change,column", [
    ({"tau_mean": float("nan")}, "tau_mean"),
    ({"b_pref_mean": -1.0}, "b_pref_mean"),
    ({"estimable": "maybe"}, "estimable"),
    # values SUMO would load with other behaviour than the table's drivers (issue 12)
    ({"tau_mean": -0.5}, "tau_mean"),
    ({"v_des_mean": 0.0}, "v_des_mean"),
    ({"v_des_mean": -3.0}, "v_des_mean"),
    ({"v_des_mean": 1e12}, "v_des_mean"),  # above the schema's top speed (would raise maxSpeed)
    ({"v_des_mean": float("nan")}, "v_des_mean"),
    ({"d_min_mean": float("inf")}, "d_min_mean"),
    ({"sigma_mean": -0.1}, "sigma_mean"),
    ({"n_obs": 0}, "n_obs"),
    ({"width": 5.0}, "width"),  # outside the schema's 0.5-4 m
    ({"width": -1.0}, "width"),
    ({"width": float("nan")}, "width"),  # never silently replaced by --width
    ({"length": 0.1}, "length"),
    ({"length": 1e302}, "length"),
])
def test_bad_values_name_row_and_column(tmp_path, change, column):
    rows = [_row(1, v_des=25.0, tau=1.0, b_pref=2.0, sigma=0.3, d_min=2.0),
            _row(2, v_des=25.0, tau=1.0, b_pref=2.0, sigma=0.3, d_min=2.0)]
    for r in rows:
        r.update(length=4.5, width=1.8)
    rows[1].update(change)
    csv = tmp_path / "d.csv"
    _table(rows).to_csv(csv, index=False)
    out = tmp_path / "o.add.xml"
    with pytest.raises(InputError) as e:
        export_vtypes(csv, out, speed_limit=29.06)
    assert e.value.row == 3 and e.value.column == column and not out.exists()


def test_bad_table_value_is_one_line_exit_2_naming_file_row_column(tmp_path, capsys):
    rows = [_row(1, v_des=25.0, tau=1.0), _row(2, v_des=25.0, tau=-1.0)]
    csv = tmp_path / "d.csv"
    _table(rows).to_csv(csv, index=False)
    out = tmp_path / "o.add.xml"
    assert cli.main(["export-vtypes", str(csv), "--out", str(out), "--speed-limit", "29"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "d.csv" in err and "3" in err and "tau_mean" in err, err
    assert not out.exists()


@pytest.mark.parametrize("kw", [{"step_length": 1e12}, {"step_length": 1e-4}, {"length": 1e12},
                                {"length": 0.2}, {"width": 4.5}, {"width": float("nan")}])
def test_api_refuses_sizes_and_step_outside_the_schemas_ranges(tmp_path, kw):
    csv = tmp_path / "d.csv"
    _table([_row(1, v_des=25.0)]).to_csv(csv, index=False)
    out = tmp_path / "o.add.xml"
    with pytest.raises(InputError, match="must be from"):
        export_vtypes(csv, out, speed_limit=29.06, **kw)
    assert not out.exists()


def test_missing_columns_and_cli_exit_code(tmp_path, capsys):
    csv = tmp_path / "d.csv"
    pd.DataFrame({"vehicle_id": [1], "n_obs": [3]}).to_csv(csv, index=False)
    with pytest.raises(InputError, match="estimable"):
        read_drivers(csv)
    out = tmp_path / "o.add.xml"
    assert cli.main(["export-vtypes", str(csv), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "d.csv" in err and not out.exists()


def test_vtype_element_is_the_one_writer_with_sumos_exact_idm_attributes():
    from sumo_pf.sumo.vtypes import vtype_element

    root = etree.Element("additional")
    p = {"v_des": 21.5, "tau": 0.8, "d_min": 2.5, "a_max": 1.0, "b_pref": 1.5, "sigma": 0.0,
         "delta": 4.0}
    e = vtype_element(root, "est_7", p, 0.04, 4.2, 1.7, vclass="truck")
    a = dict(e.attrib)
    assert a["vClass"] == "truck" and a["carFollowModel"] == "IDM"
    assert float(a["tau"]) == 0.8 and float(a["minGap"]) == 2.5
    assert float(a["desiredMaxSpeed"]) == 21.5 and float(a["maxSpeed"]) >= 21.5
    # what makes SUMO's IDM the textbook one (sumo-facts): no speed noise, step-wide actions
    assert (a["speedFactor"], a["speedDev"]) == ("1", "0")
    assert float(a["actionStepLength"]) == float(a["stepping"]) == 0.04
    assert (float(a["length"]), float(a["width"])) == (4.2, 1.7)
    assert "vClass" not in vtype_element(root, "x", p, 0.1, 4.5, 1.8).attrib



def test_scenario_and_closed_loop_types_come_from_the_one_writer():
    """The scenario's vtypes file and the others' types (--others idm) carry the same IDM
    attributes, formatted the same way, as export-vtypes: they are built by vtype_element."""
    from sumo_pf.evaluation.others import idm_types_xml
    from sumo_pf.models.idm import PRESETS
    from sumo_pf.scenario.folder import Scenario
    from sumo_pf.sumo.files import vtypes_xml
    from sumo_pf.sumo.vtypes import vtype_element
    from tests.helpers import ROOT

    sc = Scenario.load(ROOT / "scenarios" / "i80-sample")
    p = {"v_des": 30.0, "tau": 1.0, "d_min": 2.0, "a_max": 3.0, "b_pref": 2.0}
    core = set(vtype_element(etree.Element("additional"), "x", p, 0.1, 4.5, 1.8).attrib)
    scenario = etree.fromstring(vtypes_xml(sc.tracks.df, sc.dt).encode())
    others = etree.fromstring(idm_types_xml(sc.tracks, PRESETS["default"], sc.dt).xml.encode())
    for tree, extra in ((scenario, {"vClass", "guiShape", "sigma", "lcCooperativeSpeed"}),
                        (others, {"vClass"})):
        types = list(tree.iter("vType"))
        assert types
        for e in types:
            assert set(e.attrib) == core | extra
            assert (e.get("accel"), e.get("decel"), e.get("tau")) == ("3.0", "2.0", "1.0")
            assert e.get("stepping") == e.get("actionStepLength") == repr(sc.dt)
            assert float(e.get("length")) == round(float(e.get("length")), 3)
