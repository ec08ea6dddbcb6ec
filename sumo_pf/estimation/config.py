"""One configuration of the particle filter, shared by the CLI and the Python API.

Why one object: the recommended configuration used to be applied at four call sites under
different conditions, so ``estimate()`` from Python and ``sumo-pf estimate`` gave different
drivers on the same window. Now every caller starts from :func:`default_config` and changes
fields on it; nothing else holds a default.

The default mode's recommended configuration: a few seconds (or a minute) of car following
rarely identify the IDM's a_max and b_pref, so they are fixed at Treiber and Kesting's
textbook values (1.0 and 1.5 m/s^2) and v_des, tau, d_min and sigma are estimated. Most
drivers never drive freely in a short window, so v_des gets a prior relative to the
driver's own observed speed (-2 .. +8 m/s) instead of a flat 5-45 m/s.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Mapping

#: what the default mode estimates unless told otherwise
RECOMMENDED_PARAMS: tuple[str, ...] = ("v_des", "tau", "d_min", "sigma")
#: the values of the parameters the default mode does not estimate
RECOMMENDED_FIXED: Mapping[str, float] = {"v_des": 30.0, "tau": 1.0, "d_min": 2.0,
                                          "a_max": 1.0, "b_pref": 1.5, "sigma": 0.5}
#: v_des prior relative to the driver's observed speed (m/s)
RECOMMENDED_V_DES_PRIOR: tuple[float, float] = (-2.0, 8.0)


@dataclass(frozen=True)
class FilterConfig:
    """Everything that decides a particle filter's result, except the data and the seed."""

    mode: str = "default"
    params: tuple[str, ...] | None = RECOMMENDED_PARAMS
    n_particles: int = 500
    v_des_prior: tuple[float, float] | None = RECOMMENDED_V_DES_PRIOR
    fixed_values: Mapping[str, float] = field(default_factory=lambda: dict(RECOMMENDED_FIXED))

    def with_(self, **changes: Any) -> "FilterConfig":
        return replace(self, **changes)

    def model_options(self) -> dict[str, Any]:
        """The keyword options of the mode's model (paper mode has none)."""
        if self.mode != "default":
            return {}
        out: dict[str, Any] = {"fixed_values": dict(self.fixed_values)}
        if self.v_des_prior is not None:
            out["v_des_prior"] = tuple(self.v_des_prior)
        return out

    def estimate_kwargs(self) -> dict[str, Any]:
        """The keyword arguments of :func:`sumo_pf.estimation.pf.estimate.estimate`."""
        kw: dict[str, Any] = {"mode": self.mode, "n_particles": int(self.n_particles),
                              **self.model_options()}
        if self.mode == "default":
            kw["params"] = tuple(self.params) if self.params else None
        return kw


def default_config(mode: str = "default", **changes: Any) -> FilterConfig:
    """The recommended configuration of ``mode`` (``"default"`` or ``"paper"``), with
    ``changes`` applied (any :class:`FilterConfig` field)."""
    base = FilterConfig(mode=mode) if mode == "default" else FilterConfig(
        mode=mode, params=None, v_des_prior=None, fixed_values={})
    return base.with_(**changes) if changes else base
