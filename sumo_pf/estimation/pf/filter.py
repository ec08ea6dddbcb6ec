"""The particle filter algorithm, independent of the model it runs.

All vehicles of a window are filtered together: particles are arrays (V, N, P), weights
(V, N) in log space, and one step is a handful of numpy operations over all of them.
Per step t -> t+1: the model re-weights (and advances its latent state), the weights are
renormalised per vehicle, vehicles whose ESS fell below ``ess_threshold * N`` (or all that
had data, with ``resample_every_step``) are resampled with the chosen scheme, and the
model rejuvenates the resampled particles: either with its own kernel (``move="model"``:
the paper's dithering, Liu-West shrinkage) or, for static parameters done right, with a
Metropolis-Hastings move that leaves the CURRENT posterior invariant (``move="mh"``: the
resample-move / IBIS algorithm of Chopin 2002). The MH move re-runs the model over the data
seen so far for each proposal, which costs O(t) (~10x slower per step) but keeps 500
particles honest in 6 dimensions where Liu-West collapses onto fewer survivors. The default
is Liu-West (cheap, online); see tests/pf/test_estimate.py for what that costs in coverage.

The models' hot loops run in fused numba kernels (:mod:`sumo_pf.estimation.pf.kernels`),
which draw their random numbers from ``rng`` in the order the numpy formulation would. A
model with a whole-window kernel (``run_window``, for its ``window_scheme`` of resampling,
the model's own move and no history) runs the step loop below in one call, the same bits
(the paper model, and the default model with iid noise: its filter pass).
The generic MH move and re-run below serve models without fused ones (and bare States).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sumo_pf.estimation.pf import resampling
from sumo_pf.estimation.pf.model import Model, State
from sumo_pf.estimation.pf.observations import Observations
from sumo_pf.estimation.pf.weights import Weights


@dataclass
class FilterResult:
    """Final particles and weights, plus the per-vehicle bookkeeping the drivers table needs."""

    state: State
    weights: Weights
    log_evidence: np.ndarray  # (V,) sum of log predictive likelihoods (-inf if degenerate)
    n_steps: np.ndarray  # (V,) valid steps used
    n_resampled: np.ndarray  # (V,) how often each vehicle was resampled
    #: per step (T-1, V, P) weighted mean and variance of the parameters (keep_history)
    hist_mean: np.ndarray | None = None
    hist_var: np.ndarray | None = None


def _concat(parts: list[FilterResult]) -> FilterResult:
    w = Weights(0, parts[0].weights.shape[1])
    w.set_logw(np.concatenate([p.weights.logw for p in parts]))
    st = State(theta=np.concatenate([p.state.theta for p in parts]),
               extra={k: np.concatenate([p.state.extra[k] for p in parts]) for k in parts[0].state.extra},
               const={k: np.concatenate([p.state.const[k] for p in parts]) for k in parts[0].state.const})
    hist = parts[0].hist_mean is not None
    return FilterResult(state=st, weights=w,
                        log_evidence=np.concatenate([p.log_evidence for p in parts]),
                        n_steps=np.concatenate([p.n_steps for p in parts]),
                        n_resampled=np.concatenate([p.n_resampled for p in parts]),
                        hist_mean=np.concatenate([p.hist_mean for p in parts], axis=1) if hist else None,
                        hist_var=np.concatenate([p.hist_var for p in parts], axis=1) if hist else None)


#: vehicles filtered together (one block): their arrays stay in cache
BLOCK = 64


def block_bounds(n_vehicles: int, block: int = BLOCK) -> list[tuple[int, int]]:
    """The rows ``lo:hi`` of each block of ``block`` consecutive vehicles (one empty block
    for no vehicle)."""
    return [(i, min(i + block, n_vehicles)) for i in range(0, max(n_vehicles, 1), block)]


def block_streams(rng: np.random.Generator, n_blocks: int) -> list[np.random.Generator]:
    """One child stream per block (``rng.spawn``): block b's numbers do not depend on how
    many numbers the other blocks drew, nor on the order or process they run in."""
    return rng.spawn(n_blocks)


def weighted_moments(theta: np.ndarray, W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(V, P) weighted mean and variance of particles (V, N, P) with weights (V, N)."""
    mean = np.einsum("vn,vnp->vp", W, theta)
    d = theta - mean[:, None, :]
    var = np.einsum("vn,vnp->vp", W, d * d)
    return mean, var


