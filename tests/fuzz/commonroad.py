"""CommonRoad cases: one US-101 scene of ../shared/data, damaged as text.

Why text and not an XML library: the damage must include what no XML writer produces
(truncation, entity bombs, invalid UTF-8) and keep everything else byte-identical.
"""
from __future__ import annotations

import re
import shutil
from pathlib import Path
from typing import Callable

from tests.fuzz.case import ACCEPT, REFUSE, Case, Plan
from tests.fuzz.tables import SHARED

SCENE = SHARED / "commonroad" / "us101" / "USA_US101-1_1_T-1.xml"
CLS_SYNTAX, CLS_SEMANTIC = "commonroad:syntax", "commonroad:semantic"

BOMB = ('<?xml version="1.0"?>\n<!DOCTYPE lolz [<!ENTITY lol "lol">'
        + "".join(f'<!ENTITY lol{i} "{("&lol%s;" % (i - 1 if i > 1 else "")) * 10}">' for i in range(1, 10))
        + ']>\n<commonRoad timeStepSize="0.1">&lol9;</commonRoad>\n')


def _first(pattern: str, repl: str, count: int = 1) -> Callable[[str], str]:
    return lambda s: re.sub(pattern, repl, s, count=count, flags=re.S)


def _nth_state(tag: str, value: str, n: int = 5) -> Callable[[str], str]:
    """Set ``tag`` of the n-th trajectory state of the first obstacle."""
    def f(s: str) -> str:
        starts = [m.start() for m in re.finditer("<state>", s)]
        i = starts[n]
        j = s.index("</state>", i)
        block = re.sub(f"<{tag}>(.*?)</{tag}>" if tag in ("x", "y") else
                       f"(<{tag}>\\s*<exact>)([^<]*)(</exact>)",
                       (f"<{tag}>{value}</{tag}>" if tag in ("x", "y") else f"\\g<1>{value}\\g<3>"),
                       s[i:j], count=1)
        return s[:i] + block + s[j:]
    return f


def _reverse_time(s: str) -> str:
    """The first obstacle's trajectory times run backwards."""
    return re.sub(r"(<time>\s*<exact>)(\d+)(</exact>)",
                  lambda m: f"{m.group(1)}{1000 - int(m.group(2))}{m.group(3)}", s, count=40)


