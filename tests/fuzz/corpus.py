"""The corpus: every class of case, generated deterministically from a seed.

``generate(seed, per_class)`` gives the fixed cases of each class (the damages listed in
issue 12 and more) plus, for the reader and argument classes, hypothesis-drawn ones up to
``per_class``. Classes that need ../shared/data are skipped with a reason when it is absent.
"""
from __future__ import annotations

import random

from tests.fuzz import commonroad, readers, scenario, special
from tests.fuzz.case import Case
from tests.fuzz.commands import OPTIONS, arg_cases
from tests.fuzz.tables import SHARED, TABLES

COMMANDS = list(OPTIONS)


def classes() -> list[str]:
    names = []
    for t in TABLES:
        names += [f"{t}:syntax", f"{t}:semantic"]
    names += ["commonroad:syntax", "commonroad:semantic", "scenario"]
    names += [f"args-{c}" for c in COMMANDS]
    return names + ["outputs", "plugin", "concurrency", "interrupt"]


def skipped() -> dict[str, str]:
    """Classes that cannot run here, with the reason."""
    if (SHARED / "SOURCES.md").exists():
        return {}
    reason = f"real data not found at {SHARED} (set SUMO_PF_SHARED_DATA)"
    out = {c: reason for c in classes() if c.startswith(("commonroad", "cf-pairs", "openacc"))}
    out.update({c: reason + " (car-following pairs)" for c in ("args-fit", "args-bench")})
    return out


def _build(cls: str, seed: int, n: int) -> list[Case]:
    fmt, _, kind = cls.partition(":")
    if fmt in TABLES:
        syntax, semantic = readers.table_cases(fmt, seed, n)
        return syntax if kind == "syntax" else semantic
    if fmt == "commonroad":
        syntax, semantic = commonroad.cases()
        return syntax if kind == "syntax" else semantic
    if cls == "scenario":
        return scenario.cases()
    if cls.startswith("args-"):
        return arg_cases(cls[5:], seed, n)
    return special.cases()[cls]


def generate(seed: int = 0, per_class: int = 0, only: list[str] | None = None) -> list[Case]:
    """The corpus. ``per_class`` > 0 adds up to that many drawn cases to a class that
    draws (readers' semantic classes, arguments); 0 gives the fixed cases only."""
    out: list[Case] = []
    skip = skipped()
    for k, cls in enumerate(classes()):
        if (only and cls not in only) or cls in skip:
            continue
        cases = _build(cls, seed + 7919 * k, per_class)
        seen: set[str] = set()
        for c in cases:
            if c.id not in seen:
                seen.add(c.id)
                out.append(c)
    return out


def pick(cases: list[Case], names: dict[str, list[str]]) -> list[Case]:
    """The named subset (class -> case names) in corpus order; an unknown name is an error."""
    ids = {f"{cls}/{n}" for cls, ns in names.items() for n in ns}
    chosen = [c for c in cases if c.id in ids]
    missing = ids - {c.id for c in chosen}
    if missing:
        raise KeyError(f"not in the corpus: {sorted(missing)}")
    return chosen


def sample(cases: list[Case], n: int, seed: int) -> list[Case]:
    """At most ``n`` cases of each class, a seeded choice that keeps every accept case."""
    rng = random.Random(seed)
    by: dict[str, list[Case]] = {}
    for c in cases:
        by.setdefault(c.cls, []).append(c)
    out = []
    for cls, cs in by.items():
        keep = [c for c in cs if c.expect == "accept"]
        rest = [c for c in cs if c.expect != "accept"]
        out += keep + rng.sample(rest, max(0, min(len(rest), n - len(keep))))
    return out
