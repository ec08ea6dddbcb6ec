"""The resampling schemes' inverse CDF and the row gather of resampled particles."""
from __future__ import annotations

import numpy as np

from sumo_pf.jit import njit


@njit(cache=True, fastmath=False, error_model="numpy")
def inverse_cdf(W, u, out):  # type: ignore[no-untyped-def]
    """Per row of ``W`` (V, N), the indices j with cumsum(W)[j-1] <= u < cumsum(W)[j] for
    the queries ``u`` (V, M) into ``out``: the numpy formulation's row-offset arithmetic
    (one searchsorted over all rows offset by their row number, tests/reference), so the
    same indices, but a bucketed walk within each row instead of one global search."""
    V, N = W.shape
    c = np.empty(N + 1)
    c[N] = np.inf  # the sentinel of the walks
    start = np.empty(N, dtype=np.int64)
    hist = np.empty(N + 1, dtype=np.int64)
    for i in range(V):
        inverse_cdf_row(W[i], u[i], out[i], float(i), c, start, hist)


@njit(cache=True, fastmath=False, error_model="numpy")
def inverse_cdf_row(Wi, ui, out, off, c, start, hist):  # type: ignore[no-untyped-def]
    """:func:`inverse_cdf` for one row (row offset ``off``); scratch ``c`` (N + 1, with
    c[N] = inf), ``start`` (N), ``hist`` (N + 1). A function of its own so that the paper
    model's window kernel runs it row by row (same bits)."""
    N = Wi.shape[0]
    M = ui.shape[0]
    acc = 0.0
    for j in range(N):
        acc += Wi[j]
        c[j] = acc
    last = c[N - 1]
    for j in range(N):
        c[j] = c[j] / last + off
    # bucket start indices (first j whose bucket is >= b), so each query walks a few
    # entries instead of a branchy binary search; the walk makes the result exact
    # whatever the guess, so the buckets come from a branch-free histogram (the
    # exact "while c[j] <= edge" loop mispredicted once per bucket)
    for b in range(N + 1):
        hist[b] = 0
    for j in range(N):
        bj = int((c[j] - off) * N)
        bj = 0 if bj < 0 else (N if bj > N else bj)
        hist[bj] += 1
    acc_n = 0
    for b in range(N):
        start[b] = acc_n
        acc_n += hist[b]
    for k in range(M):
        q = ui[k] + off
        b = int((q - off) * N)
        b = 0 if b < 0 else (N - 1 if b > N - 1 else b)
        lo = start[b]
        while lo > 0 and c[lo - 1] > q:  # rare: the guess rounded the other way
            lo -= 1
        # first index with c > q (side="right"): mostly 0-2 entries on, so two
        # branch-free steps (c[N] = inf stops them) before the walk, which is then
        # rarely entered (the walk alone mispredicted about once a query)
        lo += 1 if c[lo] <= q else 0
        lo += 1 if c[lo] <= q else 0
        while c[lo] <= q:
            lo += 1
        out[k] = min(lo, N - 1)


@njit(cache=True, fastmath=False, error_model="numpy")
def take_rows(arr, rows, idx):  # type: ignore[no-untyped-def]
    """arr[rows] = take_along_axis(arr[rows], idx, axis=1) for (V, N) or (V, N, P) arrays
    (given as (V, N, P); P = 1 for 2-d). The gather has its own loop for P = 1 and 2 (the
    paper's theta): the generic inner loop over P cost ~2x there."""
    P = arr.shape[2]
    M = idx.shape[1]
    tmp = np.empty((M, P))
    for r in range(rows.size):
        i = rows[r]
        src = arr[i]
        if P == 1:
            for k in range(M):
                tmp[k, 0] = src[idx[r, k], 0]
        elif P == 2:
            for k in range(M):
                j = idx[r, k]
                tmp[k, 0] = src[j, 0]
                tmp[k, 1] = src[j, 1]
        else:
            for k in range(M):
                j = idx[r, k]
                for p in range(P):
                    tmp[k, p] = src[j, p]
        for k in range(M):
            for p in range(P):
                src[k, p] = tmp[k, p]
