"""``sumo-pf run``: closed-loop prediction of target vehicles with a driver model."""
from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path
from typing import Iterator

from sumo_pf.cli.args import (add_model_choices, deceleration, finite_float, id_list, in_range,
                              nonnegative_int, positive_float, positive_int, seed)
from sumo_pf.errors import InputError
from sumo_pf.estimation.config import default_config
from sumo_pf.evaluation.results import MODELS


def _targets(text: str) -> int | str:
    if text == "all":
        return "all"
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive number or 'all', not {text!r}")
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be a positive number or 'all', not {text!r}")
    return n


#: the real NGSIM sample shipped in the repository (tests/fixtures/ngsim, converted).
BUNDLED_SAMPLE = Path(__file__).resolve().parents[2] / "scenarios" / "i80-sample"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", type=Path, default=None,
                   help="scenario folder (sumo-pf convert); default: the bundled real sample "
                        "scenarios/i80-sample")
    p.add_argument("--model", default="idm-pf",
                   help=f"driver model: {', '.join(MODELS)}, replay (the recording: zero "
                        "error), or package.module:Class (default %(default)s)")
    p.add_argument("--targets", type=_targets, default=20,
                   help="number of target vehicles drawn with the seed, or 'all' (default 20)")
    p.add_argument("--target-ids", type=id_list, default=None,
                   help="explicit target vehicle ids (comma separated) instead of --targets "
                        "(default: drawn)")
    p.add_argument("--history", type=positive_float, default=3.0,
                   help="estimation window before t0 (s, default %(default)g)")
    p.add_argument("--horizon", type=positive_float, default=5.0,
                   help="prediction horizon after t0 (s, default %(default)g)")
    p.add_argument("--t0", type=finite_float, default=None,
                   help="prediction start, s from the scenario's start (the clock of every time "
                        "option; at least --history after it and --horizon before its end; "
                        "default: drawn with the seed among feasible frames)")
    p.add_argument("--seed", type=seed, default=0,
                   help="seed of t0, the targets and every random draw: same seed, same bytes "
                        "(default %(default)s)")
    p.add_argument("--others", choices=("replay", "idm"), default="replay",
                   help="non-target vehicles: follow the recording, or SUMO's own IDM (default "
                        "%(default)s)")
    p.add_argument("--others-preset", default="default",
                   help="IDM parameters of the others with --others idm: a preset (default, "
                        "nlfit, paper-code-default), fit (the population fit), or estimated "
                        "(each vehicle's own particle-filter estimate on the history window; "
                        "the population fit where it cannot be estimated; default %(default)s)")
    p.add_argument("--sample", action="store_true",
                   help="idm-pf: draw one particle per driver and the noise term every step "
                        "(default: the posterior mean, no noise)")
    p.add_argument("--samples", type=nonnegative_int, default=0, metavar="K",
                   help="also run K posterior samples per target (models that can sample: "
                        "idm-pf, idm-pf-paper) from one estimate, and write their metrics "
                        "(minADE/FDE, NLL, 90 %% interval coverage) to metrics.json's "
                        "\"samples\" (default 0: none)")
    add_model_choices(p)
    p.add_argument("--particles", type=positive_int, default=default_config().n_particles,
                   help="particles per driver (idm-pf; default %(default)s)")
    p.add_argument("--population", type=Path, default=None,
                   help="population fit for idm-fit (default: the committed I-80 fit)")
    p.add_argument("--hard-brake", type=deceleration, default=-3.0,
                   help="hard-braking threshold (m/s^2, default -3)")
    # beyond 10 m outside the road's border a target is off the road by any measure: a
    # larger tolerance (1e12) would only turn the off-road event off silently
    p.add_argument("--offroad-tol", type=in_range(0.0, 10.0, "a distance in m"), default=0.5,
                   help="how far (m) a footprint may overhang the outer lane border before it "
                        "counts as off-road (default 0.5: lane borders from data are good to "
                        "a few decimetres)")
    p.add_argument("--no-fcd", action="store_true", help="do not write SUMO's FCD output (default: written)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--force", action="store_true", help="replace an existing --out (default: refuse)")


#: the models that run the filter, and in which mode
FILTER_MODELS = {"idm-pf": "default", "idm-pf-paper": "paper"}
#: CPU seconds numba spends compiling the kernels of a first filter run (a cold cache's
#: ``estimate`` on scenarios/i80-sample less a warm one's, rounded: 43.5 - 2.5, 23.5 - 2.2,
#: 17.8 - 2.0 s on the 2-core development machine, 2026-12-17; wall time at load ~10 was
#: 440 s for the default), per :func:`compile_key`
COMPILE_SECONDS = {"default": 40, "ar1": 20, "paper": 15}


