"""The default mode's recommended configuration, shared by ``estimate``, ``run`` and the
calibration benchmark.

A few seconds (or a minute) of car following rarely identify the IDM's a_max and b_pref:
the filter reports them as not identified and their posterior means then drift with the
prior. They are fixed at Treiber and Kesting's textbook values (1.0 and 1.5 m/s^2), and
v_des, tau, d_min and sigma are estimated. Most drivers never drive freely in a short
window, so v_des gets a prior relative to the driver's own observed speed (-2 .. +8 m/s)
instead of a flat 5-45 m/s. Chosen on the I-80 development data (closed-loop prediction on
the Coifman-Li scenes and spacing error on the I-80 pairs), never on the US-101 scenes.
``--params all`` estimates all six with flat priors.
"""
from __future__ import annotations

from typing import Any

PARAMS: tuple[str, ...] = ("v_des", "tau", "d_min", "sigma")
OPTIONS: dict[str, Any] = {
    "v_des_prior": (-2.0, 8.0),
    "fixed_values": {"v_des": 30.0, "tau": 1.0, "d_min": 2.0, "a_max": 1.0, "b_pref": 1.5,
                     "sigma": 0.5},
}


def options() -> dict[str, Any]:
    """A fresh copy (callers may change it)."""
    return {k: (dict(v) if isinstance(v, dict) else v) for k, v in OPTIONS.items()}
