"""Build networks/: the SUMO network of each study-area road in the data. From the project root:

    python tools/make_networks.py [--data ../shared/data] [--out networks]

Each road is read exactly as ``sumo-pf convert`` reads a recording
(:func:`sumo_pf.scenario.folder.read_recording`) and written by the same
:func:`sumo_pf.sumo.network.write_network`, so a network here is byte for byte the one
convert builds for that source file. networks.json keeps every road, so the files can be
rebuilt without the data (tests/test_network.py does, and compares them with these).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from sumo_pf.data.tracks import Road, lane_road
from sumo_pf.scenario.folder import read_recording
from sumo_pf.sumo.network import border_mismatch, write_network

ROOT = Path(__file__).resolve().parents[1]

#: name -> where its road comes from (a file under the data folder, None = generic) and what it is
NETWORKS: dict[str, dict[str, Any]] = {
    "us-101": {"source": "commonroad/us101/USA_US101-22_1_T-1.xml",
               "about": "NGSIM US-101 (Hollywood Freeway, Los Angeles, southbound), the longest "
                        "CommonRoad scene's lanelets (OpenStreetMap geometry, ODbL)"},
    "i-80": {"source": "ngsim/i80-0400-0415_first60s_downsampled_18col.txt",
             "about": "NGSIM I-80 (Emeryville, eastbound), lane borders estimated from Local_X of "
                      "the 18-column file; lane 0 is the Powell St on-ramp"},
    "i-80-camera6": {"source": "ngsim/i80-0400-0415_camera6_coifman-li_part1.csv",
                     "about": "NGSIM I-80 camera 6 as re-extracted by Coifman & Li (2017): no "
                              "lateral positions, so 12 ft lanes; lane 0 is the auxiliary lane "
                              "they label 9 (the bench's I-80 recording)"},
    "highd-3lane": {"source": None,
                    "about": "a generic highD carriageway, 3 lanes of 3.75 m over 420 m (the "
                             "drone's view); both driving directions use it"},
}

README_HEAD = """\
# networks/: SUMO networks of the study areas in the data

Built by `python tools/make_networks.py` (needs ../shared/data) from the same code
`sumo-pf convert` uses: each road is read as convert reads the source file and written by
`sumo_pf.sumo.network.write_network`, so a file here is byte for byte the network convert
builds for that source. `networks.json` keeps each road (lane borders, extent), and
`tests/test_network.py` rebuilds every file from it and compares: they cannot drift.

Each is ONE straight edge `road` along +x whose line is y = 0; lanes spread to negative y,
lane 0 rightmost, so SUMO x == Tracks s (front bumper) and SUMO y == Tracks d. Lane
position = x - `x_start`. The edge runs 450 m (100 m + 5 s at the 70 m/s lane speed)
beyond the recorded area on both sides. Lane speed is 70 m/s on purpose: a driver's
desired speed belongs in its vType. Partial (ramp / auxiliary) lanes are full length in
SUMO: off-road checks must use their true `s_start..s_end` (in networks.json).
"""

README_TAIL = """\
Not here: Lankershim (no Lankershim recording in ../shared/data) and Peachtree (the only
Peachtree data is 5,000 random rows of the export, not trajectories: its road spans 27 m).
Add a source to `NETWORKS` in tools/make_networks.py when real trajectories are available.

## Use

- Look at one: `sumo-gui -n networks/i-80.net.xml`.
- Run SUMO on one: any routes whose positions are Tracks `s - x_start`, e.g.
  `sumo -n networks/us-101.net.xml -r my.rou.xml`.
- Build a study on one: `sumo-pf convert RECORDING --network networks/i-80.net.xml`
  copies the network into the scenario instead of building one from the recording's
  road, after checking that it fits: the same lanes, each border within 0.5 m of the
  recording's, and at least convert's lead-in / lead-out around the recorded area (else
  it says which lane or extent does not fit). Several cuts of one recording (e.g. `--time-range`
  windows of the I-80 file) then share one network. Without `--network` convert builds the
  network from the recording itself, as always.

These files are not package data: an installed sumo-pf needs none of them (convert builds
its own network, and `--network` takes any file).
"""


def highd_road() -> Road:
    """highD-like: 3 lanes of 3.75 m, 420 m of road (the drone's view)."""
    w = 3.75
    return lane_road([(i, -(3 - i) * w, -(2 - i) * w) for i in range(3)], 0.0, 420.0,
                     name="highd-3lane")


def read_roads(data: Path) -> dict[str, Road]:
    """Every known network's road, from the data as convert reads it."""
    return {name: read_recording([data / spec["source"]]).road if spec["source"] else highd_road()
            for name, spec in NETWORKS.items()}


def _lane_row(road: Road) -> str:
    widths = ", ".join(f"{l.width:.2f}" for l in sorted(road.lanes, key=lambda l: l.index))
    partial = "; ".join(f"lane {l.index} {l.kind} s {l.s_start:g}..{l.s_end:g}"
                        for l in road.lanes if l.kind != "main")
    return f"{road.n_lanes} ({widths} m){'; ' + partial if partial else ''}"


def readme(index: dict[str, Any]) -> str:
    rows = ["| file | what it is | lanes (widths, lane 0 first) | s of the data | SUMO x |",
            "| --- | --- | --- | --- | --- |"]
    for name, entry in index.items():
        road, net = Road.from_dict(entry["road"]), entry["network"]
        rows.append(f"| `{name}.net.xml` | {entry['about']} | {_lane_row(road)} | "
                    f"{road.s_min:.0f}..{road.s_max:.0f} m | {net['x_start']:g}..{net['x_end']:g} |")
    return README_HEAD + "\n" + "\n".join(rows) + "\n\n" + README_TAIL


def build(roads: dict[str, Road], out: Path) -> dict[str, Any]:
    """Write every ``<name>.net.xml``, networks.json and README.md into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    index = {}
    for name, road in roads.items():
        info = write_network(road, out / f"{name}.net.xml")
        index[name] = {"source": NETWORKS[name]["source"] or "generic",
                       "about": NETWORKS[name]["about"],
                       "border_mismatch_m": round(border_mismatch(road), 4),
                       "network": info.to_dict(), "road": road.to_dict()}
    (out / "networks.json").write_text(json.dumps(index, indent=1) + "\n", encoding="utf-8")
    (out / "README.md").write_text(readme(index), encoding="utf-8")
    return index


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    ap.add_argument("--out", type=Path, default=ROOT / "networks")
    args = ap.parse_args()
    for name, entry in build(read_roads(args.data), args.out).items():
        road = entry["road"]
        print(f"{name}: {len(road['lanes'])} lanes, s {road['s_min']:.1f}..{road['s_max']:.1f} m "
              f"-> {args.out / (name + '.net.xml')}")


if __name__ == "__main__":
    main()
