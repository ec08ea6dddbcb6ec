"""The particle filter in plain numpy: the oracle the fused kernels are tested against.

These are the numpy formulations the kernels of :mod:`sumo_pf.estimation.pf.kernels`
replaced (the readable statement of what each kernel computes). Each function has the
signature of the method it stands in for; :func:`numpy_path` swaps them in for a ``with``
block, so a test can run the same code (a step, a move, a whole filter run) once through
the kernels and once through numpy and compare: the random numbers are drawn in the same
order either way.
"""
from __future__ import annotations

import contextlib
from typing import Any, Iterator

import numpy as np
from scipy.special import erfc

from sumo_pf.estimation.pf import resampling
from sumo_pf.estimation.pf.kernels.ekf import CLIP_TAIL, UNCLAMPED_HI
from sumo_pf.estimation.pf.model import KalmanIDMModel, State, rank_key
from sumo_pf.estimation.pf.paper_model import PAPER_FIXED, PaperModel
from sumo_pf.estimation.pf.observations import Observations
from sumo_pf.estimation.pf.weights import Weights, logsumexp_rows
from sumo_pf.models import idm
from sumo_pf.models.idm import idm_accel_grad, sumo_accel_limits

LOG_2PI = float(np.log(2.0 * np.pi))
_SQRT1_2 = float(np.sqrt(0.5))
_INV_SQRT_2PI = float(1.0 / np.sqrt(2.0 * np.pi))


def _col(x: np.ndarray) -> np.ndarray:
    return x[:, None]


