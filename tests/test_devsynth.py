"""The whole-scene development set (tools/make_devsynth.py, tools/tune_scene.py): the
generator's driver memory keeps the i.i.d. draws' bits when off, lane changes become smooth
manoeuvres, and the committed choice lists development inputs only."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

from sumo_pf.data import split
from sumo_pf.sumo.synth import SynthSpec, draw_vehicles

ROOT = Path(__file__).resolve().parents[1]


def _tool(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_memory_off_keeps_the_draws_and_on_draws_rho_in_its_range():
    off = draw_vehicles(SynthSpec(seed=3, duration=60.0))
    on = draw_vehicles(SynthSpec(seed=3, duration=60.0, rho=(0.2, 0.9)))
    assert "rho" not in off  # truth.csv keeps its columns without memory
    assert off.equals(on.drop(columns="rho"))  # the other draws keep their bits
    assert on["rho"].between(0.2, 0.9).all() and on["rho"].std() > 0.1


def test_lane_change_becomes_a_smooth_manoeuvre_centred_on_the_switch():
    mk = _tool("make_devsynth")
    t = np.arange(0, 20, 0.1)
    d = np.where(t < 10.05, -1.8, -5.5)
    out = mk.smooth_lane_changes(d, t, np.random.default_rng(0))
    assert np.all(np.abs(np.diff(out)) < 0.3)             # no jump of a lane width
    assert np.all(np.diff(out) <= 1e-12)                  # monotone, one direction
    assert out[0] == -1.8 and out[-1] == -5.5
    mid = np.interp(10.05, t, out)
    assert abs(mid - (-1.8 - 5.5) / 2) < 0.1              # half-way at SUMO's switch
    moving = t[np.abs(out - d) > 1e-9]
    assert 2.9 <= moving.max() - moving.min() + 0.1 <= 5.1  # lasts U(3, 5) s


def test_tune_scene_inputs_are_development_scenes():
    text = (ROOT / "tools" / "tune_scene.txt").read_text(encoding="utf-8")
    names = [ln[2:].strip() for ln in text.split("Inputs (development", 1)[1].splitlines()[1:]
             if ln.startswith("- ")][:len(split.DEVSYNTH_SEEDS)]
    assert names == [f"devsynth-s{s:02d}.txt" for s in split.DEVSYNTH_SEEDS]
    for n in names:
        assert split.period_of_source(n).role == split.DEVELOPMENT
    assert set(split.DEVSYNTH_SEEDS) <= set(split.DEVELOPMENT_SYNTHETIC_SEEDS)


def test_lc_params_off_keeps_the_draws_and_on_draws_each_in_its_range():
    import pytest

    from sumo_pf.errors import InputError
    from sumo_pf.sumo.synth import check_spec

    off = draw_vehicles(SynthSpec(seed=3, duration=60.0))
    lc = (("lcSpeedGain", 1.0, 20.0), ("lcAssertive", 1.0, 5.0))
    on = draw_vehicles(SynthSpec(seed=3, duration=60.0, lc_params=lc))
    assert off.equals(on.drop(columns=["lcSpeedGain", "lcAssertive"]))
    for name, lo, hi in lc:
        assert on[name].between(lo, hi).all() and on[name].std() > 0.1 * (hi - lo)
    assert not np.allclose(on["lcSpeedGain"], on["lcAssertive"])  # not one draw twice
    for bad in ((("lcSpeed", 1.0, 2.0),), (("lcAssertive", 3.0, 2.0),), (("lcAssertive", 1.0),)):
        with pytest.raises(InputError, match="lc_params"):
            check_spec(SynthSpec(lc_params=bad))


def test_devsynth_lc_is_a_declared_development_set_of_its_own():
    mk = _tool("make_devsynth")
    seeds, settings = mk.SETS["devsynth-lc"]
    assert seeds == split.DEVSYNTH_LC_SEEDS
    assert not set(seeds) & set(split.DEVSYNTH_SEEDS)
    assert set(seeds) <= set(split.DEVELOPMENT_SYNTHETIC_SEEDS)
    assert settings["lc_params"] and settings["flow"] < mk.SPEC["flow"]
    for s in seeds:
        assert split.period_of_source(f"devsynth-lc-s{s:02d}.txt").name == "devsynth-lc"
        assert split.period_of_source(f"devsynth-lc-s{s:02d}").role == split.DEVELOPMENT
    assert split.period_of_source("devsynth-s40.txt").name == "devsynth"


def test_tune_lateral_scene_inputs_are_development_scenes_and_its_choice_is_shipped():
    from sumo_pf.evaluation.controllers import IDM_LATERAL

    text = (ROOT / "tools" / "tune_lateral_scene.txt").read_text(encoding="utf-8")
    names = [ln[2:].strip() for ln in text.split("Inputs (development", 1)[1].split("\n\n")[0]
             .splitlines()[1:] if ln.startswith("- ")]
    assert names == ([f"devsynth-lc-s{s:02d}.txt" for s in split.DEVSYNTH_LC_SEEDS]
                     + [f"devsynth-s{s:02d}.txt" for s in split.DEVSYNTH_SEEDS])
    for n in names:
        assert split.period_of_source(n).role == split.DEVELOPMENT
    chosen = [ln for ln in text.splitlines() if ln.startswith("Chosen: ")][-1]
    assert f"lateral={IDM_LATERAL}," in chosen
