"""The numba kernels compute what the numpy oracle (tests/reference/pf_numpy.py) computes
(1e-12; the default model's EKF row, float32, to ~1e-5: :func:`_close32`), from the same random numbers; their fused IDM is models/idm.py's; the informative
v_des prior and partial bounds overrides."""
from __future__ import annotations

import numpy as np
import pytest

from sumo_pf.errors import InputError
from sumo_pf.estimation.config import default_config
from sumo_pf.estimation.pf import estimate as est
from sumo_pf.estimation.pf import filter as pf_filter
from sumo_pf.estimation.pf import resampling
from sumo_pf.estimation.pf.model import KalmanIDMModel, State, initial_speed
from sumo_pf.estimation.pf.paper_model import PaperModel
from sumo_pf.estimation.pf.observations import from_arrays
from sumo_pf.estimation.pf.weights import Weights
from tests.reference.pf_numpy import numpy_path

DT = 0.1


def _obs(V: int = 12, T: int = 40, seed: int = 0):
    """Followers behind a wavy leader; vehicle 1 drives free; vehicle 2 misses frames."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) * DT
    lv = 15.0 + 3.0 * np.sin(0.4 * t + rng.uniform(0, 6, (V, 1)))
    ls = 50.0 + np.cumsum(lv, axis=1) * DT
    v = np.roll(lv, 10, axis=1)
    s = ls - 25.0 + 0.2 * rng.standard_normal((V, T))
    ls[1] = np.nan
    s[2, 15:18] = np.nan
    return from_arrays(s, np.where(np.isfinite(s), v, np.nan), DT, lead_s=ls, lead_v=lv, lead_length=5.0)


def _both(fn):
    """fn() through the numpy oracle, then through the kernels."""
    with numpy_path():
        a = fn()
    return a, fn()


def _dither(mdl: PaperModel, st0: State, rows: np.ndarray, parent: np.ndarray, idx: np.ndarray,
            fast: bool) -> np.ndarray:
    """theta after dithering a copy of ``st0`` resampled by ``idx`` from ancestor log weights
    ``parent``: by each particle's ancestor weight, or (``fast``) from the ancestry."""
    st = State(theta=st0.theta.copy())
    mdl.rejuvenate(st, rows, np.take_along_axis(parent, idx, axis=1), np.random.default_rng(5),
                   ancestry=(idx, parent) if fast else None)
    return st.theta


