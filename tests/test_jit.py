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


def test_a_changed_kernel_source_drops_every_kernel_cache(tmp_path) -> None:
    """numba keys a cache by its own file only; a changed callee elsewhere must invalidate
    the callers' caches too (sumo_pf.jit.drop_stale_caches), and nothing else is touched."""
    from sumo_pf.jit import DIGEST_FILE, drop_stale_caches

    pkg = tmp_path / "pkg"
    (pkg / "sub" / "__pycache__").mkdir(parents=True)
    (pkg / "__pycache__").mkdir()
    (pkg / "caller.py").write_text("@njit\ndef f(): return g()\n")
    (pkg / "sub" / "callee.py").write_text("@njit\ndef g(): return 1\n")
    (pkg / "plain.py").write_text("x = 1\n")
    caches = [pkg / "__pycache__" / "caller.f-1.py311.nbi", pkg / "sub" / "__pycache__" / "callee.g-1.py311.1.nbc"]
    other = pkg / "__pycache__" / "plain.cpython-311.pyc"

    def fill() -> None:
        for f in (*caches, other):
            f.write_bytes(b"x")

    fill()
    assert drop_stale_caches(pkg)  # no digest yet: caches of unknown provenance go
    assert not any(f.exists() for f in caches) and other.exists()
    assert (pkg / "__pycache__" / DIGEST_FILE).exists()
    fill()
    assert not drop_stale_caches(pkg)  # same sources: kept
    assert all(f.exists() for f in caches)
    (pkg / "sub" / "callee.py").write_text("@njit\ndef g(): return 2\n")
    assert drop_stale_caches(pkg)  # the callee changed: the caller's cache goes too
    assert not any(f.exists() for f in caches) and other.exists()
