"""Shared test fixtures: where the real data lives, and skipping when it is absent."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures"
#: the real data beside the project root (see ../shared/data/SOURCES.md); overridable.
SHARED_DATA = Path(os.environ.get("SUMO_PF_SHARED_DATA", ROOT.parent / "shared" / "data"))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path of ../shared/data; the test is skipped with a clear reason when it is absent."""
    if not (SHARED_DATA / "SOURCES.md").exists():
        pytest.skip(f"real data not found at {SHARED_DATA} (set SUMO_PF_SHARED_DATA)")
    return SHARED_DATA


@pytest.fixture(scope="session")
def fixtures() -> Path:
    return FIXTURES


@pytest.fixture(scope="session")
def ngsim(fixtures) -> Path:
    """The committed real NGSIM I-80 18-column cut (tests/fixtures/ngsim/README.md)."""
    path = fixtures / "ngsim" / "i80_18col_40-46s.txt"
    assert path.exists(), f"committed fixture {path} is missing"
    return path
