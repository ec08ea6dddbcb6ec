"""Where each CSV-like reader keeps what: the per-format map the mutations are written
against, and the pristine inputs (committed fixtures, generated highD, small cuts of
../shared/data).

Why a map and not per-format mutation code: one list of damages (a position of 1e12, a
negative width, time going back ...) applies to every format that has that quantity, so a
new reader gets the whole corpus by adding one entry here.
"""
from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "tests" / "fixtures" / "ngsim"
SHARED = Path(os.environ.get("SUMO_PF_SHARED_DATA", ROOT.parent / "shared" / "data"))
PAIRS_DIR = SHARED / "cf_pairs" / "i80_teryzh" / "train"


@dataclass(frozen=True)
class Table:
    """A delimited input: ``head`` lines before the data, the column (0-based) of each
    quantity (absent = the format has none), ``time_unit`` seconds per time unit."""
    cls: str
    make: Callable[[Path], Path]  # writes the pristine input into a folder, returns the file
    head: int
    cols: dict[str, int]
    time_unit: float = 1.0
    argv: tuple[str, ...] = ()  # reader options the pristine file needs
    options: dict = field(default_factory=dict)  # the same, for sumo_pf.read
    needs_shared: bool = False


def _copy(src: Path, name: str | None = None) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        folder.mkdir(parents=True, exist_ok=True)
        dst = folder / (name or src.name)
        shutil.copyfile(src, dst)
        return dst
    return make


def _head(src: Path, lines: int, name: str) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        folder.mkdir(parents=True, exist_ok=True)
        dst = folder / name
        with open(src, encoding="utf-8") as f:
            dst.write_text("".join(line for _, line in zip(range(lines), f)), encoding="utf-8")
        return dst
    return make


def _highd(folder: Path) -> Path:
    from tests.helpers import write_highd_recording

    # 7 vehicles: the middle row that the mutations damage belongs to vehicle 4, which
    # drives in direction 2, the direction convert keeps by default (with 6, it was a
    # direction-1 vehicle: its damaged row was dropped with its direction, unseen)
    return write_highd_recording(folder, n_vehicles=7, seed=0)


def _pair(folder: Path) -> Path:
    # the file name carries the follower and leader ids; keep it, cut to 150 rows
    src = sorted(PAIRS_DIR.glob("*.csv"))[0]
    return _head(src, 151, src.name)(folder)


NGSIM18 = {"id": 0, "frame": 1, "time": 3, "lat": 4, "pos": 5, "length": 8, "width": 9,
           "speed": 11, "accel": 12, "lane": 13, "leader": 14}
DOT = {"id": 0, "frame": 1, "time": 3, "lat": 4, "pos": 5, "length": 8, "width": 9,
       "speed": 11, "accel": 12, "lane": 13, "leader": 20}

TABLES: dict[str, Table] = {t.cls: t for t in [
    Table("ngsim-raw", _copy(FIXTURES / "i80_18col_40-46s.txt"), 0, NGSIM18, 0.001),
    Table("ngsim-dot", _copy(FIXTURES / "peachtree_dot-export_first200rows.csv"), 1, DOT, 0.001,
          ("--direction", "northbound"), {"direction": "northbound"}),
    Table("coifman-li", _copy(FIXTURES / "i80_coifman-li_frames1000-1299.csv"), 1,
          {"id": 0, "time": 1, "pos": 2, "speed": 3, "accel": 4, "lane": 5, "leader": 6}, 0.1),
    Table("highd", _highd, 1, {"time": 0, "id": 1, "pos": 2, "lat": 3, "length": 4, "width": 5,
                               "speed": 6, "accel": 8, "lane": 24, "leader": 16}, 0.04),
    Table("cf-pairs", _pair, 1, {"time": 0, "pos": 1, "speed": 2, "accel": 3, "length": 7},
          needs_shared=True),
    Table("openacc", _head(SHARED / "openacc" / "zalazone_no_ACC_handling_part40.csv", 306,
                           "zalazone_no_ACC_handling_part40.csv"),
          6, {"time": 0, "speed": 1, "pos": 2}, needs_shared=True),
]}
