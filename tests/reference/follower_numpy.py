"""The follower simulation and the fit's gap block in plain numpy: the oracle of
:func:`sumo_pf.models.follower_kernels.follow`.

:func:`numpy_path` swaps the numpy loop over :func:`sumo_pf.models.idm.idm_accel`,
:func:`~sumo_pf.models.idm.clamp_accel` and :func:`~sumo_pf.models.idm.step` in for the
kernel call, in :func:`sumo_pf.models.follower.simulate_follower` and in the least-squares
fit's :meth:`sumo_pf.estimation.calibration._Problem.gaps`.
"""
from __future__ import annotations

import contextlib
from typing import Iterator

import numpy as np

from sumo_pf.estimation import calibration
from sumo_pf.models import follower, idm
from sumo_pf.models.idm import IDMParams


def follow_loop(back: np.ndarray, lv: np.ndarray, s0, v0, p: IDMParams, sig, rng,
                dt: float, emergency_decel: float, s: np.ndarray, v: np.ndarray,
                a: np.ndarray) -> None:
    """follower._follow_fused as a numpy time loop, vectorised over the K followers (the
    noise drawn per step, the same stream as the kernel's (T, K) block)."""
    K, T = s.shape
    x = np.broadcast_to(np.asarray(s0, dtype=float), (K,)).copy()
    u = np.broadcast_to(np.asarray(v0, dtype=float), (K,)).copy()
    for k in range(T):
        s[:, k] = x
        v[:, k] = u
        acc = idm.idm_accel(u, back[:, k] - x, lv[:, k], p)
        if sig is not None:
            acc = acc + sig * rng.standard_normal(K)
        acc = idm.clamp_accel(acc, u, dt, p, emergency_decel)
        a[:, k] = acc
        x, u = idm.step(x, u, acc, dt)


def problem_gaps(self: calibration._Problem, X: np.ndarray) -> np.ndarray:
    """_Problem.gaps through simulate_follower with M tiled copies of the D leaders."""
    M = X.shape[0]
    rep = lambda j: np.repeat(X[:, j], self.D)  # noqa: E731 - (M*D,)
    p = IDMParams(v_des=rep(0), tau=rep(1), d_min=rep(2), a_max=rep(3), b_pref=rep(4),
                  delta=self.delta)
    back = np.tile(self.back, (M, 1))
    s, _, _ = follower.simulate_follower(back, np.tile(self.lv, (M, 1)), 0.0, np.tile(self.s0, M),
                                         np.tile(self.v0, M), p, self.dt)
    return (back - s).reshape(M, self.D, self.T)


@contextlib.contextmanager
def numpy_path() -> Iterator[None]:
    """Simulate followers (and fit) with the numpy loop instead of the kernel in the block."""
    saved = follower._follow_fused, calibration._Problem.gaps
    follower._follow_fused = follow_loop
    calibration._Problem.gaps = problem_gaps
    try:
        yield
    finally:
        follower._follow_fused, calibration._Problem.gaps = saved
