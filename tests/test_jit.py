"""sumo_pf.jit: importing sumo-pf and running its kernels leaves the caller's environment
alone, and a missing numba is an ImportError that says what to install."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(code: str) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter (a clean module table and environment to observe)."""
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)


def test_import_and_kernels_leave_the_environment_unchanged() -> None:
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
    res = _run(code)
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr


def test_missing_numba_is_a_clear_import_error() -> None:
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
    res = _run(code)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("sumo-pf needs numba (pip install numba): "), res.stdout
    assert "numba" in res.stdout.split(": ", 1)[1]  # the cause follows
