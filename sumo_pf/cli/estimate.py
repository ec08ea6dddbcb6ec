"""``sumo-pf estimate``: per-driver IDM parameters from a converted scenario.

Reads the scenario with :meth:`sumo_pf.scenario.folder.Scenario.load`, filters the drivers of
``--window`` (seconds relative to the scenario start, ``A:B``) and writes the drivers table
(and optionally the final particles and the convergence history) atomically.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sumo_pf.errors import InputError
from sumo_pf.estimation.config import ESTIMABLE, MODES, FilterConfig, chosen_params_config, default_config

if TYPE_CHECKING:
    from sumo_pf.data.tracks import Tracks
    from sumo_pf.estimation.pf.estimate import DriverEstimates

DEFAULTS = default_config()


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
        return list(ESTIMABLE)
    names = [x.strip() for x in text.split(",") if x.strip()]
    bad = [n for n in names if n not in ESTIMABLE]
    if bad:
        raise InputError(f"--params: unknown parameter(s) {', '.join(bad)}; known: {', '.join(ESTIMABLE)}")
    return names


def parse_final_moves(text: str | None) -> int | None:
    """``--final-moves K``: a non-negative integer (0 = filter only, the fastest); None
    keeps the configuration's default."""
    if text is None:
        return None
    try:
        k = int(str(text).strip())
    except ValueError:
        raise InputError(f"--final-moves must be a non-negative integer, got {text!r}") from None
    if k < 0:
        raise InputError(f"--final-moves must be a non-negative integer, got {text!r}")
    return k


def parse_meas_std(text: str | None) -> float | None:
    """``--meas-std``: a positive number, or ``auto`` (None: the configuration's default)."""
    if text is None or text == "auto":
        return None
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"--meas-std must be a number or 'auto', got {text!r}") from None
    if not value > 0:
        raise InputError("--meas-std must be positive")
    return value


def filter_config(args: argparse.Namespace) -> FilterConfig:
    """``default_config(--mode)`` with the user's flags applied.

    Naming ``--params`` estimates exactly those with flat priors and the others at the
    filter model's own fixed values (IDM's default preset), as it always has; without it
    the recommended configuration applies (see :mod:`sumo_pf.estimation.config`).
    """
    changes: dict[str, Any] = {"n_particles": args.particles}
    if args.meas_std is not None and args.mode != "default":
        raise InputError("--meas-std applies to --mode default only")
    meas_std = parse_meas_std(args.meas_std)
    if meas_std is not None:
        changes["meas_std"] = meas_std
    params = parse_params(args.params)
    final_moves = parse_final_moves(args.final_moves)
    if args.mode != "default":
        if args.v_des_prior is not None or args.params is not None:
            raise InputError("--params and --v-des-prior apply to --mode default only")
        if final_moves is not None:
            raise InputError("--final-moves applies to --mode default only")
        return default_config(args.mode, **changes)
    if args.v_des_prior is not None:
        flat = args.v_des_prior.strip().lower() == "none"
        changes["v_des_prior"] = None if flat else parse_window(args.v_des_prior, allow_negative=True)
    changes["move"] = args.move
    if final_moves is not None:
        changes["final_moves"] = final_moves
    if params is not None:
        return chosen_params_config(params, **changes)
    return default_config(**changes)


def drivers_with_context(est: DriverEstimates, tracks: Tracks) -> None:
    """Add what a SUMO vType needs beside the estimates: the value each NOT estimated
    parameter was held at (``P_fixed``) and the vehicle's recorded length and width."""
    d = est.drivers
    for p, v in est.fixed.items():
        if p in ESTIMABLE and f"{p}_fixed" not in d:
            d[f"{p}_fixed"] = float(v)
    size = tracks.df.groupby("vehicle_id")[["length", "width"]].median()
    d["length"] = d["vehicle_id"].map(size["length"])
    d["width"] = d["vehicle_id"].map(size["width"])


