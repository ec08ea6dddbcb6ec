"""Smoothing of recorded positions, with speed and acceleration re-derived from them.

NGSIM's speeds and accelerations are themselves differentiated from noisy video positions
(Thiemann et al. 2008; Coifman & Li 2017), so a filter that compares model positions with
data needs either the data's own values (default: keep them) or a consistent set where
``v = ds/dt`` and ``a = dv/dt`` hold by construction. This module gives the latter:

* ``savgol``: Savitzky-Golay (local cubic) on ``s`` and ``d``;
* ``ema``: the symmetric exponential moving average of Thiemann, Treiber & Kesting (2008),
  "Estimating acceleration and lane-changing dynamics from Next Generation Simulation
  trajectory data", Transp. Res. Record 2088: weights ``exp(-|k| dt / T)`` over
  ``|k| <= D``, ``D = min(3 T / dt, i, n - 1 - i)`` (the window shrinks symmetrically at
  the ends of a trajectory, so the ends are not biased);

then ``v`` and ``a`` by central differences (one-sided at the ends). Every function works
on runs of consecutive frames of one vehicle ("segments"); a gap in the frames starts a
new segment so nothing is smoothed across missing data.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

METHODS = ("savgol", "ema")
#: default window: Savitzky-Golay full window; EMA time constant T (Thiemann: T_x ~ 0.5 s).
DEFAULT_WINDOW_S = {"savgol": 2.1, "ema": 0.5}
SAVGOL_ORDER = 3


def _segments(df: pd.DataFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row order sorted by (vehicle, frame), then for each sorted row its position ``i``
    within its segment of consecutive frames and that segment's length ``n``."""
    order = np.lexsort((df["frame"].to_numpy(), df["vehicle_id"].to_numpy()))
    vid = df["vehicle_id"].to_numpy()[order]
    fr = df["frame"].to_numpy()[order]
    start = np.ones(len(order), dtype=bool)
    start[1:] = (vid[1:] != vid[:-1]) | (fr[1:] != fr[:-1] + 1)
    seg = np.cumsum(start) - 1
    first = np.flatnonzero(start)
    i = np.arange(len(order)) - first[seg]
    n = np.bincount(seg)[seg]
    return order, i, n


def _ema(x: np.ndarray, i: np.ndarray, n: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """Thiemann's symmetric EMA on sorted rows, vectorised over all segments at once:
    one shifted, masked sum per offset ``k`` (at most 2 * 3 T / dt + 1 of them)."""
    delta = tau / dt
    d_max = int(np.ceil(3.0 * delta))
    reach = np.minimum(np.minimum(i, n - 1 - i), d_max)  # symmetric half-window per row
    num = x.copy()
    den = np.ones_like(x)
    for k in range(1, d_max + 1):
        w = np.exp(-k / delta)
        ok = reach >= k
        idx = np.flatnonzero(ok)
        num[idx] += w * (x[idx - k] + x[idx + k])
        den[idx] += 2.0 * w
    return num / den


def _savgol(x: np.ndarray, i: np.ndarray, n: np.ndarray, dt: float, window_s: float) -> np.ndarray:
    """Savitzky-Golay per segment; a segment shorter than the window gets the largest odd
    window that fits, and one too short for a cubic is left as it is."""
    from scipy.signal import savgol_filter  # lazy: importing scipy.signal costs ~1.5 s

    out = x.copy()
    want = max(SAVGOL_ORDER + 2, int(round(window_s / dt)) | 1)
    starts = np.flatnonzero(i == 0)
    for s0 in starts:  # one call per segment (vehicle), not per row
        m = int(n[s0])
        win = min(want, m if m % 2 else m - 1)
        if win < SAVGOL_ORDER + 2:
            continue
        out[s0:s0 + m] = savgol_filter(x[s0:s0 + m], win, SAVGOL_ORDER, mode="interp")
    return out


def _derivative(x: np.ndarray, i: np.ndarray, n: np.ndarray, dt: float) -> np.ndarray:
    """Central difference inside a segment, one-sided at its ends, 0 for a single row."""
    out = np.zeros_like(x)
    inner = (i > 0) & (i < n - 1)
    head = (i == 0) & (n > 1)
    tail = (i == n - 1) & (n > 1)
    k = np.flatnonzero(inner)
    out[k] = (x[k + 1] - x[k - 1]) / (2.0 * dt)
    k = np.flatnonzero(head)
    out[k] = (x[k + 1] - x[k]) / dt
    k = np.flatnonzero(tail)
    out[k] = (x[k] - x[k - 1]) / dt
    return out


def smoothed_positions(df: pd.DataFrame, method: str, dt: float,
                       window_s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed ``s`` and ``d`` in ``df``'s row order (no other column touched)."""
    if method not in METHODS:
        raise ValueError(f"unknown smoothing method {method!r}; known: {', '.join(METHODS)}")
    window_s = DEFAULT_WINDOW_S[method] if window_s is None else float(window_s)
    if window_s <= 0:
        raise ValueError("smoothing window must be positive")
    order, i, n = _segments(df)
    result = []
    for col in ("s", "d"):
        x = df[col].to_numpy(dtype=float)[order]
        y = _ema(x, i, n, dt, window_s) if method == "ema" else _savgol(x, i, n, dt, window_s)
        back = np.empty_like(y)
        back[order] = y
        result.append(back)
    return result[0], result[1]


def smooth(df: pd.DataFrame, method: str | None, dt: float,
           window_s: float | None = None) -> pd.DataFrame:
    """A copy of ``df`` with ``s``/``d`` smoothed per vehicle and ``v``/``a`` re-derived
    from the smoothed ``s`` (``method=None`` returns an unchanged copy).

    ``window_s``: Savitzky-Golay window length, or the EMA time constant T (seconds).
    Speeds are clipped at 0: smoothing noise must not make a queued car drive backwards.
    """
    out = df.copy()
    if method is None or len(df) == 0:
        return out
    s, d = smoothed_positions(df, method, dt, window_s)
    order, i, n = _segments(df)
    v_sorted = np.maximum(0.0, _derivative(s[order], i, n, dt))
    a_sorted = _derivative(v_sorted, i, n, dt)
    v = np.empty_like(v_sorted)
    a = np.empty_like(a_sorted)
    v[order] = v_sorted
    a[order] = a_sorted
    out["s"], out["d"], out["v"], out["a"] = s, d, v, a
    return out


def residuals(df: pd.DataFrame, dt: float, method: str = "savgol",
              window_s: float | None = None, column: str = "s") -> np.ndarray:
    """Raw minus smoothed position per row (m): the high-frequency part of the data."""
    s, d = smoothed_positions(df, method, dt, window_s)
    return df[column].to_numpy(dtype=float) - (s if column == "s" else d)


def noise_std(df: pd.DataFrame, dt: float, method: str = "savgol",
              window_s: float | None = None, column: str = "s") -> float:
    """Standard deviation (m) of raw minus smoothed ``column``: a data-driven value for the
    particle filter's position measurement noise. Rows in segments too short to smooth
    (residual exactly 0) are left out so they do not shrink the estimate."""
    r = residuals(df, dt, method, window_s, column)
    order, _, n = _segments(df)
    min_len = SAVGOL_ORDER + 2 if method == "savgol" else 3
    counted = np.empty(len(df), dtype=bool)
    counted[order] = n >= min_len
    r = r[counted]
    return float(np.std(r)) if len(r) else float("nan")
