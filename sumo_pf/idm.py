"""The Intelligent Driver Model in pure numpy, with SUMO's semantics (no I/O, no SUMO).

Every function broadcasts over arrays (vehicles x particles), so the particle filter,
the offline fits and the closed-loop controllers share one implementation. The update is
SUMO's ballistic one (``--step-method.ballistic true``), which is also the paper's
kinematics with the ``v dt`` term restored: ``v' = max(0, v + a dt)``,
``x' = x + (v + v') dt / 2`` (= ``x + v dt + a dt^2 / 2`` while the vehicle keeps moving).

Parameter names follow the paper: ``v_des`` (desired speed, m/s), ``tau`` (time headway,
s), ``d_min`` (minimum gap, m), ``a_max`` (maximum acceleration, m/s^2), ``b_pref``
(comfortable deceleration, m/s^2), ``delta`` (exponent, 4). In SUMO they are
desiredMaxSpeed/maxSpeed, tau, minGap, accel, decel and delta.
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
    no minimum gap), so results agree with SUMO to round-off.
    """
    v = np.asarray(v, dtype=float)
    gap = np.asarray(gap, dtype=float)
    v_lead = np.asarray(v_lead, dtype=float)
    free = ~np.isfinite(gap)
    two_sqrt_ab = 2.0 * np.sqrt(np.asarray(p.a_max, dtype=float) * np.asarray(p.b_pref, dtype=float))
    v_des = np.maximum(NUMERICAL_EPS, np.asarray(p.v_des, dtype=float))
    v_pred = np.where(free, v_des, v_lead)
    dyn = np.maximum(0.0, v * p.tau + v * (v - v_pred) / two_sqrt_ab)
    s_star = np.where(free, dyn, dyn + p.d_min)
    g = np.where(free, FREE_ROAD_GAP, np.maximum(NUMERICAL_EPS, np.where(free, 1.0, gap)))
    return p.a_max * (1.0 - (v / v_des) ** p.delta - (s_star / g) ** 2)


def clamp_accel(a: np.ndarray, v: np.ndarray, dt: float, p: IDMParams | None = None,
                emergency_decel: float = EMERGENCY_DECEL) -> np.ndarray:
    """The acceleration SUMO would realise: at least ``-emergency_decel``, at most
    ``a_max``, never driving the speed below 0 or (with ``p``) above ``v_des``."""
    a = np.maximum(np.asarray(a, dtype=float), -emergency_decel)
    v = np.asarray(v, dtype=float)
    if p is not None:
        a = np.minimum(a, p.a_max)
        a = np.minimum(a, (np.maximum(np.asarray(p.v_des, dtype=float), v) - v) / dt)
    return np.maximum(a, -v / dt)


def step(x: np.ndarray, v: np.ndarray, a: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Ballistic update with a stop inside the step: ``v' = max(0, v + a dt)``,
    ``x' = x + (v + v') dt / 2``. ``a`` should already be clamped."""
    v_next = np.maximum(0.0, v + a * dt)
    return x + 0.5 * (v + v_next) * dt, v_next
