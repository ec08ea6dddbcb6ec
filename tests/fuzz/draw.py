"""Deterministic draws from hypothesis strategies (values, not tests).

Why hypothesis: its float and integer strategies reach the edges a hand list forgets
(subnormals, -0.0, 2**63 - 1, 1e308 ...). Why through ``find``-free ``@given``: it is the
public way to draw; ``derandomize`` plus ``@seed`` make the draw the same every run.
"""
from __future__ import annotations

import math

from hypothesis import HealthCheck, Phase, given, seed as hseed, settings, strategies as st

#: per quantity, values no real recording holds (SI units or the file's own; the bounds are
#: loose on purpose: a value outside them is implausible in feet and in metres alike)
_FAR = st.floats(min_value=1e7, max_value=1e300) | st.floats(min_value=-1e300, max_value=-1e7)
_SPECIAL = st.sampled_from([math.nan, math.inf, -math.inf])
STRATEGIES = {
    "pos": _FAR | _SPECIAL,
    "lat": _FAR | _SPECIAL,
    "speed": st.floats(min_value=1e3, max_value=1e300) | st.floats(min_value=-1e300, max_value=-1.0) | _SPECIAL,
    "accel": st.floats(min_value=1e3, max_value=1e300) | st.floats(min_value=-1e300, max_value=-1e3) | _SPECIAL,
    "length": st.floats(min_value=200.0, max_value=1e300) | st.floats(min_value=-1e300, max_value=0.0) | _SPECIAL,
    "width": st.floats(min_value=100.0, max_value=1e300) | st.floats(min_value=-1e300, max_value=0.0) | _SPECIAL,
}
#: bad numeric option values: text as typed on the command line
OPTION_TEXT = st.sampled_from(["nan", "inf", "-inf", "-1", "0", "", "1e308", "-1e308", "1e12",
                               str(2**63), str(2**31), "-0", "abc"]) | \
    st.floats(allow_nan=False, allow_infinity=False).map(repr) | st.integers().map(str)


def draw(strategy: st.SearchStrategy, n: int, seed: int) -> list:
    """``n`` values of ``strategy`` (fewer if it has fewer distinct ones), the same ones
    for the same seed."""
    out: list = []

    @hseed(seed)
    @settings(max_examples=n, derandomize=False, database=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck), deadline=None)
    @given(strategy)
    def collect(x) -> None:
        if len(out) < n:
            out.append(x)

    collect()
    return out


def implausible(quantity: str, n: int, seed: int) -> list[float]:
    return draw(STRATEGIES[quantity], n, seed)


def option_values(n: int, seed: int) -> list[str]:
    return draw(OPTION_TEXT, n, seed)
