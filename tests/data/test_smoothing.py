"""Smoothing: exactness on polynomials, noise recovery with a seeded generator, segments,
and the real Coifman-Li fixture."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sumo_pf.data.readers import read
from sumo_pf.data.smoothing import noise_std, residuals, smooth

DT = 0.1


def _track(s: np.ndarray, vid: int = 1, frame0: int = 0, d: np.ndarray | None = None) -> pd.DataFrame:
    n = len(s)
    return pd.DataFrame({"vehicle_id": vid, "frame": frame0 + np.arange(n), "s": s,
                         "d": np.full(n, -5.0) if d is None else d, "v": 0.0, "a": 0.0})


@pytest.mark.parametrize("method", ["savgol", "ema"])
def test_linear_motion_is_kept_exactly(method):
    t = np.arange(60) * DT
    df = _track(10.0 + 12.5 * t)
    out = smooth(df, method, DT)
    np.testing.assert_allclose(out["s"], df["s"], atol=1e-9)  # also at both ends
    np.testing.assert_allclose(out["v"], 12.5, atol=1e-9)
    np.testing.assert_allclose(out["a"], 0.0, atol=1e-7)


def test_savgol_keeps_a_cubic_and_ema_a_parabola_inside():
    t = np.arange(80) * DT
    s = 3.0 + 8.0 * t + 0.4 * t**2 - 0.05 * t**3
    np.testing.assert_allclose(smooth(_track(s), "savgol", DT)["s"], s, atol=1e-9)
    # EMA of a parabola: symmetric weights keep it up to a constant bias c * s''; the
    # central difference of the smoothed positions still gives the exact speed
    q = 3.0 + 8.0 * t + 0.4 * t**2
    out = smooth(_track(q), "ema", DT)
    inner = slice(20, 60)
    np.testing.assert_allclose(out["v"].to_numpy()[inner], (8.0 + 0.8 * t)[inner], atol=1e-9)


@pytest.mark.parametrize("method", ["savgol", "ema"])
def test_noise_is_recovered(method):
    rng = np.random.default_rng(42)
    t = np.arange(400) * DT
    truth = 5.0 + 15.0 * t + 2.0 * np.sin(0.3 * t)
    sigma = 0.3
    df = _track(truth + rng.normal(0.0, sigma, len(t)))
    est = noise_std(df, DT, method)
    assert 0.6 * sigma < est < 1.1 * sigma
    out = smooth(df, method, DT)
    err_raw = np.sqrt(np.mean((df["s"] - truth) ** 2))
    err_smooth = np.sqrt(np.mean((out["s"] - truth) ** 2))
    assert err_smooth < 0.6 * err_raw
    v_true = 15.0 + 0.6 * np.cos(0.3 * t)
    naive = np.gradient(df["s"].to_numpy(), DT)
    assert np.abs(out["v"] - v_true)[10:-10].mean() < 0.5 * np.abs(naive - v_true)[10:-10].mean()


def test_segments_are_not_mixed():
    """Two vehicles, and one vehicle with a frame gap: nothing is smoothed across them."""
    a = _track(np.arange(30) * 1.0, vid=1)
    b = _track(100.0 + np.arange(30) * 2.0, vid=2)
    c = pd.concat([_track(np.arange(20) * 0.5, vid=3), _track(50 + np.arange(20) * 3.0, vid=3,
                                                                 frame0=40)])
    df = pd.concat([b, c, a], ignore_index=True).sample(frac=1.0, random_state=1)
    for method in ("savgol", "ema"):
        out = smooth(df, method, DT)
        np.testing.assert_allclose(out["s"], df["s"], atol=1e-9)  # each piece is linear
        expected_v = df["vehicle_id"].map({1: 10.0, 2: 20.0}).to_numpy(dtype=float, copy=True)
        third = df["vehicle_id"].to_numpy() == 3
        expected_v[third] = np.where(df["frame"].to_numpy()[third] < 40, 5.0, 30.0)
        np.testing.assert_allclose(out["v"], expected_v, atol=1e-9)
        assert out.index.equals(df.index)


def test_none_is_a_copy_and_bad_method_fails():
    df = _track(np.arange(10.0))
    out = smooth(df, None, DT)
    pd.testing.assert_frame_equal(out, df)
    assert out is not df
    with pytest.raises(ValueError):
        smooth(df, "kalman", DT)


def test_real_fixture_noise(fixtures):
    tracks = read(fixtures / "ngsim" / "i80_coifman-li_frames1000-1299.csv")
    df = tracks.df
    r = residuals(df, tracks.dt, "savgol")
    assert np.isfinite(r).all()
    sd = noise_std(df, tracks.dt, "savgol")
    assert 0.0 < sd < 0.5  # the re-extraction is clean: centimetres, not metres
    out = smooth(df, "ema", tracks.dt)
    assert (out["v"] >= 0).all()
    # speed re-derived from the smoothed positions by central differences
    one = out[out["vehicle_id"] == out["vehicle_id"].iloc[0]].sort_values("frame")
    s = one["s"].to_numpy()
    np.testing.assert_allclose(one["v"].to_numpy()[1:-1],
                               np.maximum(0, (s[2:] - s[:-2]) / (2 * tracks.dt)))
