"""The vector-width switch of sumo_pf.jit: on where the host has AVX-512 (and the user left
numba's CPU features alone), off with SUMO_PF_WIDE_VECTORS=0, and the same drivers table
bit for bit either way (no fast-math: wider vectors do the same operations)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from sumo_pf import jit

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "scenarios" / "i80-sample"


def _estimate(tmp: Path, name: str, **env: str) -> tuple[bytes, str]:
    """Run ``sumo-pf estimate`` on the bundled real I-80 sample in a fresh process with
    ``env``; return the drivers table's bytes and the NUMBA_CPU_FEATURES it ran with."""
    out = tmp / f"{name}.csv"
    code = ("import os, sys; from sumo_pf import cli; "
            "rc = cli.main(['estimate', '--scenario', sys.argv[1], '--window', '0:2', "
            "'--particles', '100', '--out', sys.argv[2]]); "
            "print('FEATURES=' + os.environ.get('NUMBA_CPU_FEATURES', '')); sys.exit(rc)")
    full = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CPU_FEATURES", "SUMO_PF_WIDE_VECTORS")}
    full.update(env)
    res = subprocess.run([sys.executable, "-c", code, str(SAMPLE), str(out)], env=full,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    features = [ln for ln in res.stdout.splitlines() if ln.startswith("FEATURES=")][0][9:]
    return out.read_bytes(), features


@pytest.mark.skipif(not jit.HAVE_NUMBA, reason="numba not installed")
def test_wide_vectors_switch_and_same_results(tmp_path: Path) -> None:
    import llvmlite.binding as llvm

    avx512 = "+avx512f" in llvm.get_host_cpu_features().flatten().split(",")
    wide, f_wide = _estimate(tmp_path, "wide")
    narrow, f_narrow = _estimate(tmp_path, "narrow", SUMO_PF_WIDE_VECTORS="0")
    assert f_narrow == ""  # switched off: numba's own choice
    assert f_wide.endswith(",-prefer-256-bit") == avx512
    mine, f_mine = _estimate(tmp_path, "mine", NUMBA_CPU_FEATURES="")
    assert f_mine == ""  # a user's own setting (even empty) is left alone
    assert wide == narrow == mine
    assert wide.count(b"\n") > 10  # a real table, not an empty one
