"""Shared fixtures, and the markers they carry.

Markers are applied by fixture, so a test is marked by what it uses, never by hand:
``shared`` (needs ../shared/data, fixture ``shared_data``), ``sumo`` (starts SUMO, fixture
``sumo``), ``slow`` (uses an expensive fixture, see :data:`SLOW_FIXTURES`, or is marked
``slow`` itself). ``pytest -m "not slow"`` is the quick loop.

With ``CI=true`` in the environment a skipped test FAILS: CI must not pass because the real
data, libsumo or numba went missing.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Callable

import pytest

from tests.helpers import FIXTURES, ROOT, SHARED_DATA

#: fixture -> the marker every test using it (directly or through another fixture) gets
FIXTURE_MARKERS: dict[str, str] = {"shared_data": "shared", "sumo": "sumo", "run_process": "slow"}
#: fixtures that cost seconds (filters over many synthetic drivers, benchmark runs)
SLOW_FIXTURES: frozenset[str] = frozenset({
    "default_fit", "mh_fit", "recommended",  # estimation/pf/test_estimate.py: coverage runs
    "generated",  # estimation/pf/test_recovery_sumo.py: drivers generated in SUMO
    "run_a",  # evaluation/test_benchmark.py: a small benchmark
})


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        names = set(getattr(item, "fixturenames", ()))
        for fixture, marker in FIXTURE_MARKERS.items():
            if fixture in names:
                item.add_marker(marker)
        if names & SLOW_FIXTURES:
            item.add_marker("slow")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    outcome = yield
    report = outcome.get_result()
    if report.skipped and os.environ.get("CI", "").lower() == "true" and not hasattr(report, "wasxfail"):
        report.outcome = "failed"
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr
        report.longrepr = f"skipped under CI=true (a skip must not pass CI): {reason}"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path of ../shared/data; the test is skipped with a clear reason when it is absent."""
    if not (SHARED_DATA / "SOURCES.md").exists():
        pytest.skip(f"real data not found at {SHARED_DATA} (set SUMO_PF_SHARED_DATA)")
    return SHARED_DATA


@pytest.fixture(scope="session")
def sumo():
    """libsumo, for tests that start SUMO; skipped with a reason when it does not import."""
    return pytest.importorskip("libsumo", reason="libsumo is not installed")


@pytest.fixture
def run_process() -> Callable[..., subprocess.CompletedProcess]:
    """``run_process(*args)`` runs ``python *args`` in a fresh interpreter from the project
    root (``run_process("-m", "sumo_pf.cli", "convert", ...)`` is the command as a user runs
    it). A second or more each, so tests that use it are ``slow``."""

    def run(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True,
                              text=True, timeout=timeout)

    return run


@pytest.fixture(scope="session")
def fixtures() -> Path:
    return FIXTURES


@pytest.fixture(scope="session")
def ngsim(fixtures) -> Path:
    """The committed real NGSIM I-80 18-column cut (tests/fixtures/ngsim/README.md)."""
    path = fixtures / "ngsim" / "i80_18col_40-46s.txt"
    assert path.exists(), f"committed fixture {path} is missing"
    return path


#: the filter configurations whose kernels :func:`warm_numba` compiles (each a distinct set:
#: the default mode's iid and AR(1) kernels, the paper mode's)
WARM_CONFIGS: tuple[tuple[str, dict], ...] = (("default", {}), ("paper", {}),
                                               ("default", {"noise": "ar1"}))


@pytest.fixture(scope="session", autouse=True)
def warm_numba(tmp_path_factory) -> None:
    """Compile (or load from numba's cache) the filter's kernels once, in this process,
    before any test: the CLI tests' subprocesses then load the cached machine code instead of
    each compiling it, and no single test carries the cold-compile time.

    Under pytest-xdist the workers split the cold compile instead of each doing all of it
    at once (both cores busy for a minute on the same work): each kernel set is compiled
    under its own file lock (shared by the session's workers), the workers start at
    different sets, and a worker that finds a set locked waits and then loads what the
    other one cached. Same kernels, same cache; only the duplicate work is gone."""
    import fcntl

    import numpy as np

    from sumo_pf.estimation.config import default_config
    from sumo_pf.estimation.pf.estimate import estimate_observations
    from sumo_pf.estimation.pf.observations import from_arrays

    t = np.arange(30) * 0.1
    lead = 30.0 + 12.0 * t
    obs = from_arrays(10.0 * t, np.full(30, 10.0), 0.1, lead_s=lead, lead_v=np.full(30, 12.0),
                      lead_length=4.5)
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    shared = tmp_path_factory.getbasetemp().parent if worker else tmp_path_factory.getbasetemp()
    first = int(worker[2:]) % len(WARM_CONFIGS) if worker[2:].isdigit() else 0
    for i in range(len(WARM_CONFIGS)):
        j = (first + i) % len(WARM_CONFIGS)
        mode, changes = WARM_CONFIGS[j]
        with open(shared / f"warm-numba-{j}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
            estimate_observations(obs, config=default_config(mode, n_particles=16, **changes),
                                  seed=0)