def _close32(a, b, tol: float = 1e-4) -> None:
    """The EKF row's float32 arithmetic (kernels.ekf.KF) against the float64 oracle: each
    error within ``tol`` of the value's size plus the array's median size (a log-likelihood
    near 0, a covariance that nearly cancels, are judged on their array's scale; measured
    <= 1.4e-5 over 39 chained steps)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape
    assert np.array_equal(np.isfinite(a), np.isfinite(b))
    f = np.isfinite(a)
    scale = np.abs(b[f]) + np.median(np.abs(b[f]))
    assert (np.abs(a[f] - b[f]) <= tol * scale).all(), np.max(np.abs(a[f] - b[f]) / scale)


def _close(a, b, tol: float = 1e-12) -> None:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape
    assert np.array_equal(np.isfinite(a), np.isfinite(b))
    f = np.isfinite(a)
    assert np.allclose(a[f], b[f], rtol=tol, atol=tol), np.abs(a[f] - b[f]).max()


@pytest.mark.parametrize("params, likelihood", [(None, "clamped"), (("v_des", "tau", "sigma"), "clamped"),
                                                (None, "plain")])
def test_kalman_step_agrees(params, likelihood) -> None:
    obs = _obs()
    mdl = KalmanIDMModel(likelihood=likelihood, **({} if params is None else {"params": params}))
    st0 = mdl.initial(obs, 64, np.random.default_rng(1))

    def run():
        st = State(theta=st0.theta.copy(), extra={k: v.copy() for k, v in st0.extra.items()},
                   const=st0.const)
        lls = [mdl.loglik(st, obs, t, np.random.default_rng(t)) for t in range(obs.n_frames - 1)]
        return np.stack(lls), st.extra

    (la, ea), (lb, eb) = _both(run)
    _close32(la, lb)  # 39 chained EKF steps in float32
    assert (la[14:18, 2] == 0).all() and (la[:14, 2] != 0).all()  # invalid steps weigh nothing
    for k in ea:
        _close32(ea[k], eb[k])


@pytest.mark.parametrize("free_road", ["idm", "linear"])
def test_paper_step_and_dither_agree(free_road: str) -> None:
    obs = _obs()
    mdl = PaperModel(free_road=free_road)
    st0 = mdl.initial(obs, 80, np.random.default_rng(2))
    la, lb = _both(lambda: mdl.loglik(State(theta=st0.theta.copy()), obs, 5, np.random.default_rng(3)))
    _close(la, lb)
    logw = np.round(np.random.default_rng(4).normal(size=(5, 80)), 1)  # many ties
    rows = np.array([0, 3, 4, 7, 11])

    def dither():
        st = State(theta=st0.theta.copy())
        mdl.rejuvenate(st, rows, logw, np.random.default_rng(5))
        return st.theta

    ta, tb = _both(dither)
    assert np.array_equal(ta, tb)
    # the ancestry fast path (ranking from the resampling) moves the same particles the same
    # way, with many distinct ancestors (selection branch) and with few (counting branch)
    for scale in (0.3, 5.0):
        parent = np.round(np.random.default_rng(6).normal(scale=scale, size=(5, 80)), 1)
        parent[:, :10] = parent[:, 10:20]  # equal weights of DIFFERENT ancestors
        idx = resampling.multinomial(np.exp(parent) / np.exp(parent).sum(axis=1, keepdims=True), 80,
                                     np.random.default_rng(7))
        ref, _ = _both(lambda: _dither(mdl, st0, rows, parent, idx, fast=False))
        assert np.array_equal(_dither(mdl, st0, rows, parent, idx, fast=True), ref), scale


def test_weights_resampling_take_and_liu_west_agree() -> None:
    rng = np.random.default_rng(6)
    ll = rng.normal(scale=30.0, size=(7, 50))
    ll[3] = -np.inf  # an impossible row keeps its weights
    ll[4, ::3] = np.nan

    def weights():
        w = Weights(7, 50)
        w.add(rng0 := np.random.default_rng(0).normal(size=(7, 50)))
        inc = w.add(ll)
        return inc, w.logw.copy(), w.W, w.ess, w.W_rows(np.array([1, 3])), rng0

    a, b = _both(weights)
    for x, y in zip(a[:5], b[:5]):
        _close(x, y)
    W = a[2]
    for name in resampling.SCHEMES:
        ia, ib = _both(lambda: resampling.get(name)(W, 50, np.random.default_rng(8)))
        assert np.array_equal(ia, ib), name
    mdl = KalmanIDMModel()
    th0 = mdl.initial(_obs(V=7), 50, np.random.default_rng(9)).theta
    # milder weights here: a set resampled onto 1-2 survivors has a near-singular
    # covariance whose Cholesky factor amplifies round-off beyond 1e-12
    W2 = np.exp(rng.normal(size=(2, 50)))
    idx = resampling.systematic(W2 / W2.sum(axis=1, keepdims=True), 50, np.random.default_rng(1))

    def take_and_move():
        st = State(theta=th0.copy(), extra={"m": th0[..., 0].copy()})
        st.take(np.array([1, 5]), idx)
        mdl.rejuvenate(st, np.array([1, 5]), np.zeros((2, 50)), np.random.default_rng(10))
        return st.theta, st.extra["m"]

    (ta, ma), (tb, mb) = _both(take_and_move)
    _close(ta, tb)
    assert np.array_equal(ma, mb)


def test_whole_default_run_agrees() -> None:
    obs = _obs(V=10, T=30)
    ra, rb = _both(lambda: pf_filter.run(KalmanIDMModel(), obs, 100, np.random.default_rng(11), block=4))
    assert np.array_equal(ra.n_resampled, rb.n_resampled)
    _close32(ra.log_evidence, rb.log_evidence)  # the EKF row in float32 (kernels.ekf.KF)
    _close32(ra.state.theta, rb.state.theta)


def test_v_des_prior_is_centred_on_the_first_second() -> None:
    obs = _obs(V=6)
    v_ref = initial_speed(obs, 1.0)
    assert np.allclose(v_ref, np.nanmean(obs.v[:, :10], axis=1))
    mdl = KalmanIDMModel(v_des_prior=(-2.0, 8.0), bounds={"v_des": (5.0, 20.0)})
    th = mdl.initial(obs, 400, np.random.default_rng(0)).theta[..., mdl.params.index("v_des")]
    lo = np.clip(v_ref - 2.0, 5.0, 20.0)
    hi = np.clip(v_ref + 8.0, 5.0, 20.0)
    assert (th >= lo[:, None]).all() and (th <= hi[:, None]).all()
    assert (hi < v_ref + 8.0).any()  # the bound override clipped some vehicle
    assert mdl.bounds["tau"] == (0.3, 3.0)  # partial override keeps the other bounds
    assert mdl.prior_std(obs)[0] == pytest.approx(10.0 / np.sqrt(12.0))
    # through estimate's FilterConfig; a bad prior is an InputError, not a traceback
    out = est.estimate_observations(obs, default_config(params=None, n_particles=50))
    ok = out.drivers["n_steps"] > 0
    assert out.drivers.loc[ok, "v_des_q05"].ge(lo[ok.to_numpy()] - 1e-9).all()
    with pytest.raises(InputError, match="v_des_prior"):
        est.estimate_observations(obs, default_config(params=None, n_particles=50,
                                                      v_des_prior=(3.0, 1.0)))
    with pytest.raises(InputError):
        est.estimate_observations(obs, default_config(params=None, n_particles=50, no_such_option=1))


def test_whole_paper_run_is_identical_on_both_paths(shared_data) -> None:
    """Real I-80 leaders: clamped accelerations tie many particles exactly, and numpy's SIMD
    log differs from libm's in the last bit by array position; the rank key's grid keeps the
    dithering's top-k (and so every later step) the same through the kernels and the oracle."""
    from pathlib import Path

    from tests import helpers as syn

    leaders = syn.load_leaders(Path(shared_data), 30, 120)
    rng = np.random.default_rng(0)
    x, _ = syn.simulate(leaders, syn.draw_truth(len(leaders), rng), DT, rng)
    obs = syn.observe(leaders, x, 0.05, DT, rng)
    for free_road in ("idm", "linear"):
        ra, rb = _both(lambda: pf_filter.run(PaperModel(free_road=free_road), obs, 500,
                                             np.random.default_rng(1), scheme="multinomial",
                                             resample_every_step=True))
        assert np.array_equal(ra.state.theta, rb.state.theta), free_road
        _close(ra.log_evidence, rb.log_evidence, 1e-9)


