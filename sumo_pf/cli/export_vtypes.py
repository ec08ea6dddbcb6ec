"""``sumo-pf export-vtypes``: a drivers table -> SUMO additional file of IDM vTypes.

The recorded road's speed limit and the data's time step come from ``--scenario`` (the
scenario's manifest) or from ``--speed-limit`` / ``--data-step``; see docs/sumo-types.md.
With ``--scenario`` each driver's desired speed is also checked against the fastest speed
it was recorded driving (sumo_pf.sumo.vtypes.checked_desired_speed).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sumo_pf.cli.args import positive_float, step_length, vehicle_length, vehicle_width

#: the defaults, shared with the Python API (sumo_pf.sumo.vtypes.vtypes_tree)
SPEED_DEFAULT = "relative"
DISTRIBUTION_DEFAULT = "drivers"
#: the time-gap source (sumo_pf.sumo.vtypes.EQUILIBRIUM_DEFAULT; a test checks they agree)
EQUILIBRIUM_DEFAULT = "tau"
#: what an unidentified parameter takes (sumo_pf.sumo.vtypes.UNIDENTIFIED_DEFAULT; a test
#: checks they agree) and the choices (no import of sumo.vtypes at parser build time)
UNIDENTIFIED_DEFAULT = "posterior"
UNIDENTIFIED = ("population", "posterior", "recorded-max")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("drivers", help="drivers table (sumo-pf estimate, or fit --per-driver)")
    parser.add_argument("--out", required=True, help="additional file to write (drivers.add.xml)")
    parser.add_argument("--scenario", type=Path, default=None,
                        help="the scenario the drivers were estimated on (sumo-pf convert): its "
                        "road's speed limit and time step (default: none; then --speed-limit "
                        "and --data-step)")
    parser.add_argument("--speed", choices=("relative", "absolute"), default=SPEED_DEFAULT,
                        help="desired speed: relative = speedFactor v_des / the recorded limit "
                        "(drivers keep their spread on a road with another limit); absolute = "
                        "desiredMaxSpeed v_des (capped by any lower limit) (default %(default)s)")
    parser.add_argument("--speed-limit", type=positive_float, default=None, metavar="M/S",
                        help="the recorded road's speed limit, m/s, for --speed relative "
                        "(default: the scenario's; required when it has none)")
    parser.add_argument("--data-step", type=step_length, default=None, metavar="S",
                        help="time step the drivers were estimated at, s: the types are exact at "
                        "it (default: the scenario's dt, else 0.1)")
    # ranges: sumo_pf.cli.args._ranges (the Tracks schema's bounds); shown when refused
    parser.add_argument("--length", type=vehicle_length, default=4.5,
                        help="vehicle length, m, for drivers without their own; a length the data "
                        "may hold (default 4.5)")
    parser.add_argument("--width", type=vehicle_width, default=1.8,
                        help="vehicle width, m, for drivers without their own; a width the data "
                        "may hold (default 1.8)")
    parser.add_argument("--step-length", type=step_length, default=None,
                        help="the study's simulation step, s: actionStepLength (default: the data "
                        "step; another step warns, one above a driver's tau is refused)")
    parser.add_argument("--distribution-id", default=DISTRIBUTION_DEFAULT, metavar="ID",
                        help="id of the <vTypeDistribution> of all drivers, for type=\"ID\" in "
                        "routes (default %(default)s); each driver's type is driver_<vehicle_id>")
    parser.add_argument("--unidentified", choices=UNIDENTIFIED, default=UNIDENTIFIED_DEFAULT,
                        help="value of a parameter the filter did not identify: population = the "
                        "committed population fit's; posterior = the driver's own posterior mean, "
                        "which its identified parameters are conditional on; recorded-max = "
                        "posterior, but an unidentified v_des is the driver's fastest recorded "
                        "speed + 2%% (needs --scenario) (default %(default)s)")
    parser.add_argument("--equilibrium", choices=("filter", "tau", "tau-dmin"),
                        default=EQUILIBRIUM_DEFAULT,
                        help="time gap: filter = the filter's values; tau = refit each driver's "
                        "tau so that its IDM equilibrium gap matches its steady-state gaps in "
                        "--scenario (the filter's tau, with a_max and b_pref fixed, keeps them "
                        "~14%% short behind recorded leaders); tau-dmin = refit d_min too "
                        "(default %(default)s, chosen in tools/validate_devsynth.txt; without "
                        "--scenario the filter's values)")
    parser.add_argument("--weights", choices=("equal", "n_obs"), default="equal",
                        help="vTypeDistribution probabilities (default equal)")
    parser.add_argument("--source", default="",
                        help="text naming the source data, put in the comment (default: none)")
    parser.add_argument("--force", action="store_true",
                        help="replace an existing --out (default: refuse)")


def scenario_road(folder: Path, steady: bool = False
                  ) -> tuple[float | None, float, dict[str, float], dict | None]:
    """(speed limit or None, dt, vehicle id -> fastest recorded speed over the whole
    scenario, vehicle id -> its steady car-following rows when ``steady``, else None) of a
    scenario folder (loaded and checked as every command). The whole scenario, not the estimation window: a study
    drives the vehicle over all of it, from its recorded entry speed on."""
    from sumo_pf.scenario.folder import Scenario
    from sumo_pf.sumo.vtypes import steady_rows

    sc = Scenario.load(folder)
    limit = sc.tracks.road.speed_limit
    v_max = sc.tracks.df.groupby("vehicle_id")["v"].max()
    return ((float(limit) if limit else None), float(sc.dt),
            {str(k): float(v) for k, v in v_max.items()},
            steady_rows(sc.tracks.df) if steady else None)


def main(args: argparse.Namespace) -> int:
    from sumo_pf.atomic import atomic_file
    from sumo_pf.errors import InputError
    from sumo_pf.paths import check_new, check_outputs
    from sumo_pf.sumo.vtypes import DATA_STEP, RECORDED_MARGIN, export_vtypes

    inputs = {"file": args.drivers} | ({"--scenario": args.scenario} if args.scenario else {})
    check_outputs({"--out": args.out}, inputs)
    check_new(args.out, "--out", args.force)
    limit, data_step, v_max, steady = args.speed_limit, args.data_step, None, None
    if args.scenario is not None:
        sc_limit, sc_dt, v_max, steady = scenario_road(args.scenario, args.equilibrium != "filter")
        if data_step is not None and abs(data_step - sc_dt) > 1e-9:
            raise InputError(f"--data-step {data_step:g} contradicts the scenario's dt {sc_dt:g}")
        data_step = sc_dt
        if limit is None:
            limit = sc_limit
        if limit is None and args.speed == "relative":
            raise InputError(f"scenario {args.scenario} has no speed limit: give --speed-limit "
                             "M/S (the recorded road's), or --speed absolute")
    data_step = DATA_STEP if data_step is None else data_step
    step = data_step if args.step_length is None else args.step_length
    with atomic_file(args.out, force=args.force) as tmp:  # refuses a writer that came first
        info = export_vtypes(args.drivers, tmp, step_length=step, length=args.length,
                             width=args.width, weights=args.weights, source=args.source,
                             speed=args.speed, speed_limit=limit if args.speed == "relative" else None,
                             data_step=data_step, distribution_id=args.distribution_id,
                             recorded_max=v_max, unidentified=args.unidentified,
                             steady=steady, equilibrium=args.equilibrium)
    for w in info.warnings:
        print(f"warning: {w}", file=sys.stderr)
    print(f"{len(info.type_ids)} driver type(s) -> {args.out} (distribution "
          f"{args.distribution_id!r}; run SUMO with --step-length {step:g} "
          f"--step-method.ballistic true --lanechange.overtake-right true)")
    if info.v_des_checked:
        kinds = [k for _, _, k in info.v_des_changes]
        if kinds.count("not-identified"):
            print(f"desired speed not identified for {kinds.count('not-identified')} driver(s): "
                  f"their recorded maximum + {RECORDED_MARGIN:.0%} (--unidentified recorded-max)")
        print(f"desired speed checked against each driver's recorded maximum speed: "
              f"{len(kinds)} changed ({kinds.count('jam')} estimated in a jam and "
              f"{kinds.count('never-free')} never near it -> the population's; "
              f"{kinds.count('below-recorded-max')} below it -> raised to it + "
              f"{RECORDED_MARGIN:.0%}; the vTypes' .source/.reason params say which)")
        if info.v_des_unchecked:
            print(f"  {len(info.v_des_unchecked)} driver(s) not in the scenario "
                  f"(e.g. {info.v_des_unchecked[0]}): their desired speed is not checked")
    else:
        print("note: desired speeds not checked against the recorded speeds (that needs "
              "--scenario): a driver may get a v_des below speeds it drove", file=sys.stderr)
    if steady is not None and args.equilibrium != "filter":
        print(f"time gap tau{' and d_min' if args.equilibrium == 'tau-dmin' else ''} refitted "
              f"to the recorded steady-state gaps for {info.equilibrium_refits} driver(s); "
              f"{info.equilibrium_kept} with too few steady rows keep the filter's")
    elif args.equilibrium != "filter" and args.scenario is None:
        print(f"note: --equilibrium {args.equilibrium} needs --scenario (the recorded gaps): "
              "the filter's tau is exported", file=sys.stderr)
    if info.skipped:
        ids = ", ".join(v for v, _ in info.skipped[:10]) + (" ..." if len(info.skipped) > 10 else "")
        print(f"skipped {len(info.skipped)} non-estimable driver(s): {ids}", file=sys.stderr)
    return 0
