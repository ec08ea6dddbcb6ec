"""Importance weights of V independent particle sets, kept in LOG space.

Each vehicle has its own set of N particles; weights are normalised per vehicle with
logsumexp, so even likelihoods of 1e-300 (the paper's sigma dt^2 position density) give a
finite, meaningful ESS instead of underflowing to 0/0.
"""
from __future__ import annotations

import numpy as np

from sumo_pf.estimation.pf.kernels.weights import weights_add


def logsumexp_rows(x: np.ndarray) -> np.ndarray:
    """log(sum(exp(x), axis=-1)) computed stably; -inf for an all -inf row."""
    m = np.max(x, axis=-1, keepdims=True)
    m_safe = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):
        out = np.log(np.sum(np.exp(x - m_safe), axis=-1)) + m_safe[..., 0]
    return out


class Weights:
    """Log weights (V, N), normalised so that logsumexp over each row is 0.

    :meth:`add` also leaves the normalised weights and the ESS of the result in caches
    (from the same exponentials, in the kernel), which :attr:`W`, :attr:`ess` and
    :meth:`W_rows` return until the next change; assign ``logw`` only through
    :meth:`set_logw` so the caches stay right (without caches they are computed from
    ``logw``)."""

    def __init__(self, n_vehicles: int, n_particles: int) -> None:
        self.logw = np.full((n_vehicles, n_particles), -np.log(n_particles))
        self._W: np.ndarray | None = None
        self._ess: np.ndarray | None = None

    def set_logw(self, logw: np.ndarray) -> None:
        self.logw = np.ascontiguousarray(logw, dtype=float)
        self._W = self._ess = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.logw.shape  # type: ignore[return-value]

    def add(self, loglik: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """Multiply the weights by exp(loglik) and renormalise; return the per-vehicle log
        of the predictive likelihood (the log-evidence increment).

        ``rows`` (V,) bool, optional: the vehicles whose step carries data; the others
        (their loglik is 0 for every particle) keep their weights exactly and get an
        increment of 0, without the work.
        A row whose particles ALL get -inf/NaN keeps its old weights and contributes
        -inf to the evidence (the caller reports it); it never turns into NaN weights.
        """
        V, N = self.logw.shape
        inc = np.empty(V)
        if self._W is None or self._ess is None:  # the caches need every row once
            self._W, self._ess = np.empty((V, N)), np.empty(V)
            rows = None
        todo = np.ones(V, dtype=bool) if rows is None else np.ascontiguousarray(rows, dtype=bool)
        weights_add(self.logw, np.ascontiguousarray(loglik, dtype=float), inc, self._W, self._ess, todo)
        return inc

    def adopt_caches(self, W: np.ndarray, ess: np.ndarray) -> None:
        """Take ``W`` and ``ess`` as the caches of the current ``logw`` (a fused kernel
        that ran :meth:`add` and :meth:`reset` itself computed them)."""
        self._W, self._ess = W, ess

    @property
    def W(self) -> np.ndarray:
        """Normalised weights (V, N) (rows sum to 1)."""
        if self._W is not None:
            return self._W.copy()
        w = np.exp(self.logw)
        return w / w.sum(axis=1, keepdims=True)

    def W_rows(self, rows: np.ndarray) -> np.ndarray:
        """``W[rows]`` without normalising the other rows (the resampling step's need)."""
        if self._W is not None:
            return self._W[rows]
        w = np.exp(self.logw[rows])
        return w / w.sum(axis=1, keepdims=True)

    @property
    def ess(self) -> np.ndarray:
        """Effective sample size per vehicle, 1/sum(W^2), in [1, N]."""
        if self._ess is not None:
            return self._ess.copy()
        return 1.0 / np.sum(np.exp(2.0 * (self.logw - logsumexp_rows(self.logw)[:, None])), axis=1)

    def reset(self, rows: np.ndarray) -> None:
        """Uniform weights for ``rows`` (after they were resampled)."""
        N = self.logw.shape[1]
        self.logw[rows] = -np.log(N)
        if self._W is not None and self._ess is not None:
            self._W[rows] = 1.0 / N
            self._ess[rows] = float(N)
