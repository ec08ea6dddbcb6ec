"""Cut the small real NGSIM fixtures in tests/fixtures/ngsim/ from ../shared/data/ngsim.

Lines are copied byte for byte from the source files (header kept), so a test can compute
expected values from the fixture's raw text exactly as from the source. Re-running this
script reproduces the fixtures identically. Usage::

    python tools/make_ngsim_fixtures.py [--data ../shared/data] [--out tests/fixtures/ngsim]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]

#: Coifman-Li cut: frames [FIRST, FIRST + N) of every vehicle that stays in lanes 1-6
CL_SOURCE = "i80-0400-0415_camera6_coifman-li_part1.csv"
CL_OUT = "i80_coifman-li_frames1000-1299.csv"
CL_FIRST, CL_FRAMES = 1000, 300
#: 18-column cut: rows with Global_Time in [t_min + T0, t_min + T1) ms of the source
RAW_SOURCE = "i80-0400-0415_first60s_downsampled_18col.txt"
RAW_OUT = "i80_18col_40-46s.txt"
RAW_T0_MS, RAW_T1_MS = 40_000, 46_000
#: DOT export cut: the header and the first DOT_ROWS data rows
DOT_SOURCE = "peachtree_dot-export_5000-random-rows.csv"
DOT_OUT = "peachtree_dot-export_first200rows.csv"
DOT_ROWS = 200


def _lines(path: Path) -> list[bytes]:
    """Physical lines with their own line endings (CRLF kept where the source has it)."""
    return path.read_bytes().splitlines(keepends=True)


def cut_coifman_li(src: Path) -> tuple[bytes, str]:
    lines = _lines(src)
    df = pd.read_csv(src)
    in_aux = set(df.loc[df["Lane_ID"] > 6, "Vehicle_ID"])
    keep = ((df["Frame_ID"] >= CL_FIRST) & (df["Frame_ID"] < CL_FIRST + CL_FRAMES)
            & ~df["Vehicle_ID"].isin(in_aux)).to_numpy()
    body = [lines[0]] + [lines[i + 1] for i in np.flatnonzero(keep)]
    kept = df[keep]
    desc = (f"source data rows whose Frame_ID is in [{CL_FIRST}, {CL_FIRST + CL_FRAMES - 1}] "
            f"({CL_FRAMES / 10:g} s), leaving out the {len(in_aux)} vehicles ever in lane 9: "
            f"{len(kept)} rows, {kept['Vehicle_ID'].nunique()} vehicles, lanes "
            f"{sorted(kept['Lane_ID'].unique().tolist())}")
    return b"".join(body), desc


def cut_raw(src: Path) -> tuple[bytes, str]:
    lines = _lines(src)
    df = pd.read_csv(src, header=None)
    g = df[3] - df[3].min()
    keep = ((g >= RAW_T0_MS) & (g < RAW_T1_MS)).to_numpy()
    body = [lines[i] for i in np.flatnonzero(keep)]
    kept = df[keep]
    desc = (f"source lines whose Global_Time is in [t0 + {RAW_T0_MS / 1000:g} s, t0 + "
            f"{RAW_T1_MS / 1000:g} s) with t0 = {int(df[3].min())} ms (the file's first "
            f"instant): {len(kept)} rows, {kept[0].nunique()} vehicles, lanes "
            f"{sorted(kept[13].unique().tolist())}")
    return b"".join(body), desc


def cut_dot(src: Path) -> tuple[bytes, str]:
    lines = _lines(src)
    body = lines[: DOT_ROWS + 1]
    df = pd.read_csv(src, nrows=DOT_ROWS)
    desc = (f"the header and data lines 2-{DOT_ROWS + 1} of the source: {DOT_ROWS} rows, "
            f"{df['Vehicle_ID'].nunique()} vehicles, Direction "
            f"{sorted(df['Direction'].unique().astype(int).tolist())}")
    return b"".join(body), desc


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    ap.add_argument("--out", type=Path, default=ROOT / "tests" / "fixtures" / "ngsim")
    args = ap.parse_args()
    src = args.data / "ngsim"
    args.out.mkdir(parents=True, exist_ok=True)
    limits = {CL_OUT: 300_000, RAW_OUT: 100_000, DOT_OUT: 100_000}
    for name, source, cut in ((CL_OUT, CL_SOURCE, cut_coifman_li), (RAW_OUT, RAW_SOURCE, cut_raw),
                              (DOT_OUT, DOT_SOURCE, cut_dot)):
        data, desc = cut(src / source)
        if len(data) >= limits[name]:
            raise SystemExit(f"{name}: {len(data)} bytes, over the {limits[name]} limit")
        tmp = args.out / f".{name}.tmp"
        tmp.write_bytes(data)
        tmp.replace(args.out / name)
        print(f"{name} ({len(data)} bytes) from {source}: {desc}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
