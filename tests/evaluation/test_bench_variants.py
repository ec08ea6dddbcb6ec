"""``sumo-pf bench --noise/--lateral``: one labelled row per value of each model the option
applies to, the options reach the model (the rows differ where the model differs and agree
where it ignores them), and an option no listed model takes is one line, exit 2."""
from __future__ import annotations

import pandas as pd
import pytest

from sumo_pf.cli import main
from sumo_pf.errors import InputError
from sumo_pf.evaluation import benchmark as B
from tests.helpers import FIXTURES

CSV = FIXTURES / "ngsim" / "i80_coifman-li_frames1000-1299.csv"


def test_variants_label_each_value_and_parse_back():
    labels = B.model_variants(["idm-pf", "const-speed", "idm-default"], noise=("iid", "ar1"),
                              lateral=("none", "intent"))
    assert labels == ["idm-pf[noise=iid,lateral=none]", "idm-pf[noise=iid,lateral=intent]",
                      "idm-pf[noise=ar1,lateral=none]", "idm-pf[noise=ar1,lateral=intent]",
                      "const-speed",  # the reference of every ratio keeps its own
                      "idm-default[lateral=none]", "idm-default[lateral=intent]"]
    assert B.parse_variant(labels[1]) == ("idm-pf", {"noise": "iid", "lateral": "intent"})
    assert B.parse_variant("const-speed") == ("const-speed", {})
    assert B.model_variants(["idm-pf", "const-speed"]) == ["idm-pf", "const-speed"]
    assert B.model_variants(["idm-pf"], view_end=("free",), lateral=("none",)) == [
        "idm-pf[lateral=none,view_end=free]"]
    assert B.parse_variant("idm-pf[lateral=none,view_end=free]")[1] == {"lateral": "none",
                                                                        "view_end": "free"}


@pytest.mark.parametrize("kw, option", [({"noise": ("iid",)}, "--noise"),
                                        ({"lateral": ("none",)}, "--lateral"),
                                        ({"view_end": ("free",)}, "--view-end")])
def test_an_option_no_model_takes_is_refused(kw, option):
    with pytest.raises(InputError, match=option):
        B.model_variants(["const-speed", "blackbox"], **kw)


@pytest.mark.parametrize("args, message", [
    (["--models", "const-speed", "--noise", "iid"], "--noise applies to idm-pf"),
    (["--models", "idm-pf", "--noise", "iid,gauss"], "argument --noise: must be one or more"),
    (["--models", "idm-pf", "--lateral", "none,none"], "argument --lateral: lists a value twice"),
])
def test_cli_refuses_in_one_line(tmp_path, capsys, args, message):
    out = tmp_path / "r"
    rc = main(["bench", "--no-progress", "--dataset", f"i80={CSV}", *args, "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and message in err[0], err
    assert not out.exists()


@pytest.mark.slow
@pytest.mark.usefixtures("sumo")
def test_lateral_variants_reach_the_model(tmp_path):
    """idm-default (no estimation: fast) with lateral none and intent: none keeps every
    target's t0 offset, so its lateral error is the recording's drift; the labelled rows
    stand in the report beside constant speed's."""
    ds = B.Dataset.parse(f"i80={CSV}")
    models = B.model_variants(["idm-default", "const-speed"], lateral=("none", "const"))
    B.bench([ds], tmp_path / "out", n_scenarios=1, n_targets=3, history=1.0, horizon=2.0,
            others=("replay",), progress=False, samples=0, models=models,
            cache=tmp_path / "cache")
    res = pd.read_csv(tmp_path / "out" / "results.csv")
    lat = res[res["metric"] == "rmse_lateral_5s"].set_index("model")["value"]
    assert set(lat.index) == {"idm-default[lateral=none]", "idm-default[lateral=const]",
                              "const-speed"}
    # const extrapolates the lateral speed as constant speed does: the same lateral error
    assert lat["idm-default[lateral=const]"] == pytest.approx(lat["const-speed"])
    report = (tmp_path / "out" / "REPORT.md").read_text()
    assert "| idm-default[lateral=none] |" in report


def test_idm_models_keep_the_offset_by_default_and_take_intent_on_request():
    """The default chosen by tools/tune_scene.py (IDM_LATERAL): no lateral model."""
    from sumo_pf.evaluation import controllers as C
    from sumo_pf.models.lateral import IntentLateral

    assert C.IDM_LATERAL == "none"
    assert C.make("idm-default").lateral is None
    assert isinstance(C.make("idm-default", lateral="intent").lateral, IntentLateral)
    assert C.make("const-speed").lateral is not None  # constant speed keeps its own
