"""Log-space weights never underflow and never turn into NaN."""
from __future__ import annotations

import contextlib

import numpy as np

from sumo_pf.estimation.pf.weights import Weights
from tests.reference.pf_numpy import numpy_path


def test_extreme_likelihoods_give_finite_ess() -> None:
    w = Weights(2, 4)
    # log-likelihoods of ~1e-4000 (exp() would be 0): the paper's weights underflowed here
    w.add(np.array([[-9000.0, -9001.0, -9002.0, -9500.0], [-1e6, -1e6, -1e6, -1e6]]))
    assert np.isfinite(w.ess).all()
    assert np.allclose(w.W.sum(axis=1), 1.0)
    e = np.exp([0.0, -1.0, -2.0])
    expect = e.sum() ** 2 / (e ** 2).sum()
    assert abs(w.ess[0] - expect) < 1e-6 and abs(w.ess[1] - 4.0) < 1e-9


def test_all_impossible_row_keeps_weights() -> None:
    w = Weights(2, 3)
    w.add(np.array([[0.0, -1.0, -2.0], [0.0, 0.0, 0.0]]))
    before = w.logw.copy()
    inc = w.add(np.array([[-np.inf, np.nan, -np.inf], [0.0, 0.0, 0.0]]))
    assert inc[0] == -np.inf and np.isfinite(inc[1])
    assert np.array_equal(w.logw[0], before[0]) and np.isfinite(w.logw).all()


def test_rows_without_data_keep_their_weights_exactly() -> None:
    """``add(ll, rows)``: a vehicle whose step carries no data keeps its weights bit for
    bit, its ESS and cached W, and adds 0 to the evidence, through the kernel and through
    the numpy oracle; the other rows are what a plain add gives."""
    rng = np.random.default_rng(0)
    first = rng.normal(size=(3, 50))
    ll = rng.normal(scale=5.0, size=(3, 50))
    ll[1] = 0.0  # what the model returns for a vehicle without data
    rows = np.array([True, False, True])
    for path in (numpy_path, contextlib.nullcontext):
        with path():
            w, ref = Weights(3, 50), Weights(3, 50)
            w.add(first)
            ref.add(first)
            before, ess_before, W_before = w.logw.copy(), w.ess, w.W
            inc = w.add(ll, rows)
            inc_ref = ref.add(ll)
            assert inc[1] == 0.0 and np.array_equal(w.logw[1], before[1])
            assert w.ess[1] == ess_before[1] and np.array_equal(w.W[1], W_before[1])
            assert np.array_equal(inc[rows], inc_ref[rows])
            assert np.array_equal(w.logw[rows], ref.logw[rows])
            assert not np.array_equal(w.logw[0], before[0])  # a row with data did change