# --------------------------------------------------------------------------- shared maths
def clipped_normal_moments(mu: np.ndarray, s: Any, lo: np.ndarray, hi: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Mean, variance and (P(below lo), P(inside), P(above hi)) of clip(N(mu, s^2), lo, hi):
    SUMO's realised acceleration, moment-matched for the EKF (step 3 of
    kernels.ekf._ekf_row, the same operations; its normal tails come from vmath). The
    moments are of w = z - c with z = clip(eps, alpha, beta) and c = clip(0, alpha, beta),
    so neither cancels catastrophically when the mass sits on one clamp."""
    inv_s = 1.0 / s
    al = (lo - mu) * inv_s
    be = (hi - mu) * inv_s
    near_a = al > -CLIP_TAIL
    near_b = be < CLIP_TAIL
    pa = np.where(near_a, _INV_SQRT_2PI * np.exp(-0.5 * al * al), 0.0)
    Pa = np.where(near_a, 0.5 * erfc(-al * _SQRT1_2), 0.0)
    pb = np.where(near_b, _INV_SQRT_2PI * np.exp(-0.5 * be * be), 0.0)
    Qb = np.where(near_b, 0.5 * erfc(be * _SQRT1_2), 0.0)
    pin = (1.0 - Pa) - Qb
    c = np.minimum(np.maximum(0.0, al), be)
    da = al - c
    db = be - c
    m1 = da * Pa + db * Qb + (pa - pb) - c * pin
    m2 = da * da * Pa + db * db * Qb + pin * (1.0 + c * c) + (al - 2.0 * c) * pa - (be - 2.0 * c) * pb
    var = np.maximum(m2 - m1 * m1, 0.0)
    return mu + s * (c + m1), (s * s) * var, Pa, pin, Qb


def top_k_indices(logw: np.ndarray, k: int) -> np.ndarray:
    """Per row, the indices of the k largest values (ties broken by index: deterministic)."""
    order = np.argsort(-logw, axis=1, kind="stable")
    return order[:, :k]


def inverse_cdf(W: np.ndarray, u: np.ndarray) -> np.ndarray:
    """resampling._inverse_cdf: rows offset by their row number so ONE searchsorted serves
    all vehicles."""
    V, N = W.shape
    c = np.cumsum(W, axis=1)
    c /= c[:, -1:]
    off = np.arange(V, dtype=float)[:, None]
    flat = (c + off).ravel()
    idx = np.searchsorted(flat, (u + off).ravel(), side="right").reshape(u.shape)
    idx -= (np.arange(V) * N)[:, None]
    np.clip(idx, 0, N - 1, out=idx)
    return idx


# --------------------------------------------------------------------------- State, Weights
def take(self: State, rows: np.ndarray, idx: np.ndarray) -> None:
    """State.take."""
    self.theta[rows] = np.take_along_axis(self.theta[rows], idx[:, :, None], axis=1)
    for arr in self.extra.values():
        arr[rows] = np.take_along_axis(arr[rows], idx, axis=1)


def weights_add(self: Weights, loglik: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
    """Weights.add (without the kernel's caches of W and the ESS)."""
    V, N = self.logw.shape
    self._W = self._ess = None
    todo = np.ones(V, dtype=bool) if rows is None else np.asarray(rows, dtype=bool)
    ll = np.where(np.isnan(loglik), -np.inf, loglik)
    new = self.logw + ll
    inc = np.zeros(V)
    inc[todo] = logsumexp_rows(new[todo])
    ok = todo & np.isfinite(inc)
    self.logw[ok] = new[ok] - inc[ok, None]
    return inc


# --------------------------------------------------------------------------- paper model
def paper_loglik_eps(self: PaperModel, state: State, obs: Observations, t: int,
                     eps: np.ndarray) -> np.ndarray:
    """PaperModel.loglik given its sampled N(0, 1) ``eps`` (V, N)."""
    dt = obs.dt
    v_des, sigma = state.theta[..., 0], state.theta[..., 1]
    s, v = _col(obs.s[:, t]), _col(obs.v[:, t])
    gap = obs.gap[:, t]
    free = _col(obs.free[:, t])
    with np.errstate(invalid="ignore"):
        a, _, _ = idm_accel_grad(v, _col(gap), _col(obs.lead_v[:, t]), free, v_des,
                                 PAPER_FIXED["tau"], PAPER_FIXED["d_min"],
                                 PAPER_FIXED["a_max"], PAPER_FIXED["b_pref"])
        if self.free_road == "linear":
            a = np.where(free, v_des - v, a)
        a += sigma * eps
        np.clip(a, -idm.EMERGENCY_DECEL, PAPER_FIXED["a_max"], out=a)
        np.maximum(a, -v / dt, out=a)  # never drive backwards within the step
        x_next = s + v * dt + 0.5 * dt * dt * a
        sd = sigma * (dt * dt)
        z = (_col(obs.s[:, t + 1]) - x_next) / sd
        ll = -0.5 * z * z - np.log(sd) - 0.5 * LOG_2PI
    return np.where(_col(obs.step_valid[:, t]), ll, 0.0)


def paper_loglik(self: PaperModel, state: State, obs: Observations, t: int,
                 rng: np.random.Generator) -> np.ndarray:
    """PaperModel.loglik: noise only for the vehicles whose step is valid."""
    valid = obs.step_valid[:, t]
    eps = np.zeros(state.theta.shape[:2])
    eps[valid] = rng.standard_normal((int(valid.sum()), eps.shape[1]))
    return paper_loglik_eps(self, state, obs, t, eps)


def paper_dither(self: PaperModel, state: State, rows: np.ndarray, ancestor_logw: np.ndarray | None,
                 rng: np.random.Generator, ancestry: tuple[np.ndarray, np.ndarray] | None) -> None:
    """PaperModel._dither: a full stable sort of the rank keys per row."""
    n = state.theta.shape[1]
    k = int(np.ceil(self.dither_frac * n))
    v_set = np.asarray(self.dither_v, dtype=float)
    s_set = np.asarray(self.dither_sigma, dtype=float)
    c = rng.integers(0, v_set.size * s_set.size, size=(rows.size, k))
    dv = v_set[c // s_set.size]
    ds = s_set[c % s_set.size]
    if ancestor_logw is None:
        assert ancestry is not None
        ancestor_logw = np.take_along_axis(ancestry[1], ancestry[0], axis=1)
    top = top_k_indices(rank_key(ancestor_logw), k)  # (R, k)
    th = state.theta[rows]
    sel = np.take_along_axis(th, top[:, :, None], axis=1)
    sel[..., 0] += dv
    sel[..., 1] += ds
    np.maximum(sel[..., 0], self.v_des_floor, out=sel[..., 0])
    np.maximum(sel[..., 1], self.sigma_floor, out=sel[..., 1])
    np.put_along_axis(th, top[:, :, None], sel, axis=1)
    state.theta[rows] = th


# --------------------------------------------------------------------------- default model
def _value(self: KalmanIDMModel, theta: np.ndarray, name: str) -> Any:
    if name in self.params:
        return theta[..., self.params.index(name)]
    return self.fixed_values[name]


def kalman_loglik(self: KalmanIDMModel, state: State, obs: Observations, t: int,
                  rng: np.random.Generator | None) -> np.ndarray:
    """KalmanIDMModel.loglik: the latent (re)start, then one EKF step. A vehicle whose step
    is not valid keeps its latent state (it restarts at the next valid step)."""
    dt = obs.dt
    h2 = 0.5 * dt * dt
    e = state.extra
    mx, mv, pxx, pxv, pvv = e["mx"], e["mv"], e["pxx"], e["pxv"], e["pvv"]
    present = obs.present[:, t]
    prev_ok = obs.step_valid[:, t - 1] if t > 0 else np.zeros_like(present)
    fresh = present & ~prev_ok
    if fresh.any():
        mx[fresh] = obs.s[fresh, t][:, None]
        mv[fresh] = obs.v[fresh, t][:, None]
        pxx[fresh] = state.const["r2"][fresh]
        pxv[fresh] = 0.0
        pvv[fresh] = state.const["pvv0"][fresh]
    invalid = ~obs.step_valid[:, t]
    kept = [a[invalid].copy() for a in (mx, mv, pxx, pxv, pvv)] if invalid.any() else None
    th = state.theta
    free = _col(obs.free[:, t])
    lead_back = _col(obs.lead_back[:, t])
    sigma = _value(self, th, "sigma")
    with np.errstate(invalid="ignore", over="ignore"):
        gap = lead_back - mx
        a, dadv, dadg = idm_accel_grad(mv, gap, _col(obs.lead_v[:, t]), free,
                                       _value(self, th, "v_des"), _value(self, th, "tau"),
                                       _value(self, th, "d_min"), _value(self, th, "a_max"),
                                       _value(self, th, "b_pref"), grad=True)
        # SUMO's clamps act on the NOISY acceleration: predict with the moments of the
        # clipped Gaussian; its mean moves with mu by P(inside), with the clamps by P(on them)
        lo, hi, dlo, dhi = sumo_accel_limits(mv, dt, _value(self, th, "v_des"),
                                             _value(self, th, "a_max"), _value(self, th, "b_pref"))
        if getattr(self, "likelihood", "clamped") == "plain":  # the lower clamps only
            hi = np.full(np.broadcast(hi, a).shape, UNCLAMPED_HI)
            dhi = np.zeros_like(hi)
        a, q, p_lo, p_in, p_hi = clipped_normal_moments(a, sigma, lo, hi)
        dadv = dadv * p_in + dlo * p_lo + dhi * p_hi
        dadg = dadg * p_in
        # Jacobian of (x, v) -> (x + v dt + a h2, v + a dt); d a/d x = -d a/d gap
        f11 = 1.0 - h2 * dadg
        f12 = dt + h2 * dadv
        f21 = -dt * dadg
        f22 = 1.0 + dt * dadv
        mx += mv * dt
        mx += a * h2
        mv += a * dt
        np.maximum(mv, 0.0, out=mv)
        nxx = f11 * f11 * pxx + 2.0 * f11 * f12 * pxv + f12 * f12 * pvv + q * (h2 * h2)
        nxv = f11 * f21 * pxx + (f11 * f22 + f12 * f21) * pxv + f12 * f22 * pvv + q * (h2 * dt)
        nvv = f21 * f21 * pxx + 2.0 * f21 * f22 * pxv + f22 * f22 * pvv + q * (dt * dt)
        # observe the next position: y = x + N(0, r^2)
        S = nxx + state.const["r2"]
        innov = _col(obs.s[:, t + 1]) - mx
        ll = innov * innov / S
        ll += np.log(S)
        ll += LOG_2PI
        ll *= -0.5
        kx = nxx / S
        kv = nxv / S
        mx += kx * innov
        mv += kv * innov
        r_over_s = state.const["r2"] / S
        pxx[...] = nxx * r_over_s
        pxv[...] = nxv * r_over_s
        pvv[...] = nvv - kv * nxv
    if kept is not None:
        for arr, k in zip((mx, mv, pxx, pxv, pvv), kept):
            arr[invalid] = k
    return np.where(_col(obs.step_valid[:, t]), ll, 0.0)


def kalman_score(self: KalmanIDMModel, theta: np.ndarray, const: dict[str, np.ndarray],
                 obs: Observations, rows: np.ndarray, t_end: int
                 ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """KalmanIDMModel.score: the window re-run as a loop of loglik calls."""
    R, n = theta.shape[:2]
    z = np.zeros((R, n))
    st = State(theta=theta, extra={k: z.copy() for k in ("mx", "mv", "pxx", "pxv", "pvv")},
               const=const)
    sub = obs.subset(rows)
    ll = np.zeros((R, n))
    for t in range(t_end + 1):
        ll += self.loglik(st, sub, t, None)  # type: ignore[arg-type]  # deterministic
    return ll, st.extra


def kalman_mh_sweeps(self: KalmanIDMModel, *args: Any) -> None:
    """No fused MH move: the filter runs its generic one (filter.mh_move)."""
    return None


def kalman_rejuvenate(self: KalmanIDMModel, state: State, rows: np.ndarray,
                      ancestor_logw: np.ndarray | None, rng: np.random.Generator,
                      ancestry: tuple[np.ndarray, np.ndarray] | None = None) -> None:
    """KalmanIDMModel.rejuvenate: Liu-West in logit space with numpy's Cholesky."""
    if rows.size == 0:
        return
    a = (3.0 * self.shrink - 1.0) / (2.0 * self.shrink)
    R, P = rows.size, state.theta.shape[2]
    if "lo" in state.const:
        lo, hi = state.const["lo"][rows], state.const["hi"][rows]
    else:
        lo, hi = np.broadcast_to(self._lo, (R, P)), np.broadcast_to(self._hi, (R, P))
    const = {"lo": lo, "hi": hi}
    z = self.to_z(state.theta[rows], const)  # (R, N, P)
    zbar = z.mean(axis=1, keepdims=True)
    dz = z - zbar
    cov = np.einsum("rnp,rnq->rpq", dz, dz) / z.shape[1]
    cov += 1e-9 * np.eye(z.shape[2])
    L = np.linalg.cholesky(cov)
    eps = rng.standard_normal(z.shape)
    z_new = a * z + (1.0 - a) * zbar + np.sqrt(1.0 - a * a) * np.einsum("rpq,rnq->rnp", L, eps)
    state.theta[rows] = self.from_z(z_new, const)


# --------------------------------------------------------------------------- the switch
_SWAPS: tuple[tuple[Any, str, Any], ...] = (
    (State, "take", take),
    (Weights, "add", weights_add),
    (resampling, "_inverse_cdf", inverse_cdf),
    (PaperModel, "loglik", paper_loglik),
    (PaperModel, "_dither", paper_dither),
    (KalmanIDMModel, "loglik", kalman_loglik),
    (KalmanIDMModel, "score", kalman_score),
    (KalmanIDMModel, "mh_sweeps", kalman_mh_sweeps),
    (KalmanIDMModel, "rejuvenate", kalman_rejuvenate),
    # the whole-window kernels would bypass the swapped steps: the step loop instead
    (KalmanIDMModel, "run_window", None),
    (PaperModel, "run_window", None),
)


@contextlib.contextmanager
def numpy_path() -> Iterator[None]:
    """Run the filter through the numpy oracle instead of the kernels inside the block."""
    saved = [(owner, name, getattr(owner, name)) for owner, name, _ in _SWAPS]
    try:
        for owner, name, fn in _SWAPS:
            setattr(owner, name, fn)
        yield
    finally:
        for owner, name, fn in saved:
            setattr(owner, name, fn)

