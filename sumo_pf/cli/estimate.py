"""``sumo-pf estimate``: per-driver IDM parameters from a converted scenario.

Reads the scenario with :meth:`sumo_pf.scenario.Scenario.load`, filters the drivers of
``--window`` (seconds relative to the scenario start, ``A:B``) and writes the drivers table
(and optionally the final particles and the convergence history) atomically.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from sumo_pf.atomic import atomic_file
from sumo_pf.errors import InputError
from sumo_pf.estimation.pf import estimate as pf_estimate
from sumo_pf.estimation.pf.model import ALL_PARAMS


def parse_window(text: str, allow_negative: bool = False) -> tuple[float, float]:
    """``A:B`` -> (A, B); an InputError names the argument otherwise."""
    flag = "--v-des-prior" if allow_negative else "--window"
    try:
        a, b = (float(x) for x in text.split(":"))
    except ValueError:
        raise InputError(f"{flag} must be A:B (e.g. {'-2:8' if allow_negative else '0:3'}), "
                         f"got {text!r}") from None
    if not b > a:
        raise InputError(f"{flag} {text!r}: the end must be after the start")
    return a, b


def parse_ids(text: str | None) -> list[int] | None:
    if not text:
        return None
    try:
        return [int(x) for x in text.replace(" ", "").split(",") if x]
    except ValueError:
        raise InputError(f"--vehicles must be comma-separated integer ids, got {text!r}") from None


def parse_params(text: str | None) -> list[str] | None:
    if not text:
        return None
    if text.strip() == "all":
        return list(ALL_PARAMS)
    names = [x.strip() for x in text.split(",") if x.strip()]
    bad = [n for n in names if n not in ALL_PARAMS]
    if bad:
        raise InputError(f"--params: unknown parameter(s) {', '.join(bad)}; known: {', '.join(ALL_PARAMS)}")
    return names


def parse_final_moves(text: str | None) -> int | None:
    """``--final-moves K``: a non-negative integer (0 = filter only, the fastest); None
    keeps the filter's default (:data:`sumo_pf.pf.estimate.DEFAULT_FINAL_MOVES`)."""
    if text is None:
        return None
    try:
        k = int(str(text).strip())
    except ValueError:
        raise InputError(f"--final-moves must be a non-negative integer, got {text!r}") from None
    if k < 0:
        raise InputError(f"--final-moves must be a non-negative integer, got {text!r}")
    return k


def drivers_with_context(est: "pf_estimate.DriverEstimates", tracks) -> None:
    """Add what a SUMO vType needs beside the estimates: the value each NOT estimated
    parameter was held at (``P_fixed``) and the vehicle's recorded length and width."""
    d = est.drivers
    for p, v in est.fixed.items():
        if p in ALL_PARAMS and f"{p}_fixed" not in d:
            d[f"{p}_fixed"] = float(v)
    size = tracks.df.groupby("vehicle_id")[["length", "width"]].median()
    d["length"] = d["vehicle_id"].map(size["length"])
    d["width"] = d["vehicle_id"].map(size["width"])


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", required=True, type=Path, help="scenario directory (sumo-pf convert)")
    p.add_argument("--window", default=None, help="START:END in seconds from the scenario start (default: all)")
    p.add_argument("--vehicles", default=None, help="comma-separated vehicle ids (default: all in the window)")
    p.add_argument("--mode", choices=pf_estimate.MODES, default="default",
                   help="default: measurement-noise-aware filter; paper: the seed paper's filter")
    p.add_argument("--params", default=None,
                   help=f"default mode: parameters to estimate, from {','.join(ALL_PARAMS)}, or "
                        "'all' (flat priors on every one); default: v_des,tau,d_min,sigma with "
                        "a_max and b_pref at textbook values and a v_des prior relative to the "
                        "driver's speed (see sumo_pf/pf/defaults.py)")
    p.add_argument("--v-des-prior", default=None, metavar="LO:HI",
                   help="default mode: v_des prior uniform on [v_obs+LO, v_obs+HI] m/s "
                        "(default -2:8 with the default --params; 'none' for flat 5-45 m/s)")
    p.add_argument("--move", choices=("model", "mh"), default="model",
                   help="default mode rejuvenation: model = Liu-West shrinkage (fast, online), "
                        "mh = Metropolis resample-move (~10x slower, better calibrated intervals)")
    p.add_argument("--final-moves", default=None, metavar="K",
                   help="default mode: Metropolis moves over the whole window after the last "
                        "step; they calibrate the 90%% intervals (0 = filter only, fastest; "
                        f"default {pf_estimate.DEFAULT_FINAL_MOVES})")
    p.add_argument("--particles", type=int, default=500, help="particles per driver (default 500)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--meas-std", default=None,
                   help="default mode: position noise std in m, or 'auto' (per driver from the data)")
    p.add_argument("--out", required=True, type=Path, help="drivers table (CSV)")
    p.add_argument("--particles-out", type=Path, default=None, help="final particles (parquet)")
    p.add_argument("--history-out", type=Path, default=None, help="convergence history (CSV)")


def run(args: argparse.Namespace) -> int:
    from sumo_pf.scenario.folder import Scenario  # the scenario module owns the on-disk layout

    window = parse_window(args.window) if args.window else None
    options = {}
    if args.meas_std is not None:
        if args.mode != "default":
            raise InputError("--meas-std applies to --mode default only")
        if args.meas_std != "auto":
            try:
                options["meas_std"] = float(args.meas_std)
            except ValueError:
                raise InputError(f"--meas-std must be a number or 'auto', got {args.meas_std!r}") from None
            if not options["meas_std"] > 0:
                raise InputError("--meas-std must be positive")
    params = parse_params(args.params)
    final_moves = parse_final_moves(args.final_moves)
    if args.mode == "default":
        from sumo_pf.estimation.pf import defaults

        if params is None:
            params = list(defaults.PARAMS)
            options = {**defaults.options(), **options}
        if args.v_des_prior is not None:
            if args.v_des_prior.strip().lower() == "none":
                options.pop("v_des_prior", None)
            else:
                options["v_des_prior"] = parse_window(args.v_des_prior, allow_negative=True)
        options["move"] = args.move
        if final_moves is not None:
            options["final_moves"] = final_moves
    elif args.v_des_prior is not None or args.params is not None:
        raise InputError("--params and --v-des-prior apply to --mode default only")
    elif final_moves is not None:
        raise InputError("--final-moves applies to --mode default only")
    scenario = Scenario.load(args.scenario)
    est = pf_estimate.estimate(scenario.tracks, window=window, vehicles=parse_ids(args.vehicles),
                               mode=args.mode, params=params,
                               n_particles=args.particles, seed=args.seed,
                               keep_particles=args.particles_out is not None,
                               keep_history=args.history_out is not None, **options)
    drivers_with_context(est, scenario.tracks)
    # write everything to temporaries first: either all outputs appear or none changes
    if args.particles_out is not None:
        with atomic_file(args.particles_out) as tmp:
            est.particles.to_parquet(tmp, index=False)
    if args.history_out is not None:
        with atomic_file(args.history_out) as tmp:
            est.history.to_csv(tmp, index=False, float_format=pf_estimate.FLOAT_FORMAT, lineterminator="\n")
    est.write_csv(args.out)
    n_ok = int(est.drivers["estimable"].sum())
    print(f"estimated {len(est.drivers)} driver(s) ({n_ok} estimable) -> {args.out}")
    return 0