SYNTAX: dict[str, Callable[[str], str | bytes]] = {
    "truncated": lambda s: s[: len(s) // 2],
    "not_xml": lambda s: "this is not xml\n" + s,
    "billion_laughs": lambda s: BOMB,
    "external_entity": lambda s: s.replace('<?xml version="1.0" ?>', '<?xml version="1.0" ?>\n<!DOCTYPE c [<!ENTITY xxe SYSTEM "file:///etc/passwd">]>', 1).replace("<type>car</type>", "<type>&xxe;</type>", 1),
    "xinclude": lambda s: s.replace("<commonRoad ", '<commonRoad xmlns:xi="http://www.w3.org/2001/XInclude" ', 1).replace("<scenarioTags>", '<xi:include href="/etc/passwd" parse="text"/><scenarioTags>', 1),
    "invalid_utf8": lambda s: s.encode("utf-8").replace(b"<type>car</type>", b"<type>c\xffr</type>", 1),
    "nan_lanelet_point": _first(r"<x>-44\.14817827</x>", "<x>nan</x>"),
    "text_in_position": _nth_state("x", "twelve"),
    "no_obstacles": lambda s: re.sub(r"<dynamicObstacle.*?</dynamicObstacle>", "", s, flags=re.S),
    "no_lanelets": lambda s: re.sub(r"<lanelet .*?</lanelet>", "", s, flags=re.S),
    "no_time_step": _first(r' timeStepSize="0\.1"', ""),
    "empty_file": lambda s: "",
}
SEMANTIC: dict[str, Callable[[str], str | bytes]] = {
    "position_1e12": _nth_state("x", "1e12"),
    "lateral_1e9": _nth_state("y", "1e9"),
    "position_inf": _nth_state("x", "inf"),
    "speed_1e12": _nth_state("velocity", "1e12"),
    "speed_negative": _nth_state("velocity", "-30"),
    "accel_1e6": _nth_state("acceleration", "1e6"),
    "time_reversed": _reverse_time,
    "time_step_1e12": _first(r'timeStepSize="0\.1"', 'timeStepSize="1e12"'),
    "time_step_zero": _first(r'timeStepSize="0\.1"', 'timeStepSize="0"'),
    "time_step_negative": _first(r'timeStepSize="0\.1"', 'timeStepSize="-0.1"'),
    "length_negative": _first(r"<length>5\.1816</length>", "<length>-5.1816</length>"),
    "width_negative": _first(r"<width>1\.4935</width>", "<width>-1.4935</width>"),
    "width_1e6": _first(r"<width>1\.4935</width>", "<width>1e6</width>"),
    "id_above_2p63": _first(r'<dynamicObstacle id="484">', f'<dynamicObstacle id="{2**63 + 8}">'),
    "ids_above_2p53": lambda s: s.replace('<dynamicObstacle id="484">', f'<dynamicObstacle id="{2**53}">', 1).replace('<dynamicObstacle id="489">', f'<dynamicObstacle id="{2**53 + 1}">', 1),
}


def _plan(work: Path, damage: Callable[[str], str | bytes] | None) -> Plan:
    src = work / "in" / SCENE.name
    src.parent.mkdir(parents=True)
    shutil.copyfile(SCENE, src)
    if damage is not None:
        out = damage(src.read_text(encoding="utf-8"))
        src.write_bytes(out if isinstance(out, bytes) else out.encode("utf-8"))
    return Plan(["convert", str(src), "--out", str(work / "out" / "s")], inputs=[src],
                outputs=[work / "out" / "s"], names=(src.name,),
                verify=_same_table if damage is None else None, timeout=60)


def _same_table(work: Path) -> str | None:
    import pandas as pd

    import sumo_pf
    from sumo_pf.scenario.folder import Scenario

    ref = sumo_pf.read(SCENE).df.reset_index(drop=True)
    got = Scenario.load(work / "out" / "s").tracks.df.reset_index(drop=True)
    try:
        pd.testing.assert_frame_equal(got, ref, check_exact=False, rtol=1e-9)
    except AssertionError as exc:
        return "table differs from the scene's: " + " ".join(str(exc).split())[:200]
    return None


def _not_included(work: Path) -> str | None:
    """The XInclude was not followed: no line of /etc/passwd in anything written."""
    for f in (work / "out" / "s").rglob("*"):
        if f.is_file() and b"root:x:0:0" in f.read_bytes():
            return f"{f.name} holds /etc/passwd: the XInclude was followed"
    return _same_table(work)


def _big_ids(work: Path) -> str | None:
    """Ids 2^53 and 2^53 + 1 (equal as float64) stay two exact int64 ids, with the others."""
    from sumo_pf.scenario.folder import Scenario

    got = Scenario.load(work / "out" / "s").tracks.df
    ids = set(got["vehicle_id"].tolist())
    if str(got["vehicle_id"].dtype) != "int64" or not {2**53, 2**53 + 1} <= ids or 484 in ids:
        return f"ids not exact: dtype {got['vehicle_id'].dtype}, {sorted(ids)[-3:]}"
    fcd = (work / "out" / "s" / "scenario.fcd.xml").read_text()
    if f'id="{2**53 + 1}"' not in fcd:
        return "scenario.fcd.xml lost id 2^53 + 1"
    return None


#: damage that is no error and must be accepted as it is, with what it must give. XInclude:
#: contained, not refused - lxml follows an XInclude only when ``xinclude()`` is called,
#: which the reader never does, so the element is an unknown element the reader skips, like
#: any other outside the CommonRoad parts it reads (the file is valid XML and valid
#: CommonRoad otherwise). Ids above 2^53: CommonRoad ids are integers of any size; int64
#: holds them exactly (ids above 2^63 are refused: ``id_above_2p63``).
ACCEPTED: dict[str, Callable[[Path], str | None]] = {"xinclude": _not_included,
                                                     "ids_above_2p53": _big_ids}


def _case(cls: str, name: str, damage: Callable[[str], str | bytes]) -> Case:
    if name not in ACCEPTED:
        return Case(cls, name, REFUSE, lambda w: _plan(w, damage))

    def build(w: Path) -> Plan:
        plan = _plan(w, damage)
        plan.verify = ACCEPTED[name]
        return plan
    return Case(cls, name, ACCEPT, build)


def cases() -> tuple[list[Case], list[Case]]:
    syntax = [_case(CLS_SYNTAX, n, f) for n, f in SYNTAX.items()]
    syntax.append(Case(CLS_SYNTAX, "pristine", ACCEPT, lambda w: _plan(w, None)))
    semantic = [_case(CLS_SEMANTIC, n, f) for n, f in SEMANTIC.items()]
    return syntax, semantic
