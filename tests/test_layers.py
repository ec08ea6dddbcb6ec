"""The package's layers import one way only (DESIGN.md): a test that reads every import.

Why a test: a layout that names the pipeline is only true while nothing imports upwards;
the first lazy import that reaches back up (a controller in ``models`` calling the filter,
a writer in ``scenario`` asking the closed loop for a constant) would go unnoticed.
Function-level (lazy) imports count the same as module-level ones.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "sumo_pf"

#: layer -> the layers it may import (itself included)
ALLOWED: dict[str, set[str]] = {
    "base": {"base"},
    "data": {"base", "data"},
    "models": {"base", "data", "models"},
    "sumo": {"base", "data", "models", "sumo"},
    "scenario": {"base", "data", "models", "sumo", "scenario"},
    "estimation": {"base", "data", "models", "estimation"},
    "evaluation": {"base", "data", "models", "sumo", "scenario", "estimation", "evaluation"},
    "cli": {"base", "data", "models", "sumo", "scenario", "estimation", "evaluation", "cli"},
    "api": {"base", "data", "models", "sumo", "scenario", "estimation", "evaluation", "cli"},
}


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def layer(module: str) -> str:
    parts = module.split(".")
    if parts == ["sumo_pf"]:
        return "api"  # the package's lazy facade (sumo_pf.read, sumo_pf.estimate, ...)
    return parts[1] if len(parts) > 1 and parts[1] in ALLOWED else "base"


def imports(path: Path) -> set[str]:
    """Every sumo_pf module ``path`` imports, at any depth, relative imports resolved."""
    me = module_name(path)
    pkg = me if path.name == "__init__.py" else me.rsplit(".", 1)[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith("sumo_pf"))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.startswith("sumo_pf"):
                found.add(mod)
                found.update(f"{mod}.{a.name}" for a in node.names
                             if (PACKAGE.parent / f"{mod}.{a.name}".replace(".", "/")).with_suffix(".py").exists())
    return found


MODULES = sorted(PACKAGE.rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: module_name(p))
def test_imports_point_down(path: Path) -> None:
    me = layer(module_name(path))
    upward = sorted(m for m in imports(path) if layer(m) not in ALLOWED[me])
    assert not upward, f"{module_name(path)} ({me}) imports upwards: {upward}"


def test_no_import_cycles_between_modules() -> None:
    graph = {module_name(p): {m for m in imports(p) if m != module_name(p)} for p in MODULES}
    known = set(graph)

    def resolve(m: str) -> str | None:  # "sumo_pf.x.y" may name a module or a name in one
        while m and m not in known:
            m = m.rsplit(".", 1)[0] if "." in m else ""
        return m or None

    edges = {a: {r for m in bs if (r := resolve(m)) and r != a and not a.startswith(r + ".")
                 and r != "sumo_pf"}
             for a, bs in graph.items()}
    cycles: list[list[str]] = []
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(a: str) -> None:
        state[a] = 1
        stack.append(a)
        for b in sorted(edges.get(a, ())):
            if state.get(b) == 1:
                cycles.append(stack[stack.index(b):] + [b])
            elif b not in state:
                visit(b)
        stack.pop()
        state[a] = 2

    for a in sorted(edges):
        if a not in state:
            visit(a)
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)
