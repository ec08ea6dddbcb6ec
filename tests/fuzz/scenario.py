"""Scenario-folder cases: the bundled scenarios/i80-sample, copied and damaged, then
replayed (or run). A folder is data from disk like any other input: a flipped byte, a NaN
position, a manifest path outside the folder must be refused, never replayed.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Callable

from tests.fuzz.case import ACCEPT, REFUSE, Case, Plan

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "scenarios" / "i80-sample"
CLS = "scenario"


def scenario_copy(work: Path, parent: str = "") -> Path:
    dst = work / "in" / parent / "S"
    shutil.copytree(SAMPLE, dst)
    return dst


def _parquet(edit: Callable) -> Callable[[Path], None]:
    def damage(s: Path) -> None:
        import pandas as pd

        df = pd.read_parquet(s / "tracks.parquet")
        edit(df)
        df.to_parquet(s / "tracks.parquet", index=False)
    return damage


def _manifest(edit: Callable[[dict], None]) -> Callable[[Path], None]:
    def damage(s: Path) -> None:
        m = json.loads((s / "scenario.json").read_text())
        edit(m)
        (s / "scenario.json").write_text(json.dumps(m, indent=1))
    return damage


def _flip(s: Path) -> None:
    p = s / "tracks.parquet"
    data = bytearray(p.read_bytes())
    i = len(data) // 3
    data[i] ^= 0x10
    p.write_bytes(bytes(data))


def _outside(s: Path) -> None:
    shutil.copyfile(s / "tracks.parquet", s.parent / "outside.parquet")
    _manifest(lambda m: m["files"].update(tracks="../outside.parquet"))(s)


def _absolute(s: Path) -> None:
    shutil.copyfile(s / "tracks.parquet", s.parent / "abs.parquet")
    _manifest(lambda m: m["files"].update(tracks=str((s.parent / "abs.parquet").resolve())))(s)


def _mid(df, col: str, value) -> None:
    df.loc[len(df) // 2, col] = value


def _truncate(name: str) -> Callable[[Path], None]:
    def damage(s: Path) -> None:
        p = next(s.glob(name))
        p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    return damage


DAMAGE: dict[str, Callable[[Path], None]] = {
    "flipped_byte_parquet": _flip,
    "s_nan": _parquet(lambda df: _mid(df, "s", float("nan"))),
    "s_1e12": _parquet(lambda df: _mid(df, "s", 1e12)),
    "d_1e9": _parquet(lambda df: _mid(df, "d", 1e9)),
    "lane_99": _parquet(lambda df: _mid(df, "lane", 99)),
    "v_1e12": _parquet(lambda df: _mid(df, "v", 1e12)),
    "width_negative": _parquet(lambda df: df.__setitem__("width", -1.0)),
    "dangling_leader": _parquet(lambda df: _mid(df, "leader_id", 987654)),
    "time_not_frame_dt": _parquet(lambda df: _mid(df, "time", float(df["time"].iloc[len(df) // 2]) + 0.05)),
    "duplicate_rows": _parquet(lambda df: df.__setitem__("frame", df["frame"].iloc[0])),
    "truncated_parquet": _truncate("tracks.parquet"),
    "manifest_path_outside": _outside,
    "manifest_path_absolute": _absolute,
    "manifest_missing_rows": _manifest(lambda m: m.pop("rows")),
    "manifest_missing_files": _manifest(lambda m: m.pop("files")),
    "manifest_dt_zero": _manifest(lambda m: m.update(dt=0, meta={**m["meta"], "dt": 0})),
    "manifest_dt_text": _manifest(lambda m: m.update(dt="fast")),
    "manifest_dt_disagrees": _manifest(lambda m: m.update(dt=0.5, meta={**m["meta"], "dt": 0.5})),
    "manifest_road_removed": _manifest(lambda m: m.pop("road")),
    "manifest_network_1e12": _manifest(lambda m: m["network"].update(x_end=1e12)),
    "manifest_format_99": _manifest(lambda m: m.update(format_version=99)),
    "manifest_not_json": lambda s: (s / "scenario.json").write_text("{ not json"),
    "manifest_missing": lambda s: (s / "scenario.json").unlink(),
    "net_xml_truncated": _truncate("*.net.xml"),
    "net_xml_garbage": lambda s: next(s.glob("*.net.xml")).write_text("<net><edge id="),
    "parquet_missing": lambda s: (s / "tracks.parquet").unlink(),
}
#: damage whose run (not only replay) is also tried: SUMO sees the folder's network and data
ALSO_RUN = ("d_1e9", "net_xml_truncated", "s_nan", "flipped_byte_parquet")


def _replayed(work: Path) -> str | None:
    """The pristine folder must replay exactly (the replay prints its maximum error)."""
    import sys

    sys.stdout.flush()
    text = (work.parent / "log" / "stdout.0").read_text()
    return None if "max position error 0 m" in text else f"replay not exact: {text.strip()[:160]}"


def _plan(work: Path, damage: Callable[[Path], None] | None, command: str, parent: str = "") -> Plan:
    s = scenario_copy(work, parent)
    if damage is not None:
        damage(s)
    names = (str(s.name), "scenario.json", "tracks.parquet", ".net.xml")
    if command == "replay":
        argv = ["replay", "--scenario", str(s)]
        outs: list[Path] = []
    else:
        out = work / "out" / "r"
        argv = ["run", "--scenario", str(s), "--model", "const-speed", "--targets", "3",
                "--history", "1", "--horizon", "2", "--out", str(out)]
        outs = [out]
    return Plan(argv, inputs=[work / "in"], outputs=outs, names=names,
                verify=_replayed if damage is None and command == "replay" else None, timeout=90)


def cases() -> list[Case]:
    out = [Case(CLS, "pristine_replay", ACCEPT, lambda w: _plan(w, None, "replay")),
           Case(CLS, "under_seed=1_replay", ACCEPT, lambda w: _plan(w, None, "replay", "seed=1"))]
    out += [Case(CLS, f"{n}_replay", REFUSE, lambda w, d=d: _plan(w, d, "replay")) for n, d in DAMAGE.items()]
    out += [Case(CLS, f"{n}_run", REFUSE, lambda w, n=n: _plan(w, DAMAGE[n], "run")) for n in ALSO_RUN]
    return out
