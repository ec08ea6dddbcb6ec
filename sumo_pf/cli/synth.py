"""``sumo-pf synth``: a recording with known drivers (SUMO, every vehicle its own
stochastic IDM, lane changes, measurement noise) in NGSIM's or highD's file layout, and
truth.csv with every recorded vehicle's true parameters (see docs/synth.md)."""
from __future__ import annotations

import argparse
from pathlib import Path

from sumo_pf.cli.args import nonnegative_float, positive_float, positive_int, seed


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, required=True,
                   help="NGSIM: the trajectories file to write (e.g. rec.txt); highD: a folder "
                        "that gets 01_tracks.csv, 01_tracksMeta.csv, 01_recordingMeta.csv")
    p.add_argument("--format", choices=("ngsim", "highd"), default="ngsim",
                   help="file layout (default %(default)s; NGSIM at 10 Hz, highD at 25 Hz)")
    p.add_argument("--truth", type=Path, required=True, help="truth CSV: one row per recorded vehicle")
    p.add_argument("--lanes", type=positive_int, default=5, help="lanes (default %(default)s)")
    p.add_argument("--length", type=positive_float, default=640.0,
                   help="recorded road length in m (default %(default)s)")
    p.add_argument("--duration", type=positive_float, default=900.0,
                   help="recorded time in s, after a warm-up (default %(default)s)")
    p.add_argument("--flow", type=positive_float, default=1800.0,
                   help="offered flow per lane in veh/h (default %(default)s)")
    p.add_argument("--meas-std", type=nonnegative_float, default=0.3,
                   help="measurement noise on the longitudinal position, m (default %(default)s)")
    p.add_argument("--lead-out", type=nonnegative_float, default=0.0,
                   help="m of road (and traffic) beyond the recorded section; drivers near its "
                        "end then follow vehicles that are not in the file, as behind a real "
                        "camera's view (default %(default)s: the road ends with the recording)")
    p.add_argument("--seed", type=seed, default=0, help="seed: same seed, same bytes (default %(default)s)")
    p.add_argument("--quirks", action="store_true",
                   help="NGSIM: reused vehicle ids, Frame_ID not a clock, Preceding ids absent "
                        "from their frame (default: a clean file)")
    p.add_argument("--force", action="store_true", help="replace existing outputs (default: refuse)")


def main(args: argparse.Namespace) -> int:
    from sumo_pf.atomic import Outputs
    from sumo_pf.errors import InputError
    from sumo_pf.paths import check_new, check_outputs

    if args.quirks and args.format != "ngsim":
        raise InputError("--quirks applies to --format ngsim only")
    if args.lanes > 9:
        raise InputError("--lanes: at most 9 (NGSIM's lane labels)")
    check_outputs({"--out": args.out, "--truth": args.truth}, {})
    check_new(args.out, "--out", args.force)
    check_new(args.truth, "--truth", args.force)
    from sumo_pf.data.writers.highd import write_highd
    from sumo_pf.data.writers.ngsim import write_ngsim
    from sumo_pf.sumo.synth import SynthSpec, simulate, truth_header

    spec = SynthSpec(lanes=args.lanes, length=args.length, duration=args.duration, flow=args.flow,
                     dt=0.1 if args.format == "ngsim" else 0.04, seed=args.seed, meas_std=args.meas_std,
                     lead_out=args.lead_out)
    tracks, truth = simulate(spec)
    if tracks.df.empty:
        raise InputError("no vehicle reached the recorded road; raise --duration or --flow")
    with Outputs(args.force) as out:
        if args.format == "ngsim":
            ids = write_ngsim(tracks, out.file(args.out), quirks=args.quirks, seed=args.seed)
        else:
            write_highd(tracks, out.dir(args.out))
            ids = truth[["vehicle_id"]].assign(file_id=truth["vehicle_id"], read_id=truth["vehicle_id"])
        truth = truth.merge(ids, on="vehicle_id", how="left")
        with open(out.file(args.truth), "w", encoding="utf-8") as f:
            f.write(truth_header(spec, args.format, args.quirks))
            truth.to_csv(f, index=False, float_format="%.6f", lineterminator="\n")
    print(f"synth: {truth.shape[0]} vehicles, {len(tracks.df)} rows, {spec.lanes} lanes x "
          f"{spec.length:g} m, {spec.duration:g} s -> {args.out} ({args.format}), truth {args.truth}")
    return 0
