"""The declared development / evaluation split (sumo_pf.data.split) holds for what was
actually trained, fitted and tuned: the inputs recorded beside each fitted artefact and
each choosing tool's output are development files only, and the periods are disjoint.

The core checks read only committed files (the artefacts' recorded inputs); the check that
the recorded names are what the files hold needs ../shared (``shared_data``)."""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sumo_pf.data import split
from sumo_pf.models.population import POPULATION_FILE

ROOT = Path(__file__).resolve().parents[1]
BLACKBOX_FILE = ROOT / "sumo_pf" / "models" / "fitted" / "blackbox_mlp.npz"
LEARNED_FILE = ROOT / "sumo_pf" / "models" / "fitted" / "learned_gru.npz"
#: tools that chose a setting, with their committed tables (an "Inputs" list each)
CHOOSING_TABLES = (ROOT / "tools" / "tune_config.txt", ROOT / "tools" / "compare_likelihood.txt",
                   ROOT / "tools" / "tune_memory.txt", ROOT / "tools" / "tune_prediction.txt",
                   ROOT / "tools" / "train_learned.txt")
#: a follower of I-80 16:00-16:15 that is a target of the benchmark's I-80 scenario 8
EVALUATED = ("ngsim_final_I80_trajectories-0400pm-0415pm_runfinal_I80_trajectories-"
             "0400pm-0415pm_f479_l470_00017.csv")


def population_inputs() -> list[str]:
    return json.loads(POPULATION_FILE.read_text(encoding="utf-8"))["inputs"]


def blackbox_inputs(path: Path = BLACKBOX_FILE) -> list[str]:
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["meta_json"]))
    return meta["training_data"]["files_used"]


def table_inputs(path: Path) -> list[str]:
    """The file names listed under a table's "Inputs" heading (development only)."""
    text = path.read_text(encoding="utf-8")
    head = re.search(r"^Inputs \(development[^\n]*\n", text, flags=re.M)
    assert head, f"{path.name} lists no development inputs"
    names = []
    for line in text[head.end():].splitlines():
        if not line.startswith("- "):
            break
        names.append(line[2:].strip())
    return names


def recorded(what: str) -> list[str]:
    """The inputs recorded by ``what``: "population", "blackbox" or a table's file name."""
    if what == "population":
        return population_inputs()
    if what == "blackbox":
        return blackbox_inputs()
    if what == "learned":  # the learned predictor's record has the black box's layout
        return blackbox_inputs(LEARNED_FILE)
    return table_inputs(ROOT / "tools" / what)


RECORDS = ("population", "blackbox", "learned", *(p.name for p in CHOOSING_TABLES))


def test_development_and_evaluation_periods_are_disjoint_in_time():
    dev, ev = split.development_periods(), split.evaluation_periods()
    assert dev and ev
    for d in dev:
        # real development data needs a stated clock time; synthetic scenes have none
        assert d.minutes() is not None or d.location.startswith("synthetic"), d.name
        for e in ev:
            assert not split.periods_overlap(d, e), (d.name, e.name)
    # the benchmark's I-80 data (Coifman-Li, 16:00-16:15) ends 45 min before development begins
    i80_eval = split.period("i80-1600")
    assert max(e for _, e in [i80_eval.minutes()]) <= min(d.minutes()[0] for d in dev if d.minutes())
    # a period that overlaps is caught (the check can fail)
    assert split.periods_overlap(split.period("i80-1700"),
                                 split.Period("x", split.period("i80-1700").location, "17:10",
                                              "17:20", split.EVALUATION, ()))


def test_rule_refuses_evaluation_and_unknown_files():
    assert split.role_of_pair_file(EVALUATED) == split.EVALUATION
    assert split.check_training_inputs([EVALUATED]) and split.check_training_inputs(["x.csv"])
    key = split.pair_key(EVALUATED)
    assert (key.tag, key.follower, key.leader) == ("0400pm-0415pm", 479, 470)


@pytest.mark.parametrize("what", RECORDS)
def test_recorded_training_inputs_are_development_only(what):
    names = recorded(what)
    assert names, f"{what} records no inputs"
    assert split.check_training_inputs(names) == []
    assert EVALUATED not in names
    # no (period, follower) of evaluation: every follower is from a development period
    dev_tags = {p.pair_tag for p in split.development_periods()}
    assert {split.pair_key(n).tag for n in names} <= dev_tags


def test_population_records_one_input_per_driver():
    doc = json.loads(POPULATION_FILE.read_text(encoding="utf-8"))
    assert len(doc["inputs"]) == doc["n_drivers"]


def test_recorded_names_are_what_the_files_hold(shared_data):
    """Each recorded input exists and the extraction's own manifest puts it in the period
    its name says (so a renamed evaluation file could not pass as development); the
    evaluated follower 479 behind 470 is a 16:00-16:15 pair of the same folder."""
    folder = shared_data / "cf_pairs" / "i80_teryzh"
    man = pd.read_csv(folder / "manifest.csv", dtype=str)
    src_of = {Path(p).name: s for p, s in zip(man["path"], man["src"])}
    for what in RECORDS:
        for n in recorded(what):
            assert (folder / "train" / n).exists(), (what, n)
            if n in src_of:
                assert split.pair_key(src_of[n]).tag == split.pair_key(n).tag, (what, n)
            head = (folder / "train" / n).read_text(encoding="utf-8").splitlines()[0]
            assert head.startswith("t,x_follower"), (what, n)
    assert split.pair_key(src_of[EVALUATED]).tag == "0400pm-0415pm"


def test_benchmark_report_says_which_datasets_are_evaluation():
    """bench/REPORT.md's generator names each dataset's role from the split."""
    from types import SimpleNamespace

    from sumo_pf.evaluation.report import split_statement

    unit = lambda ds, d: SimpleNamespace(dataset=ds, scenario_dir=d)  # noqa: E731
    res = SimpleNamespace(units=[unit("us101", "/c/us101/USA_US101-1_1_T-1"),
                                 unit("us101", "/c/us101/USA_US101-9_1_T-1"),
                                 unit("i80", "/c/i80/i80-0400-0415_camera6_coifman-li_part1"),
                                 unit("mine", "/c/mine/recording-7")])
    text = split_statement(res)
    lines = {ln.split("`")[1]: ln for ln in text.splitlines() if ln.startswith("- `")}
    assert "**evaluation**" in lines["us101"] and "**evaluation**" in lines["i80"]
    assert "16:00-16:15" in lines["i80"]
    assert "not in the declared split" in lines["mine"]
