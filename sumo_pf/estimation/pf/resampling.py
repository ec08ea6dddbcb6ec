"""Resampling schemes, vectorised across vehicles; all share one signature.

``scheme(W, M, rng) -> indices``: ``W`` are normalised weights of shape (V, N), the result
(V, M) holds, for each vehicle, the indices of the particles kept. Every scheme is unbiased
(E[number of copies of particle j] = M W_j); they differ in variance: multinomial >
stratified >= systematic (residual in between). Choose one by name via :data:`SCHEMES`.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from sumo_pf.estimation.pf.kernels.resampling import inverse_cdf

Scheme = Callable[[np.ndarray, int, np.random.Generator], np.ndarray]


def _inverse_cdf(W: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Indices j with cumsum(W)[j-1] <= u < cumsum(W)[j], per row, for u in [0, 1) (the
    kernel :func:`sumo_pf.estimation.pf.kernels.resampling.inverse_cdf`)."""
    out = np.empty(u.shape, dtype=np.int64)
    inverse_cdf(np.ascontiguousarray(W, dtype=float), np.ascontiguousarray(u, dtype=float), out)
    return out


def multinomial(W: np.ndarray, M: int, rng: np.random.Generator) -> np.ndarray:
    """M independent draws from W (the paper's choice; highest variance)."""
    return _inverse_cdf(W, rng.random((W.shape[0], M)))


def systematic(W: np.ndarray, M: int, rng: np.random.Generator) -> np.ndarray:
    """One uniform per vehicle, M evenly spaced points: each particle gets floor or ceil of
    M W_j copies."""
    u = (rng.random((W.shape[0], 1)) + np.arange(M)) / M
    return _inverse_cdf(W, np.minimum(u, np.nextafter(1.0, 0.0)))


def stratified(W: np.ndarray, M: int, rng: np.random.Generator) -> np.ndarray:
    """One uniform in each of the M strata [k/M, (k+1)/M)."""
    u = (rng.random((W.shape[0], M)) + np.arange(M)) / M
    return _inverse_cdf(W, np.minimum(u, np.nextafter(1.0, 0.0)))


def residual(W: np.ndarray, M: int, rng: np.random.Generator) -> np.ndarray:
    """floor(M W_j) copies deterministically, the remaining R copies multinomially from the
    residual weights M W_j - floor(M W_j)."""
    V, N = W.shape
    mw = M * W
    counts = np.floor(mw).astype(np.int64)
    R = M - counts.sum(axis=1)  # (V,) >= 0
    det = np.repeat(np.tile(np.arange(N), V), counts.ravel())
    det_row = np.repeat(np.repeat(np.arange(V), N), counts.ravel())
    res_w = mw - counts
    tot = res_w.sum(axis=1, keepdims=True)
    res_w = np.where(tot > 0, res_w / np.where(tot > 0, tot, 1.0), 1.0 / N)
    extra = _inverse_cdf(res_w, rng.random((V, M)))
    take = np.arange(M)[None, :] < R[:, None]
    rows = np.concatenate([det_row, np.broadcast_to(np.arange(V)[:, None], (V, M))[take]])
    vals = np.concatenate([det, extra[take]])
    order = np.argsort(rows, kind="stable")
    return vals[order].reshape(V, M)


SCHEMES: dict[str, Scheme] = {
    "multinomial": multinomial,
    "systematic": systematic,
    "stratified": stratified,
    "residual": residual,
}


def get(name: str) -> Scheme:
    """The scheme called ``name``; a ValueError lists the known names."""
    try:
        return SCHEMES[name]
    except KeyError:
        raise ValueError(f"unknown resampling scheme {name!r}; known: {', '.join(SCHEMES)}") from None
