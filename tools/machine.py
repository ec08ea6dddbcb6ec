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
