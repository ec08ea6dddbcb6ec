"""Reader cases: `sumo-pf convert` on damaged copies of every format's input.

Two kinds of damage. Syntax (truncated rows, bad numbers, missing columns, encodings): the
file cannot be read as written. Semantic (a position of 1e12, a negative width, time going
back, ids beyond float precision): the file parses but describes no possible traffic. Both
must be refused with exit 2 and one line naming the file; a few harmless variants (CRLF,
no final newline) must give exactly the pristine file's table.
"""
from __future__ import annotations

import random
from pathlib import Path
from typing import Callable

from tests.fuzz.case import ACCEPT, REFUSE, Case, Plan, fmt
from tests.fuzz.draw import implausible
from tests.fuzz.tables import TABLES, Table

Rows = list[list[str]]
Mutation = Callable[[Rows, Table, int], Rows]  # (rows, table, data start) -> rows


def _split(path: Path) -> Rows:
    return [line.split(",") for line in path.read_text(encoding="utf-8").splitlines()]


def _join(rows: Rows) -> str:
    return "".join(",".join(r) + "\n" for r in rows)


def _mid(rows: Rows, start: int) -> int:
    return start + (len(rows) - start) // 2


def _vehicle_rows(rows: Rows, t: Table, start: int) -> list[int]:
    """Row indices of the middle row's vehicle (just that row when the format has no id)."""
    i = _mid(rows, start)
    if "id" not in t.cols:
        return [i]
    c = t.cols["id"]
    return [k for k in range(start, len(rows)) if rows[k][c] == rows[i][c]]


def _set(col: str, value: float | int | str, whole_vehicle: bool = False) -> Mutation:
    def mutate(rows: Rows, t: Table, start: int) -> Rows:
        c = t.cols[col]
        for k in (_vehicle_rows(rows, t, start) if whole_vehicle else [_mid(rows, start)]):
            rows[k][c] = fmt(value)
        return rows
    return mutate


def _set_all(col: str, value: float) -> Mutation:
    def mutate(rows: Rows, t: Table, start: int) -> Rows:
        for r in rows[start:]:
            r[t.cols[col]] = fmt(value)
        return rows
    return mutate


def _time_back(rows: Rows, t: Table, start: int) -> Rows:
    """The middle row's time jumps 290 s back (as the OpenACC/pairs case of the issue)."""
    c = t.cols["time"]
    i = _mid(rows, start)
    back = float(rows[i][c]) - 290.0 / t.time_unit
    rows[i][c] = str(int(back)) if rows[i][c].strip().lstrip("-").isdigit() else f"{back:.3f}"
    return rows


def _big_ids(base: int) -> Mutation:
    """Two vehicles get ids ``base`` and ``base + 1`` (equal once parsed as float64)."""
    def mutate(rows: Rows, t: Table, start: int) -> Rows:
        c = t.cols["id"]
        ids = list(dict.fromkeys(r[c] for r in rows[start:]))
        new = {ids[0]: str(base), ids[1]: str(base + 1)}
        for r in rows[start:]:
            r[c] = new.get(r[c], r[c])
        return rows
    return mutate


def _reuse_overlap(rows: Rows, t: Table, start: int) -> Rows:
    """A vehicle takes the id of another vehicle seen at the same frames (the first such pair)."""
    c, tc = t.cols["id"], t.cols.get("frame", t.cols["time"])
    seen: dict[str, str] = {}
    for r in rows[start:]:
        if r[tc] in seen and seen[r[tc]] != r[c]:
            a, b = seen[r[tc]], r[c]
            break
        seen.setdefault(r[tc], r[c])
    for r in rows[start:]:
        if r[c] == b:
            r[c] = a
    return rows


def _one_row(rows: Rows, t: Table, start: int) -> Rows:
    return rows[:start + 1]