def compile_key(config: object) -> str:
    """Which :data:`COMPILE_SECONDS` a filter configuration compiles."""
    if getattr(config, "mode", "default") == "paper":
        return "paper"
    return "ar1" if getattr(config, "noise", None) == "ar1" else "default"


@contextlib.contextmanager
def compile_note(mode: str | None, command: str) -> Iterator[None]:
    """While the body runs, numba's first compile prints one line on stderr: a cold first
    filter run compiles silently for a while, and a user should know it is once.

    Why an event and not a look at numba's cache files: which kernels a run calls depends
    on its configuration (noise, final moves, likelihood), a cache file may hold another
    signature, and ``NUMBA_CACHE_DIR`` moves the cache; numba's own "numba:compile" event
    fires exactly on a cache miss, so the note appears iff a compile happens. Forked
    workers (``estimate --workers``) inherit the listener and share its flag: one note.
    ``mode`` None (no filter in the command): nothing."""
    if mode is None:
        yield
        return
    import multiprocessing as mp

    from numba.core import event

    text = (f"sumo-pf {command}: numba is compiling the particle filter's kernels, once (about "
            f"{COMPILE_SECONDS.get(mode, max(COMPILE_SECONDS.values()))} s of an idle core, "
            "minutes on a busy machine; cached for every later run)")
    flag = mp.Value("b", 0)  # shared memory: forked workers see the parent's

    class FirstCompile(event.Listener):
        def on_start(self, ev: object) -> None:
            with flag.get_lock():
                first, flag.value = not flag.value, 1
            if first:
                print(text, file=sys.stderr, flush=True)

        def on_end(self, ev: object) -> None:
            pass

    listener = FirstCompile()
    event.register("numba:compile", listener)
    try:
        yield
    finally:
        event.unregister("numba:compile", listener)


def summary(m: dict) -> str:
    """A one-screen summary of a run's metrics."""
    n = len(m["rmse_position_m"])
    marks = sorted({k for k in (9, 19, 29, 39, n - 1) if k < n})
    lines = [f"sumo-pf run: model {m['model']} on {m['scenario']} (seed {m['seed']}, others "
             f"{m['others']})",
             f"  t0 = {m['t0']:.2f} s from the scenario start (recording time {m['t0_time']:.2f} s, "
             f"frame {m['t0_frame']}), history {m['history']:g} s, horizon {m['horizon']:g} s, "
             f"{len(m['targets'])} target(s) of {m['eligible_targets']} eligible",
             "  t-t0 (s) RMSE pos (m)  RMSE speed (m/s)  mean err pos (paper, m)"]
    for k in marks:
        lines.append(f"  {m['time_s'][k]:6.1f}   {m['rmse_position_m'][k]:12.3f}  "
                     f"{m['rmse_speed_mps'][k]:16.3f}  {m['mean_error_position_m'][k]:23.3f}")
    lines.append(f"  collisions {m['collisions']} event(s) ({m['collisions_target']} with a target), "
                 f"{m['collision_vehicle_steps']} vehicle-steps; off-road {m['offroad']} "
                 f"vehicle-steps; hard braking {m['hard_brakes']} (recording: "
                 f"{m['recorded']['hard_brakes']}); SUMO emergency braking {m['emergency_braking']}")
    if m.get("off_network"):
        lines.append(f"  off the network: {m['off_network']} target vehicle-step(s) of "
                     f"{m['off_network_vehicles']} target(s) past the network's ends (SUMO keeps "
                     "them there with no lane or leader: their errors count, their events do not)")
    ot = m.get("others_types")
    if ot:
        lines.append(f"  others: {ot['estimated']} with their own estimated IDM type, "
                     f"{ot['population_present_at_t0']} present at t0 and "
                     f"{ot['population_entering_after_t0']} entering later with the population fit")
    nb = m.get("model_info", {}).get("not_estimable")
    if nb:
        lines.append(f"  not estimable (fell back to {m['model_info'].get('fallback')}): {nb}")
    lines.append(f"  runtime {m['runtime_s']['total']:.2f} s ({m['runtime_s']['per_step_ms']:.2f} ms "
                 "per step)")
    return "\n".join(lines)


def _sampler(args: argparse.Namespace, options: dict) -> object | None:
    """The controller that draws ``--samples`` (None without), refused before the slow part
    when the model cannot sample."""
    from sumo_pf.cli import plugin
    from sumo_pf.evaluation.samples import can_sample

    if not args.samples:
        return None
    from sumo_pf.evaluation.controllers import make

    ctrl = plugin.load(args.model, sample=True, **options)
    if isinstance(ctrl, str):
        ctrl = make(ctrl, sample=True, **options)
    if not can_sample(ctrl):
        raise InputError(f"--samples: model {args.model} cannot draw samples (its prediction "
                         "is deterministic); the models that can: idm-pf, idm-pf-paper")
    return ctrl


