"""Every resampling scheme is unbiased: E[copies of j] = M W_j (tolerance from theory)."""
from __future__ import annotations

import numpy as np
import pytest

from sumo_pf.estimation.pf import resampling

W0 = np.array([0.30, 0.25, 0.15, 0.12, 0.08, 0.05, 0.03, 0.015, 0.004, 0.001])


@pytest.mark.parametrize("name", sorted(resampling.SCHEMES))
def test_unbiased(name: str) -> None:
    R, M = 4000, 10  # R independent vehicles with the same weights
    W = np.broadcast_to(W0, (R, W0.size)).copy()
    idx = resampling.get(name)(W, M, np.random.default_rng(7))
    assert idx.shape == (R, M) and idx.min() >= 0 and idx.max() < W0.size
    counts = np.stack([(idx == j).sum(axis=1) for j in range(W0.size)], axis=1)
    assert (counts.sum(axis=1) == M).all()
    # per-particle count variance is at most the multinomial one, M W (1 - W), or 1/4 for
    # the low-variance schemes (floor/ceil); 5 standard errors over 10 particles
    sd = np.sqrt(np.maximum(M * W0 * (1 - W0), 0.25) / R)
    assert np.all(np.abs(counts.mean(axis=0) - M * W0) < 5 * sd)


def test_systematic_floor_ceil_and_residual_floor() -> None:
    W = np.broadcast_to(W0, (500, W0.size)).copy()
    M = 37
    for name in ("systematic", "residual"):
        idx = resampling.get(name)(W, M, np.random.default_rng(1))
        counts = np.stack([(idx == j).sum(axis=1) for j in range(W0.size)], axis=1)
        assert (counts >= np.floor(M * W0)).all()
        if name == "systematic":
            assert (counts <= np.ceil(M * W0)).all()


def test_zero_weight_never_chosen_and_unknown_name() -> None:
    W = np.array([[0.0, 1.0, 0.0], [0.5, 0.0, 0.5]])
    for f in resampling.SCHEMES.values():
        idx = f(W, 50, np.random.default_rng(0))
        assert (idx[0] == 1).all() and not (idx[1] == 1).any()
    with pytest.raises(ValueError, match="known"):
        resampling.get("bogus")
