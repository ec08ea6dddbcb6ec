"""The summary table of a fuzz run: per class, cases, clean refusals, correct accepts and
everything else by kind, then the first reproducer of each failure kind."""
from __future__ import annotations

import shlex
from collections import Counter, defaultdict

from tests.fuzz.oracle import GOOD, ORDER, Outcome


def table(outcomes: list[Outcome]) -> str:
    by: dict[str, list[Outcome]] = defaultdict(list)
    for o in outcomes:
        by[o.case.split("/", 1)[0]].append(o)
    lines = ["| class | cases | clean refusals (stops) | correct accepts | anything else |",
             "|---|---:|---:|---:|---|"]
    total: Counter = Counter()
    for cls, os_ in by.items():
        c = Counter(o.kind for o in os_)
        total.update(c)
        bad = ", ".join(f"{k} {c[k]}" for k in ORDER + ["corpus error"] if c.get(k) and k not in GOOD)
        lines.append(f"| {cls} | {len(os_)} | {c['clean refusal'] + c['clean stop']} | "
                     f"{c['correct accept']} | {bad or '-'} |")
    bad = ", ".join(f"{k} {total[k]}" for k in ORDER + ["corpus error"] if total.get(k) and k not in GOOD)
    lines.append(f"| **all** | {len(outcomes)} | {total['clean refusal'] + total['clean stop']} | "
                 f"{total['correct accept']} | {bad or '-'} |")
    return "\n".join(lines)


def reproducers(outcomes: list[Outcome]) -> str:
    """The first case of each failure kind: its id, command and what was seen."""
    seen: dict[str, Outcome] = {}
    for o in outcomes:
        if o.kind not in GOOD and o.kind not in seen:
            seen[o.kind] = o
    lines = []
    for kind in sorted(seen, key=lambda k: ORDER.index(k) if k in ORDER else 99):
        o = seen[kind]
        lines.append(f"- **{kind}**: `{o.case}` (expected {o.expect}): "
                     f"`sumo-pf {shlex.join(o.argv)}` -> {o.detail}")
    return "\n".join(lines) or "- none"