def test_dither_ancestry_edge_keys() -> None:
    """The heap ranking of the ancestry path equals a stable argsort of -key when every
    ancestor ties, when some keys are -inf and when one ancestor holds all copies."""
    mdl = PaperModel()
    st0 = mdl.initial(_obs(V=3), 60, np.random.default_rng(2))
    rng = np.random.default_rng(3)
    parents = [np.zeros((3, 60)), np.where(rng.random((3, 60)) < 0.7, -np.inf, 0.0),
               np.round(rng.normal(size=(3, 60)), 1)]
    idxs = [rng.integers(0, 60, (3, 60)), rng.integers(0, 5, (3, 60)), np.full((3, 60), 7)]
    rows = np.array([0, 1, 2])
    for parent in parents:
        for idx in idxs:
            with numpy_path():
                ref = _dither(mdl, st0, rows, parent, idx, fast=False)
            assert np.array_equal(_dither(mdl, st0, rows, parent, idx, fast=True), ref)


@pytest.mark.parametrize("params", [None, ("v_des", "tau", "sigma")])
def test_window_score_is_the_step_by_step_rerun(params) -> None:
    """KalmanIDMModel.score (one fused kernel over the window) gives the log-likelihood and
    latent state of init_state + loglik step by step, for a subset of rows (with a free
    vehicle and one with a gap in its data) and a window shorter than the data."""
    obs = _obs()
    mdl = KalmanIDMModel(**({} if params is None else {"params": params}))
    st = mdl.initial(obs, 64, np.random.default_rng(1))
    rows = np.array([0, 1, 2, 7])
    const = {k: v[rows] for k, v in st.const.items()}
    t_end = 30

    def step_by_step():
        sub = obs.subset(rows)
        fresh = mdl.init_state(st.theta[rows].copy(), sub)
        ll = np.zeros((rows.size, 64))
        for t in range(t_end + 1):
            ll += mdl.loglik(fresh, sub, t, np.random.default_rng(t))
        return ll, fresh.extra

    with numpy_path():
        ref_ll, ref_x = step_by_step()
        np_ll, np_x = mdl.score(st.theta[rows], const, obs, rows, t_end)
    assert np.array_equal(np_ll, ref_ll)
    nb_step_ll, nb_step_x = step_by_step()
    ll, x = mdl.score(st.theta[rows], const, obs, rows, t_end)
    assert np.array_equal(ll, nb_step_ll)  # same kernel body, same summation order: same bits
    _close32(ll, ref_ll)  # the EKF row in float32 against the float64 oracle
    assert (ll[2] != ll[0]).all()  # the gappy vehicle's score is its own
    for k in ref_x:
        assert np.array_equal(x[k], nb_step_x[k])
        _close32(x[k], ref_x[k])


