"""K posterior samples per target (sumo_pf.evaluation.samples): the metrics on hand-made
samples against known values, and on SUMO that K = 1 is the single-sample path, that the
K samples are reproducible bit for bit, and that a deterministic model is refused."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sumo_pf.cli import main
from sumo_pf.evaluation import samples as S

# --------------------------------------------------------------------------- the maths


def test_rank_interval_is_exact_for_k_plus_1_a_multiple_of_20():
    assert S.rank_interval(19) == (0, 18, 0.9)
    assert S.rank_interval(39) == (1, 37, 0.9)
    lo, hi, level = S.rank_interval(9)  # no exact 90 %: the range, 8/10
    assert (lo, hi) == (0, 8) and level == pytest.approx(0.8)
    assert math.isnan(S.rank_interval(1)[2])


def test_covered_counts_the_ends_and_refuses_missing_values():
    samples = np.arange(1.0, 20.0)[:, None] * np.ones((1, 5))  # K = 19: 1..19
    truth = np.array([0.5, 1.0, 10.0, 19.0, np.nan])
    assert np.array_equal(S.covered(samples, truth)[:4], [0.0, 1.0, 1.0, 1.0])
    assert math.isnan(S.covered(samples, truth)[4])
    assert S.covered(samples[:, :1], np.array([19.5]))[0] == 0.0


def test_a_calibrated_predictor_covers_90_percent():
    """Truth and K = 19 samples from the same distribution: the rank interval holds the
    truth 90 % of the time (18/20); an off-by-one in the ranks would give 80 % or 95 %."""
    rng = np.random.default_rng(0)
    n = 40_000
    draws = rng.standard_normal((20, n)) * rng.uniform(0.5, 3.0, n)
    cov = S.covered(draws[:19], draws[19]).mean()
    assert abs(cov - 0.90) < 0.006
    gauss = S.gaussian_covered(draws[:19], draws[19], floor=1e-9).mean()
    assert 0.85 < gauss < 0.90  # the Gaussian interval from 19 samples is a little narrow


def test_nll_is_the_gaussian_density_with_the_sample_sd_and_its_floor():
    a = math.sqrt(2.0)  # samples [-a, a]: mean 0, sd (ddof 1) 2
    nll = S.nll(np.array([[-a], [a]]), np.array([2.0]), floor=0.1)[0]
    assert nll == pytest.approx(0.5 * math.log(2 * math.pi) + math.log(2.0) + 0.5)
    same = S.nll(np.full((5, 1), 3.0), np.array([3.1]), floor=0.1)[0]  # no spread: the floor
    assert same == pytest.approx(0.5 * math.log(2 * math.pi) + math.log(0.1) + 0.5)


def test_min_ade_and_fde_on_hand_made_samples():
    s = np.array([[0.0], [1.0], [2.0]])
    d = np.zeros((3, 1))
    x = np.array([[[0.0], [1.0], [2.0]],     # exact: ADE 0, FDE 0
                  [[0.0], [2.0], [4.0]],     # errors 1, 2: ADE 1.5, FDE 2
                  [[0.0], [1.0], [1.5]]])    # errors 0, 0.5: ADE 0.25, FDE 0.5
    y = np.zeros_like(x)
    y[2, 1:, 0] = [3.0, 0.0]                 # sample 2 sideways by 3 m at step 1: error 3
    ade, fde = S.ade_fde(x, y, s, d)
    assert np.allclose(ade[:, 0], [0.0, 1.5, 1.75]) and np.allclose(fde[:, 0], [0.0, 2.0, 0.5])
    rec = {"s": s, "d": d, "v": np.ones((3, 1))}
    r = S.target_records(x[1:], y[1:], np.ones_like(x[1:]), rec, [("0.1s", 0), ("0.2s", 1)], [7])[0]
    assert r["min_ade"] == pytest.approx(1.5) and r["min_fde"] == pytest.approx(0.5)
    assert r["K"] == 2 and r["vehicle_id"] == 7
    # the mean prediction at 0.2 s: x (4 + 1.5) / 2 = 2.75, y 0: error 0.75
    assert r["mean_error_0.2s"] == pytest.approx(0.75)


def test_one_deterministic_run_has_errors_and_no_spread():
    s = np.array([[0.0, 0.0], [1.0, 1.0]])
    rec = {"s": s, "d": np.zeros((2, 2)), "v": np.ones((2, 2))}
    x = (s + np.array([0.0, 2.0]))[None]
    r = S.target_records(x, np.zeros_like(x), np.ones_like(x), rec, [("1s", 0)], [1, 2])
    assert [q["min_ade"] for q in r] == [0.0, 2.0] and [q["min_fde"] for q in r] == [0.0, 2.0]
    assert all(math.isnan(q[f"{k}_1s"]) for q in r for k in ("cover_s", "nll_s", "nll_v"))
    summ = S.summary(r, ["1s"])
    assert summ["cover_s_1s"] is None and summ["nll_s_1s"] is None
    assert summ["rmse_mean_1s"] == pytest.approx(math.sqrt(2.0))


def test_wilson_matches_published_values():
    # 95 % Wilson intervals (Newcombe 1998, Table I style): 0/10 and 5/10
    assert S.wilson(0, 10, 0.95) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert S.wilson(5, 10, 0.95) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    lo, hi = S.wilson(18, 20)
    assert lo < 0.9 < hi


def test_coverage_interval_respects_scenarios_that_share_a_scene():
    """Ten scenarios of ten targets, five all covered and five not: 50 of 100 targets, but
    in truth ten independent outcomes. Wilson over targets (n = 100) is +-0.08; the
    scenario bootstrap is about as wide as ten draws (sd 0.16: +-0.26), deterministically.
    Targets that vary within every scenario give nearly Wilson again."""
    hits = np.repeat([1.0, 0.0] * 5, 10)
    scenes = np.repeat(np.arange(10), 10)
    w_lo, w_hi = S.wilson(50, 100)
    lo, hi = S.coverage_interval(hits, scenes)
    assert (lo, hi) == S.coverage_interval(hits, scenes)  # seeded: the same ends
    assert hi - lo > 2.5 * (w_hi - w_lo) and lo < 0.5 < hi
    assert 0.15 <= lo <= 0.3 and 0.7 <= hi <= 0.85  # ten draws of 0 or 1: steps of 0.1
    mixed = np.tile([1.0, 0.0], 50)  # every scenario half covered: no between-scene spread
    assert S.coverage_interval(mixed, scenes) == pytest.approx((w_lo, w_hi))
    assert S.coverage_interval(hits, np.zeros(100)) == (w_lo, w_hi)  # one scene: Wilson
    recs = [{"K": 19, "mean_error_1s": 1.0, "cover_s_1s": h, "scenario": int(c)}
            for h, c in zip(hits, scenes)]
    summ = S.summary(recs, ["1s"])["cover_s_1s"]
    assert summ["interval"] == [lo, hi] and summ["scenarios"] == 10 and summ["n"] == 100


def test_summary_pools_coverage_with_its_interval():
    recs = [{"K": 19, "min_ade": 1.0, "min_fde": 2.0, "mean_ade": 1.0, "mean_fde": 2.0,
             "mean_error_1s": e, "cover_s_1s": c, "cover_v_1s": 1.0, "gcover_s_1s": c,
             "nll_s_1s": 1.0, "nll_v_1s": 0.5, "sd_s_1s": 0.3}
            for e, c in [(1.0, 1.0), (3.0, 0.0), (1.0, 1.0), (1.0, 1.0)]]
    s = S.summary(recs, ["1s"])
    assert s["cover_s_1s"]["coverage"] == 0.75 and s["cover_s_1s"]["n"] == 4
    assert s["cover_s_1s"]["interval"] == list(S.wilson(3, 4))  # one scenario: Wilson
    assert s["cover_s_1s"]["scenarios"] == 1
    assert s["rmse_mean_1s"] == pytest.approx(math.sqrt(12 / 4))
    assert s["interval_level"] == 0.9


def test_sample_streams_are_distinct_and_declared():
    a, b = S.sample_rng(5, 1).random(4), S.sample_rng(5, 2).random(4)
    assert not np.array_equal(a, b)
    assert np.array_equal(a, np.random.default_rng([5, 3, 1]).random(4))
    with pytest.raises(ValueError):
        S.sample_rng(5, 0)


# --------------------------------------------------------------------------- on SUMO
OPTS = {"n_particles": 64}


@pytest.fixture(scope="module")
def scenario():
    pytest.importorskip("libsumo", reason="libsumo is not installed")
    from sumo_pf.scenario.folder import Scenario
    from tests.helpers import ROOT

    return Scenario.load(ROOT / "scenarios" / "i80-sample")


def test_one_sample_is_the_single_sample_path_and_k_samples_repeat_bit_for_bit(scenario):
    from sumo_pf.evaluation.prediction import predict

    kw = dict(targets=3, seed=3, history=3.0, horizon=3.0)
    single = predict(scenario, "idm-pf", sample=True, progress=False, fcd_output=False,
                     isolate=False, model_options=OPTS, **kw)
    one = S.run_samples(scenario, "idm-pf", 1, model_options=OPTS, isolate=False, **kw)
    three = S.run_samples(scenario, "idm-pf", 3, model_options=OPTS, isolate=False, **kw)
    again = S.run_samples(scenario, "idm-pf", 3, model_options=OPTS, isolate=True, **kw)
    tr = single.trajectories
    assert one.selection == single.selection
    assert np.array_equal(one.x[0], tr["s_sim"].to_numpy().reshape(one.x.shape[1:]))
    assert np.array_equal(one.v[0], tr["v_sim"].to_numpy().reshape(one.v.shape[1:]))
    assert np.array_equal(three.x[0], one.x[0])  # sample 0 does not depend on K
    assert not np.array_equal(three.x[1], three.x[2])  # own streams: other draws
    for a, b in ((three.x, again.x), (three.v, again.v)):  # in-process = isolated child
        assert np.array_equal(a, b)


def test_run_refuses_samples_of_a_deterministic_model(tmp_path, capsys, scenario):
    rc = main(["run", "--model", "const-speed", "--samples", "3", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "cannot draw samples" in err
    assert not (tmp_path / "o").exists()


def test_run_writes_the_k_samples_into_metrics_json(tmp_path, capsys, scenario):
    import json

    out = tmp_path / "o"
    rc = main(["run", "--model", "idm-pf", "--samples", "3", "--particles", "64", "--targets", "2",
               "--seed", "3", "--horizon", "2", "--no-fcd", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0 and "K = 3 samples" in text
    m = json.loads((out / "metrics.json").read_text())
    s = m["samples"]
    assert [r["vehicle_id"] for r in s["per_target"]] == m["targets"]  # the run's own targets
    assert s["K"] == 3 and s["checkpoints"] == ["1s", "2s"] and len(s["per_target"]) == 2
    assert s["interval_level"] == pytest.approx(0.5)  # K = 3: the range is a 50 % interval
    assert s["min_fde"] <= s["mean_fde"] and 0 <= s["cover_s_2s"]["coverage"] <= 1


def test_run_samples_with_estimated_others_estimates_each_other_driver_once(tmp_path, capsys,
                                                                          scenario, monkeypatch):
    """The K loops and the point run share one estimate of the others (the same types as
    the point run alone computes): before, ``run --samples`` estimated every other driver
    twice."""
    from sumo_pf.evaluation import others

    calls = []
    real = others.others_types
    monkeypatch.setattr(others, "others_types", lambda *a, **k: calls.append(1) or real(*a, **k))
    base = ["run", "--model", "idm-pf", "--particles", "32", "--targets", "2", "--seed", "3",
            "--horizon", "1", "--no-fcd", "--others", "idm", "--others-preset", "estimated"]
    assert main([*base, "--samples", "2", "--out", str(tmp_path / "k")]) == 0
    assert len(calls) == 1
    assert main([*base, "--out", str(tmp_path / "one")]) == 0
    capsys.readouterr()
    assert len(calls) == 2
    assert ((tmp_path / "k" / "others.add.xml").read_bytes()
            == (tmp_path / "one" / "others.add.xml").read_bytes())
