"""``run --others idm --others-preset estimated``: every other vehicle drives in SUMO with
its own particle-filter estimate (the population fit where it has none), exactly as
sumo_pf.models.idm / follower.simulate_follower with those parameters, deterministically.

Real data: the committed NGSIM I-80 scenario ``scenarios/i80-sample``; what SUMO does is
read back from SUMO itself through ``predict(on_step=...)``.
"""
from __future__ import annotations

import json
from collections import defaultdict

import numpy as np
import pandas as pd
import pytest
from lxml import etree

from sumo_pf import cli
from sumo_pf.models import follower as cf
from sumo_pf.models import idm
from sumo_pf.evaluation.prediction import predict
from sumo_pf.models.population import POPULATION_FILE
from sumo_pf.models.population import load_population
from sumo_pf.scenario.folder import Scenario

from tests.helpers import ROOT

pytestmark = pytest.mark.usefixtures("sumo")

SAMPLE = ROOT / "scenarios" / "i80-sample"
RUN = dict(targets=10, history=3, horizon=4, seed=1, others="idm", others_preset="estimated",
           model_options={"n_particles": 100}, progress=False)


@pytest.fixture(scope="module")
def sample() -> Scenario:
    assert SAMPLE.exists(), f"committed fixture {SAMPLE} is missing"
    return Scenario.load(SAMPLE)


class _Probe:
    """Reads, for every vehicle in SUMO at every step, its type and what SUMO's IDM saw."""

    def __init__(self) -> None:
        self.rec: dict[tuple[str, int], dict] = {}

    def __call__(self, ls, k: int) -> None:
        v, vt = ls.vehicle, ls.vehicletype
        for vid in v.getIDList():
            t = v.getTypeID(vid)
            lead = v.getLeader(vid, 1000.0)
            has = bool(lead and lead[0])
            self.rec[(vid, k)] = dict(
                type=t, x=v.getPosition(vid)[0], v=v.getSpeed(vid), a=v.getAcceleration(vid),
                lead=lead[0] if has else None,
                gap=lead[1] + v.getMinGap(vid) if has else np.inf,
                v_lead=v.getSpeed(lead[0]) if has else np.nan,
                tau=vt.getTau(t), accel=vt.getAccel(t), decel=vt.getDecel(t),
                min_gap=vt.getMinGap(t), length=vt.getLength(t), speed_factor=v.getSpeedFactor(vid))


@pytest.fixture(scope="module")
def probed(sample, tmp_path_factory):
    probe = _Probe()
    out = tmp_path_factory.mktemp("est") / "run"
    r = predict(sample, "idm-pf", out=out, on_step=probe, **RUN)
    return r, probe.rec, out


def _params(m: dict, vid: str) -> idm.IDMParams:
    own = m["others_types"]["params"].get(vid)
    return idm.IDMParams.from_mapping(own) if own else load_population(POPULATION_FILE)


def test_every_other_vehicle_drives_its_own_estimated_type(probed, sample):
    r, rec, out = probed
    m = r.metrics
    ot = m["others_types"]
    targets = {str(t) for t in m["targets"]}
    first = sample.tracks.df.drop_duplicates("vehicle_id").set_index("vehicle_id")
    others_t0 = {vid for (vid, k) in rec if k == 0 and vid not in targets}
    entering = {vid for (vid, k) in rec if vid not in targets and vid not in others_t0}
    # every vehicle present at t0 had history here: all got a posterior, none fell back
    assert ot["estimated"] == len(others_t0) > 10
    assert ot["population_present_at_t0"] == 0
    assert ot["population_entering_after_t0"] == len(entering) > 0
    assert set(ot["params"]) == others_t0
    # the estimates differ between drivers (not one preset in disguise)
    assert len({round(p["tau"], 6) for p in ot["params"].values()}) == len(others_t0)
    for (vid, k), st in rec.items():
        if vid in targets:
            continue
        p = _params(m, vid)
        assert st["type"] == ("est_" if vid in others_t0 else "pop_") + vid
        assert st["tau"] == pytest.approx(float(p.tau), abs=1e-12)
        assert st["min_gap"] == pytest.approx(float(p.d_min), abs=1e-12)
        assert st["accel"] == pytest.approx(float(p.a_max), abs=1e-12)
        assert st["decel"] == pytest.approx(float(p.b_pref), abs=1e-12)
        assert st["length"] == pytest.approx(float(first.loc[int(vid), "length"]), abs=1e-9)
        assert st["speed_factor"] == 1.0
    # the additional file SUMO loaded is written beside the metrics
    root = etree.parse(str(out / "others.add.xml")).getroot()
    ids = {e.get("id") for e in root.iter("vType")}
    assert {f"est_{v}" for v in others_t0} <= ids and {f"pop_{v}" for v in entering} <= ids
    assert json.loads((out / "metrics.json").read_text())["others_types"]["estimated"] == ot["estimated"]


