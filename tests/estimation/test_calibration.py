"""sumo_pf.fit and ``sumo-pf fit`` on real I-80 pairs."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sumo_pf.data.pairs import Pair, load_pairs, pair_files
from sumo_pf.models.population import POPULATION_FILE, load_population
from sumo_pf.models import follower as cf
from sumo_pf import cli
from sumo_pf.estimation import calibration as fit
from sumo_pf.models import idm
from sumo_pf.errors import InputError
from tests.reference.follower_numpy import numpy_path


@pytest.fixture(scope="module")
def files(shared_data: Path) -> list[Path]:
    return pair_files(shared_data / "cf_pairs" / "i80_teryzh")


def test_recovers_known_driver_behind_a_real_leader(files):
    """Synthetic follower (known IDM) behind a REAL recorded leader: the fit finds it."""
    real = cf.split_halves(load_pairs(files[:1])[0])[0]
    truth = idm.IDMParams(v_des=24.0, tau=1.3, d_min=3.0, a_max=1.1, b_pref=1.8)
    s, v, _ = cf.simulate_pair(real, truth)
    synth = Pair(name="synthetic", dt=real.dt, t=real.t, s_f=s[0], v_f=v[0], s_l=real.s_l,
                    v_l=real.v_l, leader_length=real.leader_length)
    r = fit.fit_driver(synth, n_starts=2)
    assert r.success and r.rmse < 1e-3
    got = np.array([getattr(r.params, k) for k in ("tau", "d_min", "a_max")])
    assert got == pytest.approx([1.3, 3.0, 1.1], rel=0.02)


def test_real_fit_beats_presets_and_is_deterministic(files):
    first = cf.split_halves(load_pairs(files[1:2])[0])[0]
    r = fit.fit_driver(first, seed=5)
    for name in ("default", "nlfit"):
        assert r.rmse <= fit.evaluate(first, idm.PRESETS[name])[0] + 1e-12
    assert r.rmse == pytest.approx(fit.evaluate(first, r.params)[0])
    assert r.rmspe == pytest.approx(r.rmse / first.gap.mean())
    for k, (lo, hi) in fit.BOUNDS.items():
        assert lo <= getattr(r.params, k) <= hi
    assert fit.fit_driver(first, seed=5).params == r.params


def test_population_fit_is_one_set_for_all(files):
    halves = [cf.split_halves(p)[0] for p in load_pairs(files[:3])]
    pop = fit.fit_population(halves, n_starts=2)
    assert pop.n_drivers == 3 and pop.n == sum(h.n for h in halves)
    total = np.sqrt(np.sum([fit.evaluate(h, pop.params)[0] ** 2 * h.n for h in halves]) / pop.n)
    assert pop.rmse == pytest.approx(total)
    # it minimises the TOTAL: no worse than either preset over the three drivers
    for name in ("default", "nlfit"):
        e = [fit.evaluate(h, idm.PRESETS[name])[0] ** 2 * h.n for h in halves]
        assert pop.rmse <= np.sqrt(np.sum(e) / pop.n)


def test_cli_writes_population_and_drivers_table_identically(tmp_path, files):
    args = ["fit", "--pairs", str(files[2]), str(files[3]), "--out", str(tmp_path / "pop.json"),
            "--per-driver", str(tmp_path / "d.csv"), "--starts", "1"]
    assert cli.main(args) == 0
    first = ((tmp_path / "pop.json").read_bytes(), (tmp_path / "d.csv").read_bytes())
    doc = json.loads(first[0])
    assert doc["n_drivers"] == 2 and set(doc) >= {"params", "source", "rmse", "method"}
    assert doc["inputs"] == [files[2].name, files[3].name]  # what tests/test_split.py reads
    assert load_population(tmp_path / "pop.json") == idm.IDMParams.from_mapping(doc["params"])
    table = pd.read_csv(tmp_path / "d.csv")
    assert {"vehicle_id", "n_obs", "ess", "log_evidence", "estimable"} <= set(table.columns)
    assert {"tau_mean", "tau_std", "tau_q05", "tau_q95"} <= set(table.columns)
    assert (table["tau_q05"] <= table["tau_mean"]).all() and (table["tau_mean"] <= table["tau_q95"]).all()
    assert cli.main(args) == 2  # existing outputs are never overwritten without --force
    assert cli.main([*args, "--force"]) == 0
    assert ((tmp_path / "pop.json").read_bytes(), (tmp_path / "d.csv").read_bytes()) == first


def test_committed_population_file_is_valid():
    p = load_population()
    doc = json.loads(POPULATION_FILE.read_text())
    assert "sumo-pf fit" in doc["source"] and doc["n_drivers"] > 50
    assert all(lo <= getattr(p, k) <= hi for k, (lo, hi) in fit.BOUNDS.items())


def test_bad_inputs(tmp_path, capsys):
    bad = tmp_path / "pop.json"
    bad.write_text('{"params": {"v_des": 30, "tau": -1, "d_min": 2, "a_max": 1, "b_pref": 2}}')
    with pytest.raises(InputError, match="tau"):
        load_population(bad)
    bad.write_text("not json")
    with pytest.raises(InputError):
        load_population(bad)
    assert cli.main(["fit", "--pairs", str(tmp_path / "none"), "--out", str(tmp_path / "o.json")]) == 2
    assert "error" in capsys.readouterr().err and not (tmp_path / "o.json").exists()


def test_kernel_and_numpy_oracle_fit_the_same_driver(files):
    """The kernel changes speed, not results: it and the numpy oracle reach the same
    optimum (the simulations agree to ~1e-14; numpy's vectorised pow is not libm's, so not
    to the bit), and the kernel is deterministic to the last bit."""
    first = cf.split_halves(load_pairs(files[4:5])[0])[0]
    with numpy_path():
        ref = fit.fit_driver(first, seed=1, n_starts=2)
    got = fit.fit_driver(first, seed=1, n_starts=2)
    assert got.rmse == pytest.approx(ref.rmse, rel=1e-9)
    for k in idm.PARAM_NAMES:
        assert getattr(got.params, k) == pytest.approx(getattr(ref.params, k), rel=1e-5)
    assert fit.fit_driver(first, seed=1, n_starts=2).params == got.params
    # a population (D padded drivers) through the kernel equals the numpy oracle too
    halves = [cf.split_halves(p)[0] for p in load_pairs(files[:3])]
    prob = fit._Problem(halves)
    X = np.array([[25.0, 1.2, 2.5, 1.0, 1.5], [12.0, 0.6, 4.0, 2.5, 3.0]])
    kern = prob.residuals(X)
    with numpy_path():
        np.testing.assert_allclose(kern, prob.residuals(X), rtol=0, atol=1e-11)
