"""The README's Python example runs as written, and every project file it names exists."""
from __future__ import annotations

import re

from tests.helpers import ROOT

README = (ROOT / "README.md").read_text(encoding="utf-8")


def test_python_example_runs_as_written(run_process, sumo) -> None:
    block = re.search(r"```python\n(.*?)```", README, re.S)
    assert block, "the README has no Python example"
    res = run_process("-c", block.group(1))
    assert res.returncode == 0, res.stderr


def test_named_project_files_exist() -> None:
    named = set(re.findall(r"`((?:tools|tests|docs|scenarios|networks|sumo_pf)/[\w./-]+)`", README))
    named |= set(re.findall(r"\b(tools/[\w-]+\.py)\b", README))
    missing = sorted(p for p in named if not (ROOT / p).exists())
    assert named and not missing, f"README names missing files: {missing}"