#: semantic damage: name -> (quantity the format must have, mutation)
SEMANTIC: dict[str, tuple[str, Mutation]] = {
    "pos_1e12": ("pos", _set("pos", 1e12)),
    "pos_nan": ("pos", _set("pos", float("nan"))),
    "pos_neg_1e12": ("pos", _set("pos", -1e12)),
    # beyond any coordinate: 1e300 - 1e300 is NaN inside a projection, and the refusal
    # must name the value in the file, not that NaN (OpenACC said "value nan")
    "pos_1e300": ("pos", _set("pos", 1e300)),
    "lat_1e9_all_rows": ("lat", _set_all("lat", 1e9)),
    "lat_1e9": ("lat", _set("lat", 1e9)),
    "width_negative": ("width", _set("width", -1.0, whole_vehicle=True)),
    "width_1e6": ("width", _set("width", 1e6, whole_vehicle=True)),
    "length_negative": ("length", _set("length", -5.0, whole_vehicle=True)),
    "length_zero": ("length", _set("length", 0.0, whole_vehicle=True)),
    "speed_1e12": ("speed", _set("speed", 1e12)),
    "speed_inf": ("speed", _set("speed", float("inf"))),
    "speed_negative": ("speed", _set("speed", -40.0)),
    "accel_1e6": ("accel", _set("accel", 1e6)),
    "time_backwards_290s": ("time", _time_back),
    "ids_above_2p53": ("id", _big_ids(2**53)),
    "ids_above_2p63": ("id", _big_ids(2**63 + 8)),
    "id_reused_overlapping": ("id", _reuse_overlap),
    "lane_99": ("lane", _set("lane", 99, whole_vehicle=True)),
    "one_row": ("time", _one_row),
}


#: semantic-looking changes that are valid data: name -> verify(work, table). Ids 2^53 and
#: 2^53 + 1 fit int64 and are read from the text, so they must be kept exact and distinct
#: (the issue's complaint was that float64 merged them), not refused.
VALID: dict[str, Callable[[Path, Table], str | None]] = {
    "ids_above_2p53": lambda w, t: same_but_big_ids(w, t, 2**53),
}


def _text(fn: Callable[[str], str | bytes]) -> Callable[[Path], None]:
    def apply(path: Path) -> None:
        out = fn(path.read_text(encoding="utf-8"))
        path.write_bytes(out if isinstance(out, bytes) else out.encode("utf-8"))
    return apply


