"""The Intelligent Driver Model in pure numpy, with SUMO's semantics (no I/O, no SUMO).

This module is THE IDM of the package: value, gradient, SUMO's clamps, constants, presets.
Every function broadcasts over arrays (vehicles x particles), so the particle filter,
the offline fits and the closed-loop controllers share one definition. The numba kernels
(:mod:`sumo_pf.models.follower_kernels`, :mod:`sumo_pf.estimation.pf.kernels`) hold its
compiled, fused forms: they import every constant from here and each names the function
it fuses (tests check them against these to ~1e-12). The update is
SUMO's ballistic one (``--step-method.ballistic true``), which is also the paper's
kinematics with the ``v dt`` term restored: ``v' = max(0, v + a dt)``,
``x' = x + (v + v') dt / 2`` (= ``x + v dt + a dt^2 / 2`` while the vehicle keeps moving).

Parameter names follow the paper: ``v_des`` (desired speed, m/s), ``tau`` (time headway,
s), ``d_min`` (minimum gap, m), ``a_max`` (maximum acceleration, m/s^2), ``b_pref``
(comfortable deceleration, m/s^2), ``delta`` (exponent, 4). In SUMO they are
desiredMaxSpeed/maxSpeed, tau, minGap, accel, decel and delta.

Agreement with SUMO 1.28's carFollowModel="IDM" (tests/test_idm_sumo.py: <= 1e-9 per step,
measured ~1e-13, at dt 0.1 and 0.04, behind a real replayed leader, free road, hard stop)
holds under these conditions: ballistic update; speedFactor="1" speedDev="0";
actionStepLength = step length; ``stepping`` >= dt / 1.5 (one internal iteration);
desiredMaxSpeed = v_des and lane speed / maxSpeed above it; emergencyDecel =
``EMERGENCY_DECEL``; ``--lanechange.overtake-right true``; the gap is bumper to bumper
(SUMO's getLeader gap + minGap) and the leader speed is the one at the start of the step.
Not modelled: (1) SUMO takes the minimum of the car-following speed and its free-road speed
(gap 1e6); the free-road term is lower only for gaps beyond ~1e6 d_min / (v tau), so it is
ignored with a leader. (2) Above v_des, SUMO's free-road speed brakes against the end of
the road (MSCFModel_IDM::freeSpeed, gap = distance to the end of the route); we use the
1e6 gap there, so a driver faster than v_des on a FREE road can differ by
``a_max (s / road_left)^2`` per step. With a leader or at v <= v_des it is exact.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Mapping

import numpy as np

#: SUMO's default emergencyDecel for passenger cars: the floor of any realised acceleration.
EMERGENCY_DECEL = 9.0
#: the gap SUMO's IDM uses on a free road (MSCFModel_IDM::freeSpeed); no leader = this gap.
FREE_ROAD_GAP = 1e6
#: SUMO's NUMERICAL_EPS: gaps and desired speeds are floored at this to avoid division by 0.
NUMERICAL_EPS = 0.001
#: the deceleration (m/s^2) of IDM's minNextSpeed: a driver above v_des is capped at v_des
#: but brakes by at most max(b_pref, min(emergency decel, this)) per step.
MIN_NEXT_SPEED_DECEL = 1.5
#: that braking floor with the default emergency deceleration (the filter's v_des cap).
CAP_DECEL_FLOOR = min(EMERGENCY_DECEL, MIN_NEXT_SPEED_DECEL)

PARAM_NAMES: tuple[str, ...] = ("v_des", "tau", "d_min", "a_max", "b_pref")


@dataclass(frozen=True)
class IDMParams:
    """IDM parameters; each field may be a float or an array that broadcasts."""

    v_des: Any = 30.0
    tau: Any = 1.0
    d_min: Any = 2.0
    a_max: Any = 3.0
    b_pref: Any = 2.0
    delta: Any = 4.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def with_(self, **changes: Any) -> "IDMParams":
        return replace(self, **changes)

    @classmethod
    def from_mapping(cls, m: Mapping[str, Any]) -> "IDMParams":
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in m.items() if k in names})


#: Named parameter sets. ``default`` and ``nlfit`` are the seed paper's published
#: constants; ``paper-code-default`` is what the paper's code actually used as "default".
PRESETS: dict[str, IDMParams] = {
    "default": IDMParams(v_des=30.0, tau=1.0, d_min=2.0, a_max=3.0, b_pref=2.0),
    "nlfit": IDMParams(v_des=17.837, tau=0.918, d_min=5.249, a_max=0.758, b_pref=3.811),
    "paper-code-default": IDMParams(v_des=29.0, tau=1.5, d_min=5.0, a_max=3.0, b_pref=2.0),
}


def idm_accel(v: np.ndarray, gap: np.ndarray, v_lead: np.ndarray, p: IDMParams) -> np.ndarray:
    """IDM acceleration as SUMO computes it (MSCFModel_IDM::_v, one iteration).

    ``gap`` is the bumper-to-bumper gap (m) to the leader and ``v_lead`` its speed at the
    start of the step. Pass ``gap = np.inf`` (or NaN) where there is no leader: the
    free-road term is then used with SUMO's own convention (gap 1e6, leader speed = v_des,
    no minimum gap), so results agree with SUMO to round-off. The arithmetic follows
    SUMO's operation order, so agreement is to the last bits, not just to 1e-9.
    """
    v = np.asarray(v, dtype=float)
    gap = np.asarray(gap, dtype=float)
    two_sqrt_ab = 2.0 * np.sqrt(p.a_max * p.b_pref)
    v_des = np.maximum(NUMERICAL_EPS, p.v_des)
    free_road = (v / v_des) ** p.delta
    free = ~np.isfinite(gap)
    if free.any():
        v_pred = np.where(free, v_des, v_lead)
        dyn = np.maximum(0.0, v * p.tau + v * (v - v_pred) / two_sqrt_ab)
        s_star = np.where(free, dyn, dyn + p.d_min)
        g = np.where(free, FREE_ROAD_GAP, np.maximum(NUMERICAL_EPS, np.where(free, 1.0, gap)))
    else:  # the hot path of the filter and the fits: no masks
        s_star = np.maximum(0.0, v * p.tau + v * (v - v_lead) / two_sqrt_ab) + p.d_min
        g = np.maximum(NUMERICAL_EPS, gap)
    return p.a_max * (1.0 - free_road - (s_star * s_star) / (g * g))


def clamp_accel(a: np.ndarray, v: np.ndarray, dt: float, p: IDMParams | None = None,
                emergency_decel: float = EMERGENCY_DECEL) -> np.ndarray:
    """The acceleration SUMO realises for a planned IDM acceleration ``a`` (one step).

    Mirrors MSCFModel_IDM + MSCFModel::finalizeSpeed under the ballistic update, so the
    numpy twin and SUMO agree to round-off (tests/test_idm_sumo.py). With
    ``v_pos = max(0, v + a dt)`` (IDM's ``_v`` never plans a negative speed):

    * ``v_pos <= v_des``: ``v' = max(v_pos, v - emergency_decel dt)`` - never brakes
      harder than the emergency deceleration, never below 0 (a stop inside the step);
    * ``v_pos > v_des`` (only when the driver is faster than ``v_des``, e.g. a fitted
      ``v_des`` below the observed start speed): SUMO caps the speed at ``v_des`` but
      brakes at most by IDM's ``minNextSpeed`` deceleration ``max(b_pref, min(emergency,
      1.5))`` per step: ``v' = max(v_des, min(v - b' dt, v_pos))``.

    Without ``p`` only the physical clamps apply (``a >= -emergency_decel``, ``v' >= 0``).
    """
    a = np.asarray(a, dtype=float)
    v = np.asarray(v, dtype=float)
    if p is None:
        return np.maximum(np.maximum(a, -emergency_decel), -v / dt)
    v_pos = np.maximum(0.0, v + np.minimum(a, p.a_max) * dt)
    v_next = np.maximum(v_pos, v - emergency_decel * dt)
    over = v_pos > p.v_des
    if over.any():  # rare: only a driver faster than its desired speed
        b_min_next = np.maximum(p.b_pref, min(emergency_decel, MIN_NEXT_SPEED_DECEL))
        capped = np.maximum(p.v_des, np.minimum(v - b_min_next * dt, v_pos))
        v_next = np.where(over, capped, v_next)
    return (v_next - v) / dt


def step(x: np.ndarray, v: np.ndarray, a: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Ballistic update with a stop inside the step: ``v' = max(0, v + a dt)``,
    ``x' = x + (v + v') dt / 2``. ``a`` should already be clamped."""
    v_next = np.maximum(0.0, v + a * dt)
    return x + 0.5 * (v + v_next) * dt, v_next


def idm_accel_grad(v: np.ndarray, gap: np.ndarray, v_lead: np.ndarray, free: np.ndarray,
                   v_des: Any, tau: Any, d_min: Any, a_max: Any, b_pref: Any,
                   grad: bool = False) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """:func:`idm_accel` with delta = 4 and its gradient, for the particle filter's EKF.

    The same acceleration to round-off (tested), written as the filter's kernels compute it
    (x*x instead of np.power, the free road as a mask): ``free`` (broadcasts against ``v``)
    marks rows without a leader, which use SUMO's free-road convention (gap 1e6, leader
    speed v_des, no d_min). With ``grad`` also returns da/dv and da/dgap, which the EKF
    needs to propagate the state covariance through the IDM."""
    v_des = np.maximum(NUMERICAL_EPS, v_des)
    inv_2sab = 0.5 / np.sqrt(np.multiply(a_max, b_pref))
    v_pred = np.where(free, v_des, v_lead)
    dv = v - v_pred
    dyn = dv * inv_2sab
    dyn += tau
    dyn *= v  # v*tau + v*dv/(2 sqrt(ab))
    pos = dyn > 0.0
    np.maximum(dyn, 0.0, out=dyn)
    s_star = dyn + np.where(free, 0.0, d_min)
    g = np.where(free, FREE_ROAD_GAP, gap)
    np.maximum(g, NUMERICAL_EPS, out=g)
    ratio = s_star / g
    rv = v / v_des
    rv2 = rv * rv
    acc = rv2 * rv2
    acc += ratio * ratio
    np.subtract(1.0, acc, out=acc)
    acc *= a_max
    if not grad:
        return acc, None, None
    # d/dv: -4 v^3 / v0^4 - 2 (s*/g) (ds*/dv) / g, ds*/dv = tau + (2v - v_pred)/(2 sqrt(ab))
    ds = (v + dv) * inv_2sab
    ds += tau
    ds *= pos
    two_r_over_g = 2.0 * ratio / g
    dadv = rv2 * rv * (-4.0) / v_des
    dadv -= two_r_over_g * ds
    dadv *= a_max
    dadg = two_r_over_g * ratio  # 2 s*^2 / g^3
    dadg *= a_max
    dadg *= ~np.broadcast_to(free, dadg.shape)
    return acc, dadv, dadg


def sumo_accel_limits(v: np.ndarray, dt: float, v_des: Any, a_max: Any,
                      b_pref: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(lo, hi, dlo/dv, dhi/dv): the interval SUMO clips a noisy planned acceleration into
    at speed ``v``, i.e. :func:`clamp_accel` written as ``clip(a, lo, hi)``, so the filter
    can treat the realised acceleration as a clipped Gaussian:
    ``lo = max(-emergency, -v/dt)``, ``hi = min(a_max, max((v_des - v)/dt,
    -max(b_pref, CAP_DECEL_FLOOR)))`` (the speed cap at v_des, braking at most b' above it).
    Always lo <= hi. Exact but for one corner where SUMO's map is not monotone (a driver
    > 9 dt m/s above v_des whose planned speed stays above v_des may brake beyond the
    emergency deceleration)."""
    inv_dt = 1.0 / dt
    back = -v * inv_dt
    lo = np.maximum(-EMERGENCY_DECEL, back)
    dlo = np.where(back > -EMERGENCY_DECEL, -inv_dt, 0.0)
    cap = (np.maximum(NUMERICAL_EPS, v_des) - v) * inv_dt
    b_min = -np.maximum(b_pref, CAP_DECEL_FLOOR)
    hi = np.minimum(a_max, np.maximum(cap, b_min))
    dhi = np.where((cap < a_max) & (cap > b_min), -inv_dt, 0.0)
    return lo, hi, dlo, dhi
