"""``sumo-pf estimate``: per-driver IDM parameters from a converted scenario.

Reads the scenario with :meth:`sumo_pf.scenario.folder.Scenario.load`, filters the drivers of
``--window`` (seconds relative to the scenario start, ``A:B``) and writes the drivers table
(and optionally the final particles and the convergence history) atomically.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sumo_pf.cli.args import id_list, interval, nonnegative_int, positive_float, positive_int, seed
from sumo_pf.errors import InputError
from sumo_pf.estimation.config import (DEFAULT_WORKERS, ESTIMABLE, LIKELIHOODS, MODES, NOISES, FilterConfig,
                                       chosen_params_config, default_config)

if TYPE_CHECKING:
    from sumo_pf.data.tracks import Tracks
    from sumo_pf.estimation.pf.estimate import DriverEstimates

DEFAULTS = default_config()


def v_des_prior(text: str) -> tuple[float, float] | str:
    """``--v-des-prior LO:HI`` (m/s relative to the driver's speed) or ``none`` (flat)."""
    if text.strip().lower() == "none":
        return "none"
    return interval(text)


#: the largest position noise ``--meas-std`` takes (m): the recorded positions' error is
#: centimetres to a few metres; beyond this the filter ignores the data (any driver fits)
MEAS_STD_MAX = 100.0


def meas_std(text: str) -> float | str:
    """``--meas-std``: a positive finite number up to :data:`MEAS_STD_MAX` m, or ``auto``
    (per driver from the data)."""
    if text.strip() == "auto":
        return "auto"
    value = positive_float(text)
    if value > MEAS_STD_MAX:
        raise argparse.ArgumentTypeError(f"must be at most {MEAS_STD_MAX:g} m (a position "
                                         f"noise), got {text!r}")
    return value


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


def final_moves_arg(text: str) -> int | str:
    """``auto`` (the rule of ``config.AUTO_FINAL_MOVES``) or an integer >= 0."""
    return "auto" if text == "auto" else nonnegative_int(text)


def filter_config(args: argparse.Namespace) -> FilterConfig:
    """``default_config(--mode)`` with the user's flags applied.

    Naming ``--params`` estimates exactly those with flat priors and the others at the
    filter model's own fixed values (IDM's default preset), as it always has; without it
    the recommended configuration applies (see :mod:`sumo_pf.estimation.config`).
    """
    changes: dict[str, Any] = {"n_particles": args.particles}
    if args.meas_std is not None and args.mode != "default":
        raise InputError("--meas-std applies to --mode default only")
    if args.meas_std not in (None, "auto"):
        changes["meas_std"] = args.meas_std
    params = parse_params(args.params)
    final_moves = args.final_moves
    if args.mode != "default":
        if args.v_des_prior is not None or args.params is not None:
            raise InputError("--params and --v-des-prior apply to --mode default only")
        if final_moves is not None:
            raise InputError("--final-moves applies to --mode default only")
        if getattr(args, "noise", None) is not None:
            raise InputError("--noise applies to --mode default only")
        if getattr(args, "likelihood", None) is not None:
            raise InputError("--likelihood applies to --mode default only")
        return default_config(args.mode, **changes)
    if args.v_des_prior is not None:
        changes["v_des_prior"] = None if args.v_des_prior == "none" else args.v_des_prior
    changes["move"] = args.move
    if final_moves is not None:
        changes["final_moves"] = final_moves
    if getattr(args, "noise", None) is not None:
        changes["noise"] = args.noise
    if getattr(args, "likelihood", None) is not None:
        changes["likelihood"] = args.likelihood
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


def _window_text(tracks: Tracks, window: tuple[float, float] | None) -> str:
    """The frames the filter saw, in seconds from the scenario start and in recording time."""
    from sumo_pf.cli.replay import time_span
    from sumo_pf.estimation.pf.estimate import window_frames

    f_min, f_max = tracks.frames
    dt = float(tracks.dt)
    end = (f_max - f_min) * dt
    if window is not None and (window[0] < -dt / 2 or window[0] > end + dt / 2):
        raise InputError(f"--window {window[0]:g}:{window[1]:g} starts outside the scenario: it "
                         f"spans 0..{end:g} s from its start (recording time {f_min * dt:g}.."
                         f"{f_max * dt:g} s)")
    try:
        fa, fb = (f_min, f_max) if window is None else window_frames(tracks, window)
    except InputError as exc:
        raise InputError(f"--window: {exc.one_line()}") from None
    return time_span((fa - f_min) * dt, (fb - f_min) * dt, f_min * dt)


def add_arguments(p: argparse.ArgumentParser) -> None:
    lo, hi = DEFAULTS.v_des_prior or (None, None)
    p.add_argument("--scenario", required=True, type=Path,
                   help="scenario directory (sumo-pf convert), or a folder of them (every "
                        "subfolder with a scenario.json, each estimated on its own)")
    p.add_argument("--window", default=None, type=interval, metavar="START:END",
                   help="START:END, s from the scenario's start (the clock of every time option; "
                        "it must lie inside the scenario, and is printed with its recording "
                        "time; default: all)")
    p.add_argument("--vehicles", default=None, type=id_list, help="comma-separated vehicle ids (default: all in the window)")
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
    p.add_argument("--v-des-prior", default=None, metavar="LO:HI", type=v_des_prior,
                   help="default mode: v_des prior uniform on [v_obs+LO, v_obs+HI] m/s "
                        f"(default {lo:g}:{hi:g} with the default --params; 'none' for flat "
                        "5-45 m/s)")
    p.add_argument("--move", choices=("model", "mh"), default=DEFAULTS.move,
                   help="default mode rejuvenation: model = Liu-West shrinkage (fast, online), "
                        f"mh = {DEFAULTS.n_moves} Metropolis moves after each resampling (~10x "
                        "slower, better calibrated intervals); default %(default)s")
    p.add_argument("--final-moves", default=None, metavar="K", type=final_moves_arg,
                   help="default mode: Metropolis moves over the whole window after the last "
                        "step; they calibrate the 90%% intervals (0 = filter only, fastest; "
                        f"default {DEFAULTS.final_moves}: 3 for up to 4 estimated IDM "
                        "parameters, 10 for 5-6)")
    p.add_argument("--likelihood", choices=LIKELIHOODS, default=None,
                   help="default mode: clamped = the noisy acceleration is clipped at a_max and "
                        "the v_des cap (SUMO's clamps), plain = not (the paper's), auto = a "
                        "latent clamp indicator per driver, estimated (P(clamped) in clamp_mean; "
                        f"default {DEFAULTS.likelihood})")
    p.add_argument("--noise", choices=NOISES, default=None,
                   help="default mode acceleration noise: ar1 = driver memory (the deviation "
                        "from the IDM persists with a per-driver rho, estimated), iid = the "
                        f"paper's (default {DEFAULTS.noise}; with --params: iid)")
    p.add_argument("--particles", type=positive_int, default=DEFAULTS.n_particles,
                   help="particles per driver (default %(default)s)")
    p.add_argument("--seed", type=seed, default=0,
                   help="seed of the filter's random numbers: same seed, same bytes (default %(default)s)")
    p.add_argument("--meas-std", default=None, type=meas_std,
                   help="default mode: position noise std in m, or 'auto' (per driver from the "
                        f"data; default {DEFAULTS.meas_std})")
    p.add_argument("--workers", type=positive_int, default=DEFAULT_WORKERS,
                   help="processes the drivers are filtered in, in blocks of 64; the result is "
                        "the same for any number (default %(default)s)")
    p.add_argument("--dask", metavar="ADDRESS", default=None,
                   help="with --scenario a folder of scenario folders: filter each scenario as "
                        "one task on this Dask scheduler (e.g. tcp://host:8786; the same drivers "
                        "tables as the local run; default: this machine, --workers processes)")
    p.add_argument("--out", required=True, type=Path,
                   help="drivers table (CSV); with a folder of scenarios, a folder that gets "
                        "one NAME.csv per scenario folder NAME")
    p.add_argument("--particles-out", type=Path, default=None,
                   help="final particles (parquet; default: not written)")
    p.add_argument("--history-out", type=Path, default=None,
                   help="convergence history (CSV; default: not written)")
    p.add_argument("--force", action="store_true",
                   help="replace existing outputs (default: refuse)")


#: the columns the filter (``window_rows``) and :func:`drivers_with_context` read: the
#: others are dropped once the scenario is loaded and checked, so a whole recording's table
#: is not held, and copied by the window's row selection, in all 14 columns (same drivers)
ESTIMATE_COLUMNS = ("vehicle_id", "frame", "s", "v", "a", "leader_id", "length", "width")


def lean(tracks: "Tracks") -> "Tracks":
    """``tracks`` with only :data:`ESTIMATE_COLUMNS` (meta and road kept)."""
    from dataclasses import replace

    return replace(tracks, df=tracks.df[list(ESTIMATE_COLUMNS)])


def check_vehicles(tracks: "Tracks", vehicles: list[int] | None) -> None:
    """Refuse ``--vehicles`` ids the scenario does not hold, naming the option (the
    estimator's own error says "vehicle id", not which option it was; ``--window`` is
    checked by :func:`_window_text`)."""
    if vehicles is not None:
        known = set(tracks.df["vehicle_id"].unique().tolist())
        bad = [v for v in vehicles if v not in known]
        if bad:
            raise InputError(f"--vehicles: vehicle id(s) {bad[:5]} not in the scenario "
                             f"({len(known)} vehicles)")


def scenario_folders(path: Path) -> list[Path] | None:
    """The scenario folders inside ``path`` (sorted by name) when ``path`` is a folder of
    them rather than a scenario itself; None for anything else (``Scenario.load`` then
    says what is wrong with it)."""
    if not path.is_dir() or (path / "scenario.json").exists():
        return None
    found = sorted(p for p in path.iterdir() if p.is_dir() and (p / "scenario.json").is_file())
    return found or None


def estimate_scenario(folder: str, window: tuple[float, float] | None, config: FilterConfig,
                      seed: int, workers: int) -> dict[str, Any]:
    """One scenario folder's drivers table as CSV text: the unit of a folder run, the same
    on this machine or as a Dask task (module level, so Dask ships it by reference)."""
    import io

    from sumo_pf.estimation.pf.estimate import FLOAT_FORMAT, estimate
    from sumo_pf.scenario.folder import Scenario

    tracks = lean(Scenario.load(folder).tracks)
    try:
        window_text = _window_text(tracks, window)
    except InputError as exc:
        raise InputError(f"{folder}: {exc.one_line()}") from None
    est = estimate(tracks, window=window, config=config, seed=seed, workers=workers)
    drivers_with_context(est, tracks)
    buf = io.StringIO()  # as DriverEstimates.write_csv writes it
    est.drivers.to_csv(buf, index=False, float_format=FLOAT_FORMAT, lineterminator="\n")
    return {"csv": buf.getvalue(), "n": len(est.drivers),
            "n_ok": int(est.drivers["estimable"].sum()), "window": window_text,
            "conditional_on": dict(est.meta.get("conditional_on") or {})}


def _main_folders(args: argparse.Namespace, config: FilterConfig, folders: list[Path]) -> int:
    """``--scenario`` is a folder of scenarios: each one a unit, here or on Dask."""
    import functools

    from sumo_pf.atomic import atomic_dir
    from sumo_pf.cli.run import compile_key, compile_note
    from sumo_pf.evaluation.executors import execute
    from sumo_pf.paths import check_new, check_outputs

    for flag, value in (("--vehicles", args.vehicles), ("--particles-out", args.particles_out),
                        ("--history-out", args.history_out)):
        if value is not None:
            raise InputError(f"{flag} applies to one scenario, not to a folder of scenarios "
                             f"({args.scenario})")
    check_outputs({"--out": args.out}, {"--scenario": args.scenario})
    check_new(args.out, "--out", args.force)
    # locally each scenario uses --workers processes; a Dask task is one process itself
    unit = functools.partial(estimate_scenario, window=args.window, config=config,
                             seed=args.seed, workers=1 if args.dask else args.workers)
    with compile_note(None if args.dask else compile_key(config), "estimate"):
        results = execute([str(f) for f in folders], unit, workers=1, dask=args.dask,
                          progress=False)
    with atomic_dir(args.out, force=args.force) as tmp:
        for f, r in zip(folders, results):
            (tmp / f"{f.name}.csv").write_text(r["csv"], encoding="utf-8", newline="")
    where = f"Dask at {args.dask}" if args.dask else "this machine"
    for f, r in zip(folders, results):
        print(f"{f.name}: estimated {r['n']} driver(s) ({r['n_ok']} estimable) on {r['window']}")
    print(f"{len(folders)} scenario(s) on {where} -> {args.out}")
    cond = results[0]["conditional_on"] if results else {}
    if cond:
        print("intervals are conditional on the fixed " + ", ".join(f"{k} = {v:g}" for k, v in cond.items())
              + " (not estimated; --params all estimates every parameter)")
    return 0


def main(args: argparse.Namespace) -> int:
    from sumo_pf.atomic import Outputs
    from sumo_pf.cli.run import compile_key, compile_note
    from sumo_pf.estimation.pf.estimate import FLOAT_FORMAT, estimate
    from sumo_pf.paths import check_new, check_outputs
    from sumo_pf.scenario.folder import Scenario  # the scenario module owns the on-disk layout

    outs = {"--out": args.out, "--particles-out": args.particles_out,
            "--history-out": args.history_out}
    check_outputs(outs, {"--scenario": args.scenario})
    for flag, path in outs.items():
        check_new(path, flag, args.force)
    config = filter_config(args)
    folders = scenario_folders(args.scenario)
    if folders is not None:
        return _main_folders(args, config, folders)
    if args.dask is not None:
        raise InputError(f"--dask runs a folder of scenarios, one task each; {args.scenario} "
                         "is one scenario (use --workers for its blocks)")
    tracks = lean(Scenario.load(args.scenario).tracks)  # the full table is freed here
    window_text = _window_text(tracks, args.window)  # refuses a window outside it
    check_vehicles(tracks, args.vehicles)
    with compile_note(compile_key(config), "estimate"):
        est = estimate(tracks, window=args.window, vehicles=args.vehicles,
                       config=config, seed=args.seed, keep_particles=args.particles_out is not None,
                       keep_history=args.history_out is not None, workers=args.workers)
    drivers_with_context(est, tracks)
    with Outputs(args.force) as out:  # all outputs appear together, or none changes
        if args.particles_out is not None:
            est.particles.to_parquet(out.file(args.particles_out), index=False)
        if args.history_out is not None:
            est.history.to_csv(out.file(args.history_out), index=False, float_format=FLOAT_FORMAT,
                               lineterminator="\n")
        est.write_csv(out.file(args.out))
    n_ok = int(est.drivers["estimable"].sum())
    print(f"estimated {len(est.drivers)} driver(s) ({n_ok} estimable) on "
          f"{window_text} -> {args.out}")
    cond = est.meta.get("conditional_on") or {}
    if cond:
        print("intervals are conditional on the fixed " + ", ".join(f"{k} = {v:g}" for k, v in cond.items())
              + " (not estimated; --params all estimates every parameter)")
    return 0