def add_arguments(p: argparse.ArgumentParser) -> None:
    lo, hi = DEFAULTS.v_des_prior or (None, None)
    p.add_argument("--scenario", required=True, type=Path, help="scenario directory (sumo-pf convert)")
    p.add_argument("--window", default=None, help="START:END in seconds from the scenario start (default: all)")
    p.add_argument("--vehicles", default=None, help="comma-separated vehicle ids (default: all in the window)")
    p.add_argument("--mode", choices=MODES, default=DEFAULTS.mode,
                   help="default: measurement-noise-aware filter; paper: the seed paper's filter "
                        "(default: %(default)s)")
    p.add_argument("--params", default=None,
                   help=f"default mode: parameters to estimate, from {','.join(ESTIMABLE)}, or "
                        "'all', with flat priors and the others at the IDM's default values; "
                        f"default: {','.join(DEFAULTS.params or ESTIMABLE)} with "
                        + ", ".join(f"{k} {v:g}" for k, v in DEFAULTS.fixed_values.items()
                                    if k not in (DEFAULTS.params or ()))
                        + " (textbook values) and a v_des prior relative to the driver's speed "
                        "(see sumo_pf/estimation/config.py)")
    p.add_argument("--v-des-prior", default=None, metavar="LO:HI",
                   help="default mode: v_des prior uniform on [v_obs+LO, v_obs+HI] m/s "
                        f"(default {lo:g}:{hi:g} with the default --params; 'none' for flat "
                        "5-45 m/s)")
    p.add_argument("--move", choices=("model", "mh"), default=DEFAULTS.move,
                   help="default mode rejuvenation: model = Liu-West shrinkage (fast, online), "
                        f"mh = {DEFAULTS.n_moves} Metropolis moves after each resampling (~10x "
                        "slower, better calibrated intervals); default %(default)s")
    p.add_argument("--final-moves", default=None, metavar="K",
                   help="default mode: Metropolis moves over the whole window after the last "
                        "step; they calibrate the 90%% intervals (0 = filter only, fastest; "
                        f"default {DEFAULTS.final_moves})")
    p.add_argument("--particles", type=int, default=DEFAULTS.n_particles,
                   help="particles per driver (default %(default)s)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the filter's random numbers: same seed, same bytes (default %(default)s)")
    p.add_argument("--meas-std", default=None,
                   help="default mode: position noise std in m, or 'auto' (per driver from the "
                        f"data; default {DEFAULTS.meas_std})")
    p.add_argument("--out", required=True, type=Path, help="drivers table (CSV)")
    p.add_argument("--particles-out", type=Path, default=None,
                   help="final particles (parquet; default: not written)")
    p.add_argument("--history-out", type=Path, default=None,
                   help="convergence history (CSV; default: not written)")


def main(args: argparse.Namespace) -> int:
    from sumo_pf.atomic import atomic_file
    from sumo_pf.estimation.pf.estimate import FLOAT_FORMAT, estimate
    from sumo_pf.scenario.folder import Scenario  # the scenario module owns the on-disk layout

    window = parse_window(args.window) if args.window else None
    config = filter_config(args)
    scenario = Scenario.load(args.scenario)
    est = estimate(scenario.tracks, window=window, vehicles=parse_ids(args.vehicles),
                   config=config, seed=args.seed, keep_particles=args.particles_out is not None,
                   keep_history=args.history_out is not None)
    drivers_with_context(est, scenario.tracks)
    # write everything to temporaries first: either all outputs appear or none changes
    if args.particles_out is not None:
        with atomic_file(args.particles_out) as tmp:
            est.particles.to_parquet(tmp, index=False)
    if args.history_out is not None:
        with atomic_file(args.history_out) as tmp:
            est.history.to_csv(tmp, index=False, float_format=FLOAT_FORMAT, lineterminator="\n")
    est.write_csv(args.out)
    n_ok = int(est.drivers["estimable"].sum())
    print(f"estimated {len(est.drivers)} driver(s) ({n_ok} estimable) -> {args.out}")
    return 0
