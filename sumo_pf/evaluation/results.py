"""What the benchmark experiment produces and its report reads: the work units, the result
record and the table's model list.

Its own module so both import it downward (``benchmark`` -> ``report`` -> ``results``)
instead of each other; it imports nothing heavy, so ``sumo-pf bench --help`` can list the
models without loading numpy.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

#: all models of the table, in the table's order.
MODELS: tuple[str, ...] = ("idm-pf", "idm-pf-paper", "idm-default", "idm-nlfit", "idm-fit",
                           "const-speed", "const-accel", "blackbox", "learned")
#: K of the benchmark's K-sample section (API and CLI): K + 1 = 20 makes the range of the
#: K samples an exact 90 % interval, and the README's bench command stays within ~8 min on
#: 2 cores (tools/samples_coverage.txt, bench/timings.json)
DEFAULT_SAMPLES = 19
#: the per-scenario scalar metrics written to results.csv (one row each). Collisions are
#: split by who is involved: ``collisions_target`` are events with at least one target (the
#: model's; ``_collider`` / ``_victim`` say whether SUMO named the target the one that ran
#: into the other), ``collision_vehicle_steps_target`` counts target vehicles only;
#: ``collisions_other_other`` / ``collision_vehicle_steps_other_other`` are collisions
#: between two non-target vehicles. ``*_recorded`` are the same counters on the recorded
#: trajectories of the same targets (the baseline).
SCALARS: tuple[str, ...] = ("rmse_position_5s", "rmse_speed_5s", "mean_error_position_5s",
                            "mean_error_speed_5s", "collisions_target",
                            "collisions_target_collider", "collisions_target_victim",
                            "collision_vehicle_steps_target", "collisions_other_other",
                            "collision_vehicle_steps_other_other", "offroad",
                            "offroad_recorded", "hard_brakes", "hard_brakes_recorded",
                            "emergency_braking", "n_targets",
                            # lateral motion (report.lateral_section)
                            "rmse_position_long_5s", "rmse_lateral_5s", "lc_targets",
                            "lc_recorded", "lc_predicted", "lc_true_positive",
                            "lc_end_lane_correct")
#: the suffix of a model's label under each condition of the other vehicles.
OTHERS_LABEL: dict[str, str] = {"replay": "", "idm": "@all-sim"}


@dataclass(frozen=True)
class Unit:
    """One scenario with everything needed to run all its models, as plain data."""

    dataset: str
    index: int
    scenario_dir: str
    t0: float           # seconds from the scenario's first frame
    targets: tuple[int, ...]
    eligible: int       # vehicles eligible at t0 (>= len(targets))
    history: float
    horizon: float
    seed: int
    models: tuple[str, ...]
    others: tuple[str, ...]
    sample: bool = False
    others_preset: str = "estimated"  # the IDM of the other vehicles in the all-sim condition
    samples: int = 0  # K posterior samples per target (0: none; sumo_pf.evaluation.samples)


@dataclass
class BenchResult:
    """Everything a benchmark run measured, in unit order (the report's only input)."""

    units: list[Unit]
    rows: list[dict[str, Any]]           # long format: dataset, scenario, model, metric, value
    curves: list[dict[str, Any]]         # per-step curves per unit/model (figures)
    estimates: list[dict[str, Any]]      # per-target posterior summaries (figures)
    timings: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    #: per target and run (every history length): dataset, scenario, history, model,
    #: vehicle_id, dv_mps (recorded v(t0 + H) - v(t0)), error_position_<t>s at 1 s, 2 s, ...
    #: and the horizon (m): the per-|dv|-bin and per-history tables pool these
    targets: list[dict[str, Any]] = field(default_factory=list)
    #: per target of the main history's runs, the K-sample metrics
    #: (:func:`sumo_pf.evaluation.samples.target_records`) plus dataset, scenario, model
    samples: list[dict[str, Any]] = field(default_factory=list)
