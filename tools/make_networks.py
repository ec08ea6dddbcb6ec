"""Regenerate networks/: the SUMO networks of the known study areas (one straight edge,
x = s, y = d; see sumo_pf/network.py). Run from the project root:

    python tools/make_networks.py [--data ../shared/data]

US-101 comes from a CommonRoad US-101 scene's lanelets, I-80 from the NGSIM 18-column
file's lane geometry, highD is a generic 3-lane carriageway (both highD directions use
the same network: s runs in the driving direction).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from sumo_pf.sumo.network import border_mismatch, write_network
from sumo_pf.data.readers import read
from sumo_pf.data.tracks import lane_road

ROOT = Path(__file__).resolve().parents[1]


def highd_road():
    """highD-like: 3 lanes of 3.75 m, 420 m of road (the drone's view)."""
    w = 3.75
    return lane_road([(i, -(3 - i) * w, -(2 - i) * w) for i in range(3)], 0.0, 420.0, name="highd-3lane")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    ap.add_argument("--out", type=Path, default=ROOT / "networks")
    args = ap.parse_args()
    sources = {
        "us-101": args.data / "commonroad" / "us101" / "USA_US101-22_1_T-1.xml",
        "i-80": args.data / "ngsim" / "i80-0400-0415_first60s_downsampled_18col.txt",
    }
    roads = {name: read(path).road for name, path in sources.items()}
    roads["highd-3lane"] = highd_road()
    args.out.mkdir(parents=True, exist_ok=True)
    index = {}
    for name, road in roads.items():
        info = write_network(road, args.out / f"{name}.net.xml")
        index[name] = {"source": sources[name].name if name in sources else "generic",
                       "lanes": road.n_lanes, "s_min": road.s_min, "s_max": road.s_max,
                       "border_mismatch_m": round(border_mismatch(road), 4),
                       "network": info.to_dict()}
        print(f"{name}: {road.n_lanes} lanes, s {road.s_min:.1f}..{road.s_max:.1f} m -> "
              f"{args.out / (name + '.net.xml')}")
    (args.out / "networks.json").write_text(json.dumps(index, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
