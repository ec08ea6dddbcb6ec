"""sumo_pf.jit: importing sumo-pf and running its kernels leaves the caller's environment
alone, and a missing numba is an ImportError that says what to install."""
from __future__ import annotations



def test_import_and_kernels_leave_the_environment_unchanged(run_process) -> None:
    """In a fresh interpreter: a clean module table and environment to observe."""
    code = """
import os
before = dict(os.environ)
import numpy as np
import sumo_pf
from sumo_pf.estimation.pf.weights import Weights
from sumo_pf.models.follower import simulate_follower
from sumo_pf.models.idm import PRESETS
w = Weights(2, 8)
w.add(np.random.default_rng(0).normal(size=(2, 8)))
simulate_follower(np.arange(20.0) + 30.0, np.ones(20), 4.5, 0.0, 1.0, PRESETS["default"], 0.1)
assert dict(os.environ) == before, set(os.environ.items()) ^ set(before.items())
print("ok")
"""
    res = run_process("-c", code)
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr


def test_missing_numba_is_a_clear_import_error(run_process) -> None:
    code = """
import sys
sys.modules["numba"] = None  # what an absent numba looks like to an import
try:
    import sumo_pf.jit
except ImportError as exc:
    print(exc)
else:
    raise SystemExit("sumo_pf.jit imported without numba")
"""
    res = run_process("-c", code)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("sumo-pf needs numba (pip install numba): "), res.stdout
    assert "numba" in res.stdout.split(": ", 1)[1]  # the cause follows