def _samples(scenario: object, sampler: object, args: argparse.Namespace, options: dict
             ) -> tuple[dict, object]:
    """metrics.json's "samples": K closed loops on the run's t0 and targets (the same
    arguments choose the same ones as predict's), and the runs (their others' types serve
    the point run: each other driver is estimated once)."""
    from sumo_pf.evaluation.benchmark import checkpoints
    from sumo_pf.evaluation.samples import run_samples, summary_json

    runs = run_samples(scenario, sampler, args.samples, t0=args.t0, horizon=args.horizon,
                       history=args.history, targets=args.targets, target_ids=args.target_ids,
                       seed=args.seed, others=args.others, others_preset=args.others_preset,
                       model_options=options)
    return summary_json(runs, checkpoints(runs.time_s)), runs


def samples_summary(s: dict) -> str:
    """Two lines on the K samples for the run's summary."""
    last = s["checkpoints"][-1]
    cov = " ".join(f"{c} {s[f'cover_s_{c}']['coverage']:.2f}" if s.get(f"cover_s_{c}") else f"{c} -"
                   for c in s["checkpoints"])
    nll = s.get(f"nll_s_{last}")
    return (f"  K = {s['K']} samples: mean-prediction RMSE at {last} {s[f'rmse_mean_{last}']:.3f} m, "
            f"minADE {s['min_ade']:.3f} m, minFDE {s['min_fde']:.3f} m, NLL(s) at {last} "
            f"{'-' if nll is None else f'{nll:.2f}'}\n"
            + (f"  coverage of the {s['interval_level']:.0%} interval of s: {cov}"
               if s.get("interval_level") else "  no interval (K < 3)"))


def _model_choices(args: argparse.Namespace) -> dict:
    """``--noise`` / ``--lateral`` as model options, refused for a model that would ignore
    them (an option silently ignored would look like a result of it)."""
    from sumo_pf.evaluation.controllers import LATERAL_MODELS

    out: dict = {}
    if args.noise is not None:
        if args.model != "idm-pf":
            raise InputError(f"--noise applies to --model idm-pf only, not {args.model}")
        out["noise"] = args.noise
    if args.view_end is not None:
        if args.model != "idm-pf":
            raise InputError(f"--view-end applies to --model idm-pf only, not {args.model}")
        out["view_end"] = args.view_end
    if args.lateral is not None:
        if args.model not in LATERAL_MODELS:
            raise InputError(f"--lateral applies to the built-in models "
                             f"({', '.join(LATERAL_MODELS)}), not {args.model}")
        out["lateral"] = args.lateral
    return out


def main(args: argparse.Namespace) -> int:
    from sumo_pf.cli import plugin
    from sumo_pf.evaluation.prediction import predict
    from sumo_pf.paths import check_new, check_outputs
    from sumo_pf.scenario.folder import Scenario

    if args.scenario is None:
        args.scenario = BUNDLED_SAMPLE
        if not BUNDLED_SAMPLE.exists():
            raise InputError("no --scenario given and the bundled sample scenarios/i80-sample "
                             "is not there (it ships with a source checkout)")
    check_outputs({"--out": args.out}, {"--scenario": args.scenario,
                                        "--population": args.population})
    check_new(args.out, "--out", args.force)  # fail before the slow part
    scenario = Scenario.load(args.scenario)
    options = {"n_particles": args.particles}
    if args.population is not None:
        options["population"] = args.population
    options.update(_model_choices(args))
    model = plugin.load(args.model, sample=args.sample, **options)
    sampler = _sampler(args, options)
    estimated = args.others == "idm" and args.others_preset == "estimated"
    mode = FILTER_MODELS.get(args.model, "default" if estimated else None)
    with compile_note("ar1" if mode == "default" and args.noise == "ar1" and not estimated
                      else mode, "run"):
        extra, prepared = None, None
        if sampler is not None:  # before the point run: its others' types are reused there
            samples, runs = _samples(scenario, sampler, args, options)
            extra, prepared = {"samples": samples}, (runs.selection, runs.others_types)
        result = predict(scenario, model, t0=args.t0, horizon=args.horizon, history=args.history,
                         targets=args.targets, seed=args.seed, others=args.others,
                         others_preset=args.others_preset, out=args.out, sample=args.sample,
                         progress=True, target_ids=args.target_ids, force=args.force,
                         hard_brake=args.hard_brake, offroad_tol=args.offroad_tol,
                         fcd_output=not args.no_fcd,
                         model_options=options, extra_metrics=extra, prepared_others=prepared)
    if args.targets == "all":
        print(f"sumo-pf run: warning: --targets all took the {len(result.selection.targets)} "
              "eligible vehicle(s)", file=sys.stderr)
    print(summary(result.metrics))
    if "samples" in result.metrics:
        print(samples_summary(result.metrics["samples"]))
    print(f"  outputs in {args.out}")
    return 0
