"""The online estimator: frame by frame equals the batch filter with one stream per
vehicle (bit for bit), resumes bit for bit, and refuses or counts bad input."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import sumo_pf
from sumo_pf.errors import InputError
from sumo_pf.estimation.online import OnlineEstimator, estimate_by_vehicle, frames_of
from sumo_pf.estimation.pf.observations import from_tracks

F0, F1 = 1000, 1120  # 12 s of the committed Coifman-Li cut: vehicles enter and leave


@pytest.fixture(scope="module")
def tracks(fixtures):
    return sumo_pf.read(fixtures / "ngsim" / "i80_coifman-li_frames1000-1299.csv")


def _cfg(**kw):
    return sumo_pf.default_config(n_particles=40, final_moves=0, meas_std=0.3, **kw)


def _online(tracks, cfg, seed=2, frames=None, **kw) -> OnlineEstimator:
    kw.setdefault("view_end", tracks.road.s_max)  # the section's end, as from_tracks
    est = OnlineEstimator(cfg, dt=tracks.dt, seed=seed, **kw)
    for g in (frames or frames_of(tracks, F0, F1)).values():
        est.update(g)
    est.finish()
    return est


def test_frame_by_frame_equals_the_batch_bit_for_bit(tracks):
    cfg = _cfg()  # the recommended configuration (v_des prior: a one-second warm-up)
    ref = estimate_by_vehicle(from_tracks(tracks, F0, F1), cfg, seed=2).drivers
    est = _online(tracks, cfg, capacity=8)
    got = est.drivers()
    pd.testing.assert_frame_equal(got, ref, check_exact=True)
    assert got["n_steps"].sum() > 1000 and got["estimable"].any()
    # memory: vehicles that left are rows, not particles
    assert len(est.present) == tracks.df[tracks.df.frame == F1].shape[0]
    assert est._cap < len(got)


def test_a_subset_with_leaders_outside_it_equals_the_batch(tracks):
    cfg = _cfg(v_des_prior=None, params=("v_des", "tau", "sigma"))
    ids = sorted(tracks.df[tracks.df.frame.between(F0, F1)].vehicle_id.unique())[::3]
    ref = estimate_by_vehicle(from_tracks(tracks, F0, F1, ids), cfg, seed=5).drivers
    got = _online(tracks, cfg, seed=5, vehicles=ids).drivers()
    pd.testing.assert_frame_equal(got, ref, check_exact=True)


def test_each_driver_does_not_depend_on_the_others(tracks):
    cfg = _cfg()
    vid = int(tracks.df[tracks.df.frame == F0].vehicle_id.iloc[3])
    alone = _online(tracks, cfg, vehicles=[vid]).drivers()
    full = _online(tracks, cfg).drivers()
    pd.testing.assert_frame_equal(alone, full[full.vehicle_id == vid].reset_index(drop=True),
                                  check_exact=True)


def test_saved_and_resumed_equals_uninterrupted(tracks, tmp_path):
    cfg = sumo_pf.default_config(n_particles=30)  # the default: meas_std auto, warm-up 4 s
    frames = list(frames_of(tracks, F0, F1).values())
    whole = _online(tracks, cfg).drivers()
    est = OnlineEstimator(cfg, dt=tracks.dt, seed=2, view_end=tracks.road.s_max)
    path = tmp_path / "state.npz"
    for k, g in enumerate(frames):
        est.update(g)
        if k in (3, 45, 90):  # during warm-ups, with departed rows, late
            est.save(path)
            est = OnlineEstimator.load(path)
    est.finish()
    pd.testing.assert_frame_equal(est.drivers(), whole, check_exact=True)
    assert not list(tmp_path.glob(".*tmp"))  # atomic: no temporaries left


def test_posterior_has_particles_while_present_and_the_row_after(tracks):
    est = OnlineEstimator(_cfg(noise="ar1"), dt=tracks.dt, seed=0)
    frames = frames_of(tracks, F0, F1)
    for g in frames.values():
        est.update(g)
    now = est.present[0]
    post = est.posterior(now)
    # the four recommended parameters and the ar1 noise's rho
    assert post.theta.shape == (40, 4 + 1) and np.isclose(post.weights.sum(), 1.0)
    assert post.row["vehicle_id"] == now
    gone = sorted(set(tracks.df[tracks.df.frame.between(F0, F1)].vehicle_id) - set(est.present))[0]
    assert est.posterior(gone).theta is None
    with pytest.raises(InputError, match="not been seen"):
        est.posterior(10**9)


def _frame(tracks, f):
    return tracks.df[tracks.df.frame == f].copy()


def test_bad_frames_are_refused_and_change_nothing(tracks):
    cfg = _cfg()
    clean = _online(tracks, cfg).drivers()
    est = OnlineEstimator(cfg, dt=tracks.dt, seed=2, view_end=tracks.road.s_max)
    frames = frames_of(tracks, F0, F1)
    for f, g in frames.items():
        if f == F0 + 20:
            with pytest.raises(InputError, match="appears twice"):
                est.update(pd.concat([g, g.iloc[:1]]))
            with pytest.raises(InputError, match="time must move forward"):
                est.update(_frame(tracks, f - 2))
            bad = g.copy()
            bad.loc[bad.index[0], "frame"] = f + 1
            with pytest.raises(InputError, match="one frame number"):
                est.update(bad)
        est.update(g)
    est.finish()
    pd.testing.assert_frame_equal(est.drivers(), clean, check_exact=True)


def test_reappearing_vehicle_is_an_error_or_a_counted_skip(tracks):
    frames = frames_of(tracks, F0, F0 + 40)
    vid = int(frames[F0].vehicle_id.iloc[0])
    holed = {f: (g[g.vehicle_id != vid] if f == F0 + 10 else g) for f, g in frames.items()}
    est = OnlineEstimator(_cfg(), dt=tracks.dt)
    with pytest.raises(InputError, match=f"vehicle {vid} reappears"):
        for g in holed.values():
            est.update(g)
    est = OnlineEstimator(_cfg(), dt=tracks.dt, on_reappear="skip")
    for g in holed.values():
        est.update(g)
    assert est.skipped["reappeared"] == 30
    row = est.drivers().set_index("vehicle_id").loc[vid]
    assert row["n_obs"] == 10  # the first stay only


def test_missing_leaders_and_nan_states_are_counted_as_the_batch_treats_them(tracks):
    df = tracks.df.copy()
    rng = np.random.default_rng(0)
    win = df.index[df.frame.between(F0, F1) & (df.leader_id >= 0)]
    df.loc[rng.choice(win, 40, replace=False), "leader_id"] = 987654  # named, not in the data
    nan_rows = rng.choice(df.index[df.frame.between(F0 + 1, F1 - 1)], 15, replace=False)
    df.loc[nan_rows, "v"] = np.nan
    bad = sumo_pf.Tracks(df=df, meta=tracks.meta, road=tracks.road)
    cfg = _cfg()
    ref = estimate_by_vehicle(from_tracks(bad, F0, F1), cfg, seed=2).drivers
    est = _online(bad, cfg, frames=frames_of(bad, F0, F1))
    pd.testing.assert_frame_equal(est.drivers(), ref, check_exact=True)
    assert est.skipped["leader_missing"] >= 40 - 2 and est.skipped["nan_state"] == 15
    assert np.isfinite(ref.loc[ref.estimable, "tau_mean"]).all()


def test_settings_that_need_the_whole_window_are_refused():
    with pytest.raises(InputError, match="default mode"):
        OnlineEstimator(sumo_pf.default_config("paper"))
    with pytest.raises(InputError, match="move='model'"):
        OnlineEstimator(sumo_pf.default_config(move="mh"))
    with pytest.raises(InputError, match="integers"):
        OnlineEstimator(_cfg()).update({"vehicle_id": np.array([1.5]), "s": [0.0], "v": [1.0]})


def test_a_position_jump_ends_the_vehicle_as_if_its_data_stopped(tracks):
    """A teleport (here: a replayed vehicle taken 5 km off the road, as scenario FCD files
    end a vehicle) is no driving: the vehicle is summarised at its last plausible frame, the
    jump and later rows are counted, and nothing else changes."""
    cfg = _cfg()
    win = tracks.df[tracks.df.frame.between(F0, F1)]
    counts = win.groupby("vehicle_id").frame.count()
    vid = int(counts.index[counts.to_numpy() == F1 - F0 + 1][0])  # present all along
    cut = F0 + 60
    frames = frames_of(tracks, F0, F1)
    jumped = {}
    for f, g in frames.items():
        g = g.copy()
        if f >= cut:
            g.loc[g.vehicle_id == vid, "s"] += 5000.0
        jumped[f] = g
    stopped = {f: (g if f < cut else g[g.vehicle_id != vid]) for f, g in frames.items()}
    a = _online(tracks, cfg, frames=jumped)
    b = _online(tracks, cfg, frames=stopped)
    pd.testing.assert_frame_equal(a.drivers(), b.drivers(), check_exact=True)
    n_after = sum(int((g.vehicle_id == vid).sum()) for f, g in frames.items() if f >= cut)
    assert a.skipped["position_jump"] == 1 and a.skipped["after_position_jump"] == n_after - 1


def test_driver_memory_online_equals_the_batch_and_resumes(tracks, tmp_path):
    """noise="ar1": the deviation is one more latent state, stepped, saved and resumed."""
    cfg = _cfg(noise="ar1")
    ref = estimate_by_vehicle(from_tracks(tracks, F0, F1), cfg, seed=3).drivers
    got = _online(tracks, cfg, seed=3, capacity=8).drivers()
    pd.testing.assert_frame_equal(got, ref, check_exact=True)
    assert "rho_mean" in got and got["rho_mean"].notna().any()
    est = OnlineEstimator(cfg, dt=tracks.dt, seed=3, capacity=8,
                          view_end=tracks.road.s_max)
    path = tmp_path / "state.npz"
    for k, g in enumerate(frames_of(tracks, F0, F1).values()):
        est.update(g)
        if k == 50:
            est.save(path)
            est = OnlineEstimator.load(path)
    est.finish()
    pd.testing.assert_frame_equal(est.drivers(), ref, check_exact=True)