def _cut_line(text: str) -> str:
    lines = text.splitlines(keepends=True)
    i = len(lines) // 2
    return "".join(lines[:i]) + lines[i][: len(lines[i]) // 2]


def _bad_cell(value: str, col: str) -> Callable[[Path, Table], None]:
    def apply(path: Path, t: Table) -> None:
        rows = _split(path)
        rows[_mid(rows, t.head)][t.cols[col]] = value
        path.write_text(_join(rows), encoding="utf-8")
    return apply


def _drop_col(col: str) -> Callable[[Path, Table], None]:
    def apply(path: Path, t: Table) -> None:
        rows = _split(path)
        c = t.cols[col]
        head = rows[: max(t.head - 1, 0)]
        path.write_text(_join(head + [r[:c] + r[c + 1:] for r in rows[len(head):]]), encoding="utf-8")
    return apply


def _garbage(path: Path, t: Table) -> None:
    path.write_bytes(random.Random(12).randbytes(4096))


def _invalid_utf8(path: Path, t: Table) -> None:
    data = path.read_bytes()
    i = data.index(b"\n", len(data) // 2) + 1
    path.write_bytes(data[:i] + b"\xff\xfe\xc3(" + data[i:])


def _cut_last_row(s: str) -> str:
    """The file ending halfway through its last row (a cut download): the row loses fields.
    Not "the last 7 characters": in a file whose last field is ``0.000000\r\n`` (the raw
    NGSIM 18-column file) that leaves ``0.`` - a valid number, and that file is then the
    same as a valid one without a final newline (a benign case), which no reader can tell."""
    body = s.rstrip("\r\n")
    last = body.rsplit("\n", 1)[-1]
    return body[: len(body) - (len(last) - len(last) // 2)]


#: syntax damage: name -> function(path, table) changing the file in place
SYNTAX: dict[str, Callable[[Path, Table], None]] = {
    "truncated_mid_row": lambda p, t: _text(_cut_line)(p),
    "truncated_last_row": lambda p, t: _text(_cut_last_row)(p),
    "bad_number_pos": _bad_cell("12.3.4", "pos"),
    "text_in_speed": _bad_cell("fast", "speed"),
    "empty_time_cell": _bad_cell("", "time"),
    "missing_speed_column": _drop_col("speed"),
    "extra_field": _bad_cell("1,2,3", "time"),
    "empty_file": lambda p, t: p.write_bytes(b""),
    "header_only": lambda p, t: _text(lambda s: "".join(s.splitlines(keepends=True)[: max(t.head, 1)]))(p),
    "binary_garbage": _garbage,
    "invalid_utf8": _invalid_utf8,
    "utf16": lambda p, t: p.write_bytes(p.read_text(encoding="utf-8").encode("utf-16")),
    "nul_bytes": lambda p, t: _text(lambda s: s[: len(s) // 2] + "\x00" * 64 + s[len(s) // 2:])(p),
    "semicolons": lambda p, t: _text(lambda s: s.replace(",", ";"))(p),
}

#: harmless variants: the table must equal the pristine file's
BENIGN: dict[str, Callable[[Path, Table], None]] = {
    "pristine": lambda p, t: None,
    "crlf": lambda p, t: _text(lambda s: s.replace("\n", "\r\n"))(p),
    "no_final_newline": lambda p, t: _text(lambda s: s.rstrip("\n"))(p),
}


def same_table(work: Path, t: Table) -> str | None:
    """Verify an accepted convert: the scenario loads and its table is the pristine one's."""
    import pandas as pd

    import sumo_pf
    from sumo_pf.scenario.folder import Scenario

    ref = sumo_pf.read(t.make(work / "ref"), **t.options).df.reset_index(drop=True)
    got = Scenario.load(work / "out" / "s").tracks.df.reset_index(drop=True)
    try:
        pd.testing.assert_frame_equal(got, ref, check_exact=False, rtol=1e-9)
    except AssertionError as exc:
        return "table differs from the pristine file's: " + " ".join(str(exc).split())[:200]
    return None


def same_but_big_ids(work: Path, t: Table, base: int) -> str | None:
    """Verify an accepted ``ids_above_2p53``: ids 2^53 and 2^53 + 1 are valid int64 ids, so
    the table must be the pristine one's with the two vehicles' source ids replaced exactly
    (distinct, not merged through float64)."""
    import numpy as np
    import pandas as pd

    import sumo_pf
    from sumo_pf.scenario.folder import Scenario

    pristine = t.make(work / "ref")
    ref = sumo_pf.read(pristine, **t.options).df.reset_index(drop=True)
    got = Scenario.load(work / "out" / "s").tracks.df.reset_index(drop=True)
    c = t.cols["id"]
    old = list(dict.fromkeys(int(r[c]) for r in _split(pristine)[t.head:]))[:2]  # as _big_ids
    want = ref.copy()
    for o, n in zip(old, (base, base + 1)):
        want.loc[ref["source_id"] == o, "source_id"] = np.int64(n)
    kept = {n for o, n in zip(old, (base, base + 1)) if (ref["source_id"] == o).any()}
    if not kept or not kept <= set(got["source_id"].tolist()):
        return f"source ids {sorted(kept)} (exact) are not all in the table"

    def by_source(df: pd.DataFrame) -> pd.DataFrame:
        # vehicle_id is the reader's numbering (it may follow the ids' order): compare
        # vehicles and leaders by their source ids instead
        src = dict(zip(df["vehicle_id"], df["source_id"]))
        out = df.assign(leader_id=df["leader_id"].map(lambda x: src.get(x, -1)).astype(np.int64))
        return out.drop(columns="vehicle_id").sort_values(["frame", "source_id"]).reset_index(drop=True)

    got, want = by_source(got), by_source(want)
    try:
        pd.testing.assert_frame_equal(got, want, check_exact=False, rtol=1e-9)
    except AssertionError as exc:
        return "table differs from the pristine file's with the two ids replaced: " + \
            " ".join(str(exc).split())[:200]
    return None


def _plan(t: Table, work: Path, damage: Callable[[Path], None], expect: str,
          verify: Callable[[Path], str | None] | None = None) -> Plan:
    src = t.make(work / "in")
    damage(src)
    extra = [p for p in src.parent.iterdir() if p != src]  # highD metas
    if verify is None and expect == ACCEPT:
        verify = lambda w: same_table(w, t)  # noqa: E731
    return Plan(["convert", str(src), "--out", str(work / "out" / "s"), *t.argv],
                inputs=[src, *extra], outputs=[work / "out" / "s"], names=(src.name,),
                verify=verify)


def _semantic(t: Table, mutation: Mutation) -> Callable[[Path], None]:
    def damage(path: Path) -> None:
        rows = _split(path)
        path.write_text(_join(mutation(rows, t, t.head)), encoding="utf-8")
    return damage


def _random_semantic(t: Table, col: str, value: float) -> Callable[[Path], None]:
    return _semantic(t, _set(col, value))


def table_cases(cls: str, seed: int, n_random: int) -> tuple[list[Case], list[Case]]:
    """(syntax + benign cases, semantic cases) of one format; ``n_random`` more semantic
    cases put a hypothesis-drawn implausible value into a random quantity's middle row."""
    t = TABLES[cls]
    syntax = [Case(f"{cls}:syntax", name, REFUSE, lambda w, f=f: _plan(t, w, lambda p: f(p, t), REFUSE))
              for name, f in SYNTAX.items() if _has(t, name)]
    syntax += [Case(f"{cls}:syntax", name, ACCEPT, lambda w, f=f: _plan(t, w, lambda p: f(p, t), ACCEPT))
               for name, f in BENIGN.items()]
    semantic = [Case(f"{cls}:semantic", name, REFUSE, lambda w, m=m: _plan(t, w, _semantic(t, m), REFUSE))
                for name, (need, m) in SEMANTIC.items() if need in t.cols and name not in VALID]
    semantic += [Case(f"{cls}:semantic", name, ACCEPT,
                      lambda w, m=SEMANTIC[name][1], v=v: _plan(t, w, _semantic(t, m), ACCEPT,
                                                                lambda x: v(x, t)))
                 for name, v in VALID.items() if SEMANTIC[name][0] in t.cols and cls != "highd"]
    # highD: the mutation changes the ids in NN_tracks.csv only, so they no longer match
    # NN_tracksMeta.csv and a refusal IS right there
    semantic += [Case(f"{cls}:semantic", name, REFUSE, lambda w, m=SEMANTIC[name][1]: _plan(t, w, _semantic(t, m), REFUSE))
                 for name in VALID if SEMANTIC[name][0] in t.cols and cls == "highd"]
    quantities = [q for q in ("pos", "lat", "speed", "accel", "length", "width") if q in t.cols]
    rng = random.Random(seed)
    pools = {q: implausible(q, n_random, seed) for q in quantities} if n_random else {}
    for k in range(n_random):
        q = rng.choice(quantities)
        v = pools[q][k % len(pools[q])]
        semantic.append(Case(f"{cls}:semantic", f"random_{q}={fmt(v)}", REFUSE,
                             lambda w, q=q, v=v: _plan(t, w, _random_semantic(t, q, v), REFUSE)))
    return syntax, semantic


def _has(t: Table, name: str) -> bool:
    need = {"bad_number_pos": "pos", "text_in_speed": "speed", "empty_time_cell": "time",
            "missing_speed_column": "speed"}.get(name)
    return need is None or need in t.cols
