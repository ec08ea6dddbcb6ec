"""Importance weights of V independent particle sets, kept in LOG space.

Each vehicle has its own set of N particles; weights are normalised per vehicle with
logsumexp, so even likelihoods of 1e-300 (the paper's sigma dt^2 position density) give a
finite, meaningful ESS instead of underflowing to 0/0.
"""
from __future__ import annotations

import numpy as np

from . import kernels


def logsumexp_rows(x: np.ndarray) -> np.ndarray:
    """log(sum(exp(x), axis=-1)) computed stably; -inf for an all -inf row."""
    m = np.max(x, axis=-1, keepdims=True)
    m_safe = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):
        out = np.log(np.sum(np.exp(x - m_safe), axis=-1)) + m_safe[..., 0]
    return out


class Weights:
    """Log weights (V, N), normalised so that logsumexp over each row is 0."""

    def __init__(self, n_vehicles: int, n_particles: int) -> None:
        self.logw = np.full((n_vehicles, n_particles), -np.log(n_particles))

    @property
    def shape(self) -> tuple[int, int]:
        return self.logw.shape  # type: ignore[return-value]

    def add(self, loglik: np.ndarray) -> np.ndarray:
        """Multiply the weights by exp(loglik) and renormalise; return the per-vehicle log
        of the predictive likelihood (the log-evidence increment).

        A row whose particles ALL get -inf/NaN keeps its old weights and contributes
        -inf to the evidence (the caller reports it); it never turns into NaN weights.
        """
        if kernels.ENABLED:
            inc = np.empty(self.logw.shape[0])
            kernels.weights_add(self.logw, np.ascontiguousarray(loglik, dtype=float), inc)
            return inc
        ll = np.where(np.isnan(loglik), -np.inf, loglik)
        new = self.logw + ll
        inc = logsumexp_rows(new)
        ok = np.isfinite(inc)
        self.logw[ok] = new[ok] - inc[ok, None]
        return inc

    @property
    def W(self) -> np.ndarray:
        """Normalised weights (V, N) (rows sum to 1)."""
        w = np.exp(self.logw)
        return w / w.sum(axis=1, keepdims=True)

    @property
    def ess(self) -> np.ndarray:
        """Effective sample size per vehicle, 1/sum(W^2), in [1, N]."""
        if kernels.ENABLED:
            out = np.empty(self.logw.shape[0])
            kernels.ess(self.logw, out)
            return out
        return 1.0 / np.sum(np.exp(2.0 * (self.logw - logsumexp_rows(self.logw)[:, None])), axis=1)

    def W_rows(self, rows: np.ndarray) -> np.ndarray:
        """``W[rows]`` without normalising the other rows (the resampling step's need)."""
        if kernels.ENABLED:
            out = np.empty((rows.size, self.logw.shape[1]))
            kernels.normalised(self.logw, np.ascontiguousarray(rows, dtype=np.int64), out)
            return out
        w = np.exp(self.logw[rows])
        return w / w.sum(axis=1, keepdims=True)

    def reset(self, rows: np.ndarray) -> None:
        """Uniform weights for ``rows`` (after they were resampled)."""
        self.logw[rows] = -np.log(self.logw.shape[1])
