"""What every performance tool prints first: the machine its figures were taken on.

Why: a timing means little without the processor behind it (figures from different
machines must not be compared blindly). The tools run as scripts, so ``tools/`` is on
``sys.path`` and they import this module by its plain name.
"""
from __future__ import annotations

import os
import platform
from pathlib import Path


def cpu_name() -> str:
    """The processor's model name (Linux: /proc/cpuinfo; elsewhere what platform knows)."""
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def describe() -> str:
    """``<model>, <n> logical CPUs``."""
    return f"{cpu_name()}, {os.cpu_count()} logical CPUs"


def vector_width() -> str:
    """The widest SIMD registers the host has and numba (LLVM) may use, e.g. ``AVX2, 256-bit``
    (from llvmlite's host features; LLVM's default tuning keeps AVX-512 hosts at 256-bit
    vectors unless NUMBA_CPU_FEATURES says ``-prefer-256-bit``, see sumo_pf/jit.py)."""
    import llvmlite.binding as llvm

    feats = llvm.get_host_cpu_features()
    for flag, name, bits in (("avx512f", "AVX-512", 512), ("avx2", "AVX2", 256), ("avx", "AVX", 256),
                             ("sse2", "SSE2", 128)):
        if feats.get(flag, False):
            return f"{name}, {bits}-bit vectors"
    return "no x86 SIMD feature found"
