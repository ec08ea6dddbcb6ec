"""LiveEstimator without SUMO (frames fed by hand): the worker thread gives the bits of the
in-thread filter, refuses bad frames at once, and a bad frame changes nothing."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

import sumo_pf
from sumo_pf.errors import InputError
from sumo_pf.evaluation.live import LiveEstimator
from sumo_pf.sumo.live import Frame

DT = 0.1


def _frames(steps: int = 120, cars: int = 5) -> list[Frame]:
    """A platoon of ``cars`` cars on one lane (each the next one's leader); the third car
    leaves at step 70, car "x" joins at the back at step 30."""
    rng = np.random.default_rng(7)
    out = []
    names = [f"c{i}" for i in range(cars)]
    s = {k: 25.0 * (cars - i) for i, k in enumerate(names)}
    v = {k: 20.0 + i % 5 for i, k in enumerate(names)}
    for n in range(1, steps + 1):
        if n == 30:
            s["x"], v["x"] = min(s.values()) - 30.0, 21.0
        if n == 70:
            del s["c2"], v["c2"]
        for j, k in enumerate(s):
            v[k] = max(0.0, v[k] + DT * (0.3 * math.sin(0.05 * n + j) + 0.2 * rng.standard_normal()))
            s[k] += DT * v[k]
        ids = sorted(s, key=lambda k: -s[k])
        fr = Frame(round(n * DT, 6), [], [], [], [], [], [], [])
        for j, k in enumerate(ids):
            fr.ids.append(k)
            fr.s.append(s[k])
            fr.v.append(v[k])
            fr.length.append(4.5)
            lead = ids[j - 1] if j else None
            fr.lead_s.append(s[lead] if lead else math.nan)
            fr.lead_v.append(v[lead] if lead else math.nan)
            fr.lead_length.append(4.5 if lead else math.nan)
        out.append(fr)
    return out


def _run(frames: list[Frame], background: bool) -> pd.DataFrame:
    live = LiveEstimator(None, sumo_pf.default_config(n_particles=30), seed=3, dt=DT, background=background)
    for fr in frames:
        live.feed(fr)
    st = live.status()
    assert st["steps"] == len(frames) and st["vehicles_seen"] == len(frames[-1].ids) + 1
    return live.drivers()


@pytest.mark.parametrize("cars", [5, 300])  # 300: the caller's thread runs chunks of rows
def test_the_worker_thread_gives_the_same_bits(cars, monkeypatch):
    from sumo_pf.estimation.online import RUNNER_CHUNK
    from sumo_pf.evaluation import live

    frames = _frames(cars=cars)
    ref = _run(frames, background=False)
    helped = []
    real = live._Share.help
    monkeypatch.setattr(live._Share, "help", lambda self: helped.append(r := real(self)) or r)
    got = _run(frames, background=True)
    pd.testing.assert_frame_equal(got, ref, check_exact=True)
    assert ref["estimable"].any() and ref["n_steps"].sum() > 50 * cars
    assert any(helped) == (cars >= 2 * RUNNER_CHUNK)


@pytest.mark.parametrize("background", [True, False])
def test_bad_frames_are_refused_at_once_and_change_nothing(background):
    frames = _frames()
    ref = _run(frames, background=False)
    live = LiveEstimator(None, sumo_pf.default_config(n_particles=30), seed=3, dt=DT, background=background)
    for k, fr in enumerate(frames):
        live.feed(fr)
        if k == 50:
            with pytest.raises(InputError, match="not after the previous frame"):
                live.feed(fr)  # the same step again: time does not move
            back = Frame(**{**fr.__dict__, "time": fr.time - DT})
            with pytest.raises(InputError, match="not after the previous frame"):
                live.feed(back)
        if k == 60:
            nxt = frames[k + 1]
            twice = Frame(nxt.time, nxt.ids + nxt.ids[:1], *(x + x[:1] for x in (
                nxt.s, nxt.v, nxt.lead_s, nxt.lead_v, nxt.lead_length, nxt.length)))
            with pytest.raises(InputError, match="appears twice"):
                live.feed(twice)
    assert live.steps == len(frames)
    pd.testing.assert_frame_equal(live.drivers(), ref, check_exact=True)


def test_an_error_in_the_worker_is_raised_by_the_next_call(monkeypatch):
    frames = _frames(20)
    live = LiveEstimator(None, sumo_pf.default_config(n_particles=30), seed=3, dt=DT)
    live.feed(frames[0])
    live.sync()  # frame 0 applied before the update breaks (the worker may not have run yet)

    def broken(*args, **kwargs):
        raise InputError("broken update")

    monkeypatch.setattr(live.estimator, "update", broken)
    live.feed(frames[1])
    with pytest.raises(InputError, match="broken update"):
        live.sync()
    with pytest.raises(InputError, match="broken update"):  # and nothing more is applied
        live.feed(frames[2])
