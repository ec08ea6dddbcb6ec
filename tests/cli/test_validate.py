"""`sumo-pf validate` on the bundled sample with a tiny type file: the page, the metrics,
the count of vehicles drawn from the distribution, and one-line errors (exit 2)."""
from __future__ import annotations

import json

import pytest

from sumo_pf.cli import main

from tests.helpers import SAMPLE

OWN = [50, 61, 66]


def type_file(path, vids):
    """A type file as a user makes it: a small drivers table through export-vtypes."""
    rows = "".join(f"{v},100,50.0,-10.0,true,{20 + i},1.2,2.5\n" for i, v in enumerate(vids))
    table = path.with_suffix(".csv")
    table.write_text("vehicle_id,n_obs,ess,log_evidence,estimable,v_des_mean,tau_mean,d_min_mean\n" + rows)
    assert main(["export-vtypes", str(table), "--scenario", str(SAMPLE), "--out", str(path), "--force"]) == 0
    return path


@pytest.mark.slow  # eight SUMO runs and four figures: ~10-25 s on a loaded 2-core machine
def test_validate_writes_page_and_metrics(sumo, tmp_path, capsys):
    types = type_file(tmp_path / "types.xml", OWN)
    capsys.readouterr()
    out = tmp_path / "val"
    args = ["validate", "--scenario", str(SAMPLE), "--types", str(types), "--out", str(out),
            "--repeats", "2", "--seed", "5"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "3 with their own type, 85 drawn from the distribution" in printed
    m = json.loads((out / "metrics.json").read_text())
    assert m["info"]["with_own_type"] == 3 and m["info"]["from_distribution"] == 85
    assert list(m["models"]) == ["per-driver", "distribution", "population", "sumo-default", "idm-default"]
    assert [r["seed"] for r in m["runs"]["distribution"]] == [5, 6]
    assert len(m["runs"]["idm-default"]) == 1  # no seed changes it
    for model in m["models"].values():
        for k in ("speed", "headway", "gap"):
            d = model[k]["ks"]
            assert 0 <= d["min"] <= d["mean"] <= d["max"] <= 1
    page = (out / "REPORT.md").read_text()
    assert "**85 do not and draw from the distribution**" in page
    for fig in ("fig_distributions.png", "fig_fundamental.png", "fig_headway_lanes.png",
                "fig_lane_changes.png"):
        assert f"]({fig})" in page and (out / fig).stat().st_size > 1000
    assert (out / "study" / "distribution.seed6.rou.xml").exists()
    # an existing --out is refused without --force, and nothing else is touched
    before = (out / "metrics.json").read_bytes()
    assert main(args) == 2
    assert "exists; pass --force" in capsys.readouterr().err
    assert (out / "metrics.json").read_bytes() == before


def _one_line_error(capsys, args, expected):
    assert main(args) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and expected in err, err


@pytest.mark.parametrize("case", ["no-scenario", "no-types", "mismatch", "unwritable"])
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, case):
    types = type_file(tmp_path / "types.xml", OWN)
    capsys.readouterr()
    out = str(tmp_path / "val")
    base = ["validate", "--scenario", str(SAMPLE), "--types", str(types), "--out", out]
    if case == "no-scenario":
        _one_line_error(capsys, [*base[:2], str(tmp_path / "absent"), *base[3:]], "absent")
    elif case == "no-types":
        (tmp_path / "empty.xml").write_text("<additional/>\n")
        _one_line_error(capsys, [*base[:4], str(tmp_path / "empty.xml"), *base[5:]],
                        "defines no vType")
    elif case == "mismatch":
        other = type_file(tmp_path / "other.xml", [999991, 999992])
        _one_line_error(capsys, [*base[:4], str(other), *base[5:]], "names a vehicle of the scenario")
    else:
        (tmp_path / "a-file").write_text("x")
        _one_line_error(capsys, [*base[:6], str(tmp_path / "a-file" / "val")], "a-file")
    assert not (tmp_path / "val").exists()