def mh_move(model: Model, state: State, cum_ll: np.ndarray, obs: Observations, rows: np.ndarray,
            t: int, rng: np.random.Generator, n_moves: int = 1, scale: float = 1.0,
            kind: str = "rw") -> np.ndarray:
    """Random-walk MH in the model's unbounded space ``z`` for the equally weighted
    particles of ``rows``, targeting prior x likelihood of steps 0..t. The proposal
    covariance is the particles' own, times (2.38^2 / P) * scale^2 (Roberts-Rosenthal).
    ``kind="independent"``: independence proposals from a Gaussian mixture fitted to the
    particles instead (only as a model's fused move, KalmanIDMModel.mh_sweeps).
    Updates ``state`` and ``cum_ll`` in place; returns the acceptance rate per row."""
    P = state.theta.shape[2]
    step = (2.38 / np.sqrt(P)) * scale
    # a model's fused move when it has one (KalmanIDMModel.mh_sweeps: the same numbers)
    fused = getattr(model, "mh_sweeps", None)
    if fused is not None:
        acc = fused(state, cum_ll, obs, rows, t, rng, n_moves, step, **({} if kind == "rw" else {"kind": kind}))
        if acc is not None:
            return acc
    if kind != "rw":
        raise ValueError(f"the {kind!r} move needs a model with a fused one (mh_sweeps)")
    # a model's fused whole-window re-run when it has one (KalmanIDMModel.score)
    score = getattr(model, "score", None)
    sub = obs.subset(rows) if score is None else obs
    const = {k: v[rows] for k, v in state.const.items()}
    acc_rate = np.zeros(rows.size)
    for _ in range(n_moves):
        theta = state.theta[rows]
        z = model.to_z(theta, const)
        d = z - z.mean(axis=1, keepdims=True)
        cov = np.einsum("rnp,rnq->rpq", d, d) / z.shape[1] + 1e-9 * np.eye(P)
        L = np.linalg.cholesky(cov)
        z_prop = z + step * np.einsum("rpq,rnq->rnp", L, rng.standard_normal(z.shape))
        theta_prop = model.from_z(z_prop, const)
        if score is not None:
            ll, prop_extra = score(theta_prop, const, obs, rows, t)
        else:
            prop = model.init_state(theta_prop, sub)
            ll = np.zeros(z.shape[:2])
            for s in range(t + 1):
                ll += model.loglik(prop, sub, s, rng)
            prop_extra = prop.extra
        log_a = ll - cum_ll[rows] + model.log_prior_z(z_prop) - model.log_prior_z(z)
        ok = np.log(rng.random(log_a.shape)) < np.nan_to_num(log_a, nan=-np.inf)
        acc_rate += ok.mean(axis=1) / n_moves
        state.theta[rows] = np.where(ok[:, :, None], theta_prop, theta)
        for k, arr in state.extra.items():
            arr[rows] = np.where(ok, prop_extra[k], arr[rows])
        cum_ll[rows] = np.where(ok, ll, cum_ll[rows])
    return acc_rate


def rescore(model: Model, state: State, obs: Observations, rows: np.ndarray, t: int,
            rng: np.random.Generator) -> np.ndarray:
    """(R, N) log-likelihood of steps 0..t for the particles of ``rows``, re-run from the
    start of the data (the online weights of a Liu-West path are not that number: its
    particles moved). Also leaves the re-run latent state in ``state``."""
    score = getattr(model, "score", None)
    if score is not None:
        ll, extra = score(state.theta[rows], {k: v[rows] for k, v in state.const.items()}, obs, rows, t)
        for k, arr in state.extra.items():
            arr[rows] = extra[k]
        return ll
    sub = obs.subset(rows)
    fresh = model.init_state(state.theta[rows].copy(), sub)
    ll = np.zeros(fresh.theta.shape[:2])
    for s in range(t + 1):
        ll += model.loglik(fresh, sub, s, rng)
    for k, arr in state.extra.items():
        arr[rows] = fresh.extra[k]
    return ll


#: the kinds of final resample-move (:func:`final_sweeps`)
FINAL_MOVES: tuple[str, ...] = ("rw", "independent", "mixed", "delayed")


def final_sweeps(model: Model, state: State, cum_ll: np.ndarray, obs: Observations,
                 rows: np.ndarray, t: int, rng: np.random.Generator, n: int, kind: str) -> None:
    """The ``n`` Metropolis sweeps over the whole window after its last step: ``"rw"``
    random-walk sweeps (:func:`mh_move`); ``"independent"`` independence sweeps from a
    Gaussian mixture around a quadratic fit to the particles' re-scored log posteriors
    (it proposes where the posterior is, not where the Liu-West cloud is, so fewer sweeps
    reach it: docs/calibration.md); ``"mixed"``
    alternates the two, starting with an independence sweep (its global jumps, then the
    random walk's local ones, each re-fitted to the particles the previous one left);
    ``"delayed"`` random-walk sweeps with delayed acceptance. The last three exist as the
    model's fused moves only (KalmanIDMModel.mh_sweeps, :mod:`.kernels.final`)."""
    if kind == "mixed":
        for k in range(n):
            mh_move(model, state, cum_ll, obs, rows, t, rng, n_moves=1,
                    kind="independent" if k % 2 == 0 else "rw")
    else:
        mh_move(model, state, cum_ll, obs, rows, t, rng, n_moves=n, kind=kind)