@pytest.mark.parametrize("likelihood", ["clamped", "plain"])
def test_whole_default_run_with_final_moves_agrees(likelihood) -> None:
    """The shipped default (Liu-West + final resample-move, whose re-runs use the fused
    window kernel) gives the same particles through the kernels and the oracle."""
    obs = _obs(V=10, T=30)
    mdl = KalmanIDMModel(likelihood=likelihood)
    ra, rb = _both(lambda: pf_filter.run(mdl, obs, 100, np.random.default_rng(11),
                                         block=4, final_moves=default_config().n_final_moves))
    _close32(ra.state.theta, rb.state.theta)  # float32 EKF: the same acceptances
    for k in ra.state.extra:
        _close32(ra.state.extra[k], rb.state.extra[k])


def _random_scene(rng: np.random.Generator, V: int = 40, T: int = 3):
    """Vehicles in random states behind random leaders (a quarter free, some near a
    standstill, some above any v_des): every branch of the IDM and of SUMO's clamps."""
    v = rng.uniform(0.0, 30.0, (V, T))
    v[::5] = rng.uniform(0.0, 0.3, (len(v[::5]), T))
    s = v * DT * np.arange(T) + rng.normal(0.0, 0.3, (V, T))
    lead_s = s + rng.uniform(10.0, 80.0, (V, 1))
    lead_s[::4] = np.nan
    return from_arrays(s, v, DT, lead_s=lead_s, lead_v=rng.uniform(0.0, 40.0, (V, T)), lead_length=4.5)


def test_fused_idm_forms_equal_models_idm() -> None:
    """The IDM fused into the EKF step (kernels.ekf._ekf_row: idm.idm_accel_grad and
    idm.sumo_accel_limits) and into the paper step (kernels.paper._paper_row:
    idm.idm_accel_grad) give, on random inputs, what the oracle built on models/idm.py
    gives (1e-12; the EKF row: float32's 1e-4 of :func:`_close32`). The EKF starts step 1 from a random latent state (no restart: step 0
    was valid), so the gradient and the clamps' derivatives enter the covariance."""
    rng = np.random.default_rng(21)
    obs = _random_scene(rng)
    mdl = KalmanIDMModel()
    theta = mdl.initial(obs, 64, rng).theta
    latent = {"mx": obs.s[:, 1:2] + rng.normal(0.0, 0.5, (40, 64)),
              "mv": np.maximum(0.0, obs.v[:, 1:2] + rng.normal(0.0, 2.0, (40, 64))),
              "pxx": rng.uniform(0.01, 0.1, (40, 64)), "pxv": rng.uniform(-0.01, 0.01, (40, 64)),
              "pvv": rng.uniform(0.1, 1.0, (40, 64))}

    def ekf_step():
        st = mdl.init_state(theta.copy(), obs)
        st.extra.update({k: v.copy() for k, v in latent.items()})
        return mdl.loglik(st, obs, 1, None), st.extra

    (la, ea), (lb, eb) = _both(ekf_step)
    _close32(la, lb)  # the EKF row computes in float32 (kernels.ekf.KF)
    for k in ea:
        _close32(ea[k], eb[k])
    for free_road in ("idm", "linear"):
        pm = PaperModel(free_road=free_road)
        th = pm.initial(obs, 64, np.random.default_rng(24)).theta
        la, lb = _both(lambda: pm.loglik(State(theta=th.copy()), obs, 1, np.random.default_rng(25)))
        _close(la, lb)


def test_ekf_row_vectorises_eight_wide() -> None:
    """The EKF row's float32 loops (1: the IDM and the clamps; 3: the moments and the
    Kalman update, each with its divisions) are vectorised 8 particles per AVX2
    instruction: what the float32 arithmetic is for (kernels.ekf.KF). LLVM's IR names the
    vector type whatever the host's width, so this holds on any x86 target."""
    from numba import njit

    from sumo_pf.estimation.pf.kernels import ekf

    # a fresh, uncached compile of the same source and options: a kernel loaded from
    # numba's cache has no IR to read
    fn = njit(fastmath=False, error_model="numpy")(ekf._ekf_row.py_func)
    N = 64
    row = lambda: np.ones(N, dtype=ekf.KF)  # noqa: E731
    fn(np.ones((ekf.PK_ROWS, N), dtype=ekf.KF), row(), row(), row(), row(), row(), 1e-3,
       False, 30.0, 15.0, 1.5, True, 0.1, np.empty(N), np.ones((ekf.EKF_BUF, N), dtype=ekf.KF))
    ir = "\n".join(fn.inspect_llvm(sig) for sig in fn.signatures)
    assert ir.count("fdiv <8 x float>") >= 3, "the float32 loops of _ekf_row are not vectorised 8 wide"