def test_others_accelerate_exactly_as_numpy_idm_with_their_params(probed):
    r, rec, _ = probed
    m = r.metrics
    targets = {str(t) for t in m["targets"]}
    worst, n, n_led = 0.0, 0, 0
    for (vid, k), st in rec.items():
        nxt = rec.get((vid, k + 1))
        if vid in targets or nxt is None:
            continue
        p = _params(m, vid)
        v = np.array([st["v"]])
        a = idm.clamp_accel(idm.idm_accel(v, np.array([st["gap"]]), np.array([st["v_lead"]]), p),
                            v, m["dt"], p)[0]
        worst = max(worst, abs(a - nxt["a"]))
        n += 1
        n_led += st["lead"] is not None
    assert n > 500 and n_led > 300  # really exercised car following
    assert worst < 1e-9


def test_follower_of_a_target_equals_simulate_follower(probed, sample):
    r, rec, _ = probed
    m = r.metrics
    H = m["steps"]
    targets = {str(t) for t in m["targets"]}
    leaders = defaultdict(set)
    for (vid, k), st in rec.items():
        leaders[vid].add(st["lead"])
    followers = [v for v, ls in leaders.items() if v not in targets and len(ls) == 1
                 and next(iter(ls)) in targets and all((v, k) in rec for k in range(H + 1))]
    assert followers  # this seed has vehicles behind a model-driven target all along
    tr = r.trajectories
    length = sample.tracks.df.groupby("vehicle_id")["length"].first()
    for fid in followers:
        lid = int(next(iter(leaders[fid])))
        lt = tr[tr["vehicle_id"] == lid].sort_values("step")
        s, v, _ = cf.simulate_follower(lt["s_sim"].to_numpy(), lt["v_sim"].to_numpy(),
                                       float(length[lid]), rec[(fid, 0)]["x"],
                                       rec[(fid, 0)]["v"], _params(m, fid), m["dt"])
        xs = np.array([rec[(fid, k)]["x"] for k in range(H + 1)])
        vs = np.array([rec[(fid, k)]["v"] for k in range(H + 1)])
        assert np.abs(s[0] - xs).max() < 1e-9
        assert np.abs(v[0] - vs).max() < 1e-9


def test_same_seed_same_outputs_and_targets_unchanged_by_the_others(sample, tmp_path):
    kw = {**RUN, "targets": 3, "horizon": 2}
    outs = []
    for name in ("a", "b"):
        predict(sample, "idm-pf", out=tmp_path / name, **kw)
        m = json.loads((tmp_path / name / "metrics.json").read_text())
        m.pop("runtime_s", None)  # in timings.json since issue 12
        outs.append(m)
    assert outs[0] == outs[1]
    for f in ("others.add.xml", "fcd.xml"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes()
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "a" / "trajectories.parquet"),
                                  pd.read_parquet(tmp_path / "b" / "trajectories.parquet"))
    # the others' estimates draw from their own stream: the targets' estimates are the same
    # as with a preset for the others, only the scene around them changes
    preset = predict(sample, "idm-pf", **{**kw, "others_preset": "default"}).metrics
    assert preset["model_info"]["params"] == outs[0]["model_info"]["params"]
    assert "others_types" not in preset
    assert preset["rmse_position_m"] != outs[0]["rmse_position_m"]


def test_cli_accepts_estimated_and_refuses_misuse_in_one_line(sample, tmp_path, capsys):
    base = ["run", "--scenario", str(SAMPLE), "--model", "idm-default", "--targets", "3",
            "--horizon", "2", "--seed", "1", "--particles", "50"]
    assert cli.main([*base, "--others", "idm", "--others-preset", "estimated",
                     "--out", str(tmp_path / "ok")]) == 0
    assert "own estimated IDM type" in capsys.readouterr().out
    assert json.loads((tmp_path / "ok" / "metrics.json").read_text())["others_preset"] == "estimated"
    assert (tmp_path / "ok" / "others.add.xml").exists()
    for extra, message in ((["--others-preset", "estimated"], "needs --others idm"),
                           (["--others", "idm", "--others-preset", "guessed"], "estimated")):
        assert cli.main([*base, *extra, "--out", str(tmp_path / "bad")]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and message in lines[0]
        assert not (tmp_path / "bad").exists()