def run(model: Model, obs: Observations, n_particles: int, rng: np.random.Generator,
        scheme: str = "systematic", ess_threshold: float = 0.5,
        resample_every_step: bool = False, keep_history: bool = False,
        move: str = "model", n_moves: int = 1, block: int = BLOCK,
        final_moves: int = 0, final_move: str = "rw") -> FilterResult:
    """Filter every vehicle of ``obs`` through all its valid steps.

    ``move``: ``"model"`` (the model's own rejuvenation kernel) or ``"mh"`` (see
    :func:`mh_move`; the model must provide ``init_state``, ``to_z``, ``from_z``,
    ``log_prior_z`` and a deterministic ``loglik``).

    Random streams: up to ``block`` vehicles are filtered together from ``rng`` itself.
    More are split into blocks of ``block`` consecutive rows (:func:`block_bounds`), and
    block ``b`` draws from its own child stream ``rng.spawn(n_blocks)[b]``
    (:func:`block_streams`; for ``rng = default_rng(seed)`` that is
    ``default_rng(SeedSequence(seed, spawn_key=(b,)))``), so a block's result depends only
    on its own vehicles and the seed, not on the other blocks nor on which process runs it
    (``sumo_pf.estimate(..., workers=N)`` runs the same blocks in N processes). A block's
    frames where none of its vehicles is present draw nothing: gridding a block over its
    own frames gives the same bits as over the whole window."""
    if move not in ("model", "mh"):
        raise ValueError(f"move must be 'model' or 'mh', not {move!r}")
    if final_move not in FINAL_MOVES:
        raise ValueError(f"final_move must be one of {', '.join(FINAL_MOVES)}, not {final_move!r}")
    if obs.n_vehicles > block:
        # vehicles are independent: filter them in blocks whose arrays stay in cache
        # (measured ~2-3x faster at 2,000 x 500 than one huge array per operation)
        bounds = block_bounds(obs.n_vehicles, block)
        parts = [run(model, obs.subset(np.arange(lo, hi)), n_particles, sub, scheme, ess_threshold,
                     resample_every_step, keep_history, move, n_moves, block, final_moves, final_move)
                 for (lo, hi), sub in zip(bounds, block_streams(rng, len(bounds)))]
        return _concat(parts)
    if n_particles < 2:
        raise ValueError("need at least 2 particles")
    resample = resampling.get(scheme)
    V, T = obs.n_vehicles, obs.n_frames
    state = model.initial(obs, n_particles, rng)
    w = Weights(V, n_particles)
    valid = obs.step_valid
    log_ev = np.zeros(V)
    n_res = np.zeros(V, dtype=np.int64)
    P = state.theta.shape[2]
    hm = np.full((max(T - 1, 0), V, P), np.nan) if keep_history else None
    hv = np.full((max(T - 1, 0), V, P), np.nan) if keep_history else None
    mh = move == "mh"
    cum_ll = np.zeros((V, n_particles)) if mh else None  # only the MH move needs it
    run_window = getattr(model, "run_window", None)
    fused = (run_window is not None and move == "model" and not keep_history
             and scheme == getattr(model, "window_scheme", None))
    if fused:
        # the model's whole-window kernel: the loop below, its arithmetic and draws, in one call
        run_window(state, w, obs, rng, resample_every_step, ess_threshold * n_particles, log_ev, n_res)
    for t in (range(0) if fused else range(T - 1)):
        ll = model.loglik(state, obs, t, rng)
        if mh:
            cum_ll += ll
        inc = w.add(ll, valid[:, t])  # a vehicle without data this step keeps its weights
        log_ev += inc
        if resample_every_step:
            need = valid[:, t]
        else:
            need = valid[:, t] & (w.ess < ess_threshold * n_particles)
        rows = np.flatnonzero(need)
        if rows.size:
            anc_logw = w.logw[rows]
            idx = resample(w.W_rows(rows), n_particles, rng)
            state.take(rows, idx)
            w.reset(rows)
            n_res[rows] += 1
            if mh:
                cum_ll[rows] = np.take_along_axis(cum_ll[rows], idx, axis=1)
                mh_move(model, state, cum_ll, obs, rows, t, rng, n_moves=n_moves)
            else:
                # the ancestry only: a model that needs each particle's ancestor weight
                # takes it from there (the paper's fast dithering does not)
                model.rejuvenate(state, rows, None, rng, ancestry=(idx, anc_logw))
        if keep_history:
            m, var = weighted_moments(state.theta, w.W)
            hm[t], hv[t] = m, var
    if final_moves > 0 and T > 1:
        rows = np.flatnonzero(valid.any(axis=1) & np.isfinite(log_ev))
        if rows.size:
            idx = resample(w.W_rows(rows), n_particles, rng)
            state.take(rows, idx)
            w.reset(rows)
            if mh:
                cum_ll[rows] = np.take_along_axis(cum_ll[rows], idx, axis=1)
            else:
                cum_ll = np.zeros((V, n_particles))
                cum_ll[rows] = rescore(model, state, obs, rows, T - 2, rng)
            final_sweeps(model, state, cum_ll, obs, rows, T - 2, rng, final_moves, final_move)
    return FilterResult(state=state, weights=w, log_evidence=log_ev, n_steps=valid.sum(axis=1),
                        n_resampled=n_res, hist_mean=hm, hist_var=hv)
