"""The car-following calibration benchmark: estimate on the first half of each real pair,
simulate the follower over the second half behind the recorded leader, compare spacing.

Estimators: the online particle filter (each mode), a per-driver offline least-squares
fit (Punzo et al.'s standard calibration), the population fit committed with the package
(fitted on the first halves of the I-80 development pairs, 17:00-17:30:
:mod:`sumo_pf.data.split`), and the paper's presets. Pairs
are processed in chunks on worker processes; results are in pair order whatever the
number of workers.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

import pandas as pd

from sumo_pf.data.pairs import Pair, load_pairs
from sumo_pf.models.follower import calibration_table
from sumo_pf.models.idm import PRESETS, IDMParams
from sumo_pf.workers import map_processes

#: estimators in the table's order
ESTIMATORS: tuple[str, ...] = ("idm-pf", "idm-pf-paper", "ls-per-driver", "ls-population",
                               "preset-default", "preset-nlfit")
PF_PARTICLES = 500


def pf_estimator(mode: str, seed: int, n_particles: int = PF_PARTICLES) -> Callable[[Pair], IDMParams]:
    """The particle filter as a calibration estimator: filter the whole first half online
    and take the posterior mean."""
    from sumo_pf.estimation.config import default_config
    from sumo_pf.estimation.pf.estimate import estimate_observations
    from sumo_pf.estimation.pf.observations import from_arrays

    config = default_config(mode, n_particles=n_particles)

    def est(pair: Pair) -> IDMParams:
        obs = from_arrays(pair.s_f, pair.v_f, pair.dt, lead_s=pair.s_l, lead_v=pair.v_l,
                          lead_length=pair.leader_length)
        res = estimate_observations(obs, config=config, seed=seed)
        return res.params_for(int(res.vehicle_ids[0]))

    return est


def ls_estimator(seed: int) -> Callable[[Pair], IDMParams]:
    from sumo_pf.estimation.calibration import fit_driver

    return lambda pair: fit_driver(pair, seed=seed).params


def estimators(seed: int, names: Sequence[str] = ESTIMATORS) -> dict[str, Callable[[Pair], IDMParams]]:
    from sumo_pf.models.population import load_population

    population = load_population()
    table: dict[str, Callable[[Pair], IDMParams]] = {
        "idm-pf": pf_estimator("default", seed),
        "idm-pf-paper": pf_estimator("paper", seed),
        "ls-per-driver": ls_estimator(seed),
        "ls-population": lambda pair: population,
        "preset-default": lambda pair: PRESETS["default"],
        "preset-nlfit": lambda pair: PRESETS["nlfit"],
    }
    return {k: table[k] for k in names}


def _chunk(args: tuple[list[Pair], int, tuple[str, ...]]) -> pd.DataFrame:
    pairs, seed, names = args
    return calibration_table(pairs, estimators(seed, names), per_driver=True)


def calibration_benchmark(path: str | Path, seed: int = 0, workers: int = 1,
                          names: Sequence[str] = ESTIMATORS, per_driver: bool = False) -> pd.DataFrame:
    """Median and mean spacing RMSE (m, and % of the mean observed gap) per estimator."""
    pairs = load_pairs(path)
    names = tuple(names)
    if workers <= 1:
        long = _chunk((pairs, seed, names))
    else:
        chunks = [pairs[i::workers] for i in range(workers)]
        parts = map_processes(_chunk, [(c, seed, names) for c in chunks], workers)
        long = pd.concat(parts, ignore_index=True)
        order = {p.name: i for i, p in enumerate(pairs)}
        long = long.sort_values(["pair", "estimator"], key=lambda s: s.map(order) if s.name == "pair"
                                else s.map({n: i for i, n in enumerate(names)})).reset_index(drop=True)
    if per_driver:
        return long
    g = long.groupby("estimator", sort=False)
    out = pd.DataFrame({
        "n_drivers": g.size(),
        "rmse_median_m": g["rmse_m"].median(), "rmse_mean_m": g["rmse_m"].mean(),
        "rel_rmse_median_pct": g["rel_rmse_pct"].median(),
        "rel_rmse_mean_pct": g["rel_rmse_pct"].mean(),
    }).reindex(list(names)).reset_index()
    ref = out.set_index("estimator").loc["ls-per-driver"] if "ls-per-driver" in names else None
    if ref is not None:
        out["median_vs_ls_per_driver"] = out["rmse_median_m"] / float(ref["rmse_median_m"])
    return out
