"""tools/compare_likelihood.py: its rule (spacing better beyond the interval, no closed-loop
bin worse beyond it), its configurations are the CLI's, and the committed table's choice is
the shipped default of each configuration."""
from __future__ import annotations

import argparse
import importlib.util
import re
from pathlib import Path

from sumo_pf.cli.estimate import filter_config

ROOT = Path(__file__).resolve().parents[1]


def _tool():
    spec = importlib.util.spec_from_file_location("compare_likelihood", ROOT / "tools" / "compare_likelihood.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _row(name: str, mean: float, dlo: float, dhi: float) -> dict:
    return {"name": name, "mean": mean, "dlo": dlo, "dhi": dhi}


def test_rule_needs_spacing_below_zero_and_no_bin_worse():
    cl = _tool()
    rows = [_row("clamped", 5.0, 0.0, 0.0), _row("plain", 4.0, -0.9, -0.1), _row("auto", 3.0, -0.5, 0.2)]
    fine = {"plain": {"all": (-0.1, -0.2, -0.01), "steady": (0.0, -0.1, 0.1)},
            "auto": {"all": (-0.1, -0.2, -0.01)}}
    assert cl.decide("clamped", rows, fine)[0] == "plain"  # auto's spacing interval holds 0
    worse = {**fine, "plain": {**fine["plain"], "accelerating": (0.1, 0.01, 0.2)}}
    assert cl.decide("clamped", rows, worse)[0] == "clamped"  # one bin worse beyond its interval
    both = [rows[0], rows[1], _row("auto", 3.0, -0.5, -0.05)]
    assert cl.decide("clamped", both, fine)[0] == "auto"  # the lowest spacing mean of those passing


def test_configurations_are_the_clis_and_start_with_the_shipped_default():
    cl = _tool()
    base = dict(particles=500, meas_std=None, final_moves=None, mode="default", v_des_prior=None,
                move="model", noise=None)
    for name, params in (("recommended", None), ("params-all", "all")):
        for lk in ("clamped", "plain", "auto"):
            cli = filter_config(argparse.Namespace(**base, params=params, likelihood=lk))
            assert cl.configuration(name, lk) == cli
        inc, cfgs = cl.candidates(name)
        assert inc == filter_config(argparse.Namespace(**base, params=params, likelihood=None)).likelihood
        assert list(cfgs)[0] == inc and set(cfgs) == {"clamped", "plain", "auto"}


def test_committed_choice_is_the_shipped_default():
    cl = _tool()
    text = (ROOT / "tools" / "compare_likelihood.txt").read_text(encoding="utf-8")
    chosen = dict(re.findall(r"^Chosen for (\S+): \*\*(\w+)\*\*", text, flags=re.M))
    assert set(chosen) == set(cl.CONFIGURATIONS)
    for name, lk in chosen.items():
        assert cl.configuration(name).likelihood == lk, f"{name}: the table chose {lk}; re-run or change the default"
