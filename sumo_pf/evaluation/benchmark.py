"""The seed paper's experiment (its Table I), done honestly and reproducibly.

Stages, each timed: **convert** (every data source into scenarios, once, in the parent),
**draw** (the scenarios and targets, from the declared seed only: no picking),
**simulate** (work units - one scenario with all its models - run in worker processes or on
a Dask cluster; libsumo is one simulation per process), **report** (tables, figures).

A work unit is plain data (paths, numbers, names) so it pickles to any executor, and its
result depends only on the unit, never on which worker ran it or when: the result files
are identical for any number of workers and for Dask.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from sumo_pf.errors import InputError
from sumo_pf.evaluation.executors import execute
from sumo_pf.evaluation.report import write_report
from sumo_pf.evaluation.results import DEFAULT_SAMPLES, MODELS, OTHERS_LABEL, BenchResult, Unit


@dataclass(frozen=True)
class Dataset:
    """``name=PATH`` from the command line: a file, or a folder of scene files."""

    name: str
    path: Path
    format: str = "auto"

    @classmethod
    def parse(cls, text: str) -> "Dataset":
        if "=" not in text:
            raise InputError(f"--dataset {text!r}: expected NAME=PATH (e.g. us101=../shared/data/commonroad/us101)")
        name, path = text.split("=", 1)
        name = name.strip()
        if not name or not name.replace("-", "").replace("_", "").isalnum():
            raise InputError(f"--dataset {text!r}: the name must be letters, digits, - or _")
        p = Path(path).expanduser()
        if not p.exists():
            raise InputError("no such file or directory", file=p)
        fmt = "highd" if name.lower().startswith("highd") else "auto"
        return cls(name=name, path=p, format=fmt)

    def sources(self) -> list[Path]:
        """The scene files of this dataset (a folder holds one scene per file; for highD, one
        recording per ``NN_tracks.csv``)."""
        if self.path.is_file():
            return [self.path]
        if self.format == "highd":
            files = sorted(self.path.glob("*_tracks.csv"))
        else:
            files = sorted(p for p in self.path.iterdir()
                           if p.is_file() and p.suffix.lower() in (".xml", ".csv", ".txt"))
        if not files:
            raise InputError("folder holds no scene files", file=self.path)
        return files


def unit_seed(seed: int, dataset: str, index: int) -> int:
    """A per-unit seed that depends on the declared seed, the dataset and the index only."""
    h = hashlib.sha256(f"{seed}:{dataset}:{index}".encode()).digest()
    return int.from_bytes(h[:4], "little") & 0x7FFFFFFF  # SUMO takes a signed 32-bit seed


# --------------------------------------------------------------------------- variants
#: the models whose lateral model ``--lateral`` varies (constant speed and acceleration keep
#: theirs: constant speed is the reference of every ratio in the report)
LATERAL_VARIED: tuple[str, ...] = ("idm-pf", "idm-pf-paper", "idm-default", "idm-nlfit", "idm-fit")


def model_variants(models: Sequence[str], noise: Sequence[str] | None = None,
                   lateral: Sequence[str] | None = None,
                   view_end: Sequence[str] | None = None) -> list[str]:
    """The table's model labels: each model that an option applies to once per value,
    labelled ``name[noise=...,lateral=...,view_end=...]`` (:func:`parse_variant` reads it back); the
    others as they are. Refuses an option that no listed model would take (an option
    silently ignored would look like a result of it)."""
    for option, given in (("--noise", noise), ("--view-end", view_end)):
        if given and "idm-pf" not in models:
            raise InputError(f"{option} applies to idm-pf only, which --models does not list")
    if lateral and not any(m in LATERAL_VARIED for m in models):
        raise InputError(f"--lateral applies to {', '.join(LATERAL_VARIED)}, none of which "
                         "--models lists")
    out: list[str] = []
    for m in models:
        opts: list[list[str]] = [[]]
        if noise and m == "idm-pf":
            opts = [o + [f"noise={v}"] for o in opts for v in noise]
        if lateral and m in LATERAL_VARIED:
            opts = [o + [f"lateral={v}"] for o in opts for v in lateral]
        if view_end and m == "idm-pf":
            opts = [o + [f"view_end={v}"] for o in opts for v in view_end]
        out += [f"{m}[{','.join(o)}]" if o else m for o in opts]
    return out


def parse_variant(label: str) -> tuple[str, dict[str, str]]:
    """``idm-pf[noise=iid,lateral=none]`` -> ("idm-pf", {"noise": "iid", "lateral": "none"})."""
    name, bracket, rest = label.partition("[")
    if not bracket:
        return label, {}
    return name, dict(kv.split("=", 1) for kv in rest.rstrip("]").split(","))


# --------------------------------------------------------------------------- convert
def convert_sources(datasets: Sequence[Dataset], cache: Path, progress: bool = False) -> dict[str, list[Path]]:
    """Convert every scene of every dataset once into ``cache`` (re-used when the source's
    checksum matches the cached manifest). Returns dataset -> scenario dirs."""
    from sumo_pf.scenario.folder import convert

    out: dict[str, list[Path]] = {}
    for ds in datasets:
        dirs = []
        for src in ds.sources():
            stem = src.name.split(".")[0]
            target = cache / ds.name / stem
            if _cached(target, src):
                dirs.append(target)
                continue
            convert([src], target, format=ds.format, force=True, name=stem)
            dirs.append(target)
        out[ds.name] = dirs
    return out


def _cached(target: Path, src: Path) -> bool:
    manifest = target / "scenario.json"
    if not manifest.exists():
        return False
    import json

    try:
        m = json.loads(manifest.read_text())
        sums = {s.get("sha256") for s in m.get("sources", [])}
    except (ValueError, AttributeError):
        return False
    from sumo_pf.scenario.folder import sha256_file

    return sha256_file(src) in sums


# --------------------------------------------------------------------------- draw
def draw_units(scenarios: dict[str, list[Path]], n_scenarios: int, n_targets: int,
               history: float, horizon: float, seed: int, models: Sequence[str],
               others: Sequence[str], sample: bool = False,
               others_preset: str = "estimated") -> tuple[list[Unit], list[str]]:
    """Draw up to ``n_scenarios`` distinct (scene, t0, targets) per dataset from ``seed``.

    Scenes are visited in a seeded random order, round after round. Within a scene, t0 is
    uniform among the frames where at least ``n_targets`` vehicles are present over the
    whole history + horizon (``n_targets`` of them are drawn); where no frame has that many,
    among the frames with at least one, taking all that are present (noted). A scene is
    drawn again only at a t0 whose evaluation window does not overlap one already drawn
    there, so no scenario is counted twice; when every scene is used up, fewer scenarios
    than asked are drawn and a note says so.
    """
    from sumo_pf.scenario.folder import Scenario
    from sumo_pf.evaluation.targets import eligible_at, eligible_counts, steps

    units: list[Unit] = []
    notes: list[str] = []
    for name, dirs in scenarios.items():
        rng = np.random.default_rng([int(seed), int.from_bytes(name.encode()[:8].ljust(8, b"\0"), "little")])
        loaded = [Scenario.load(d) for d in dirs]
        state = []  # per scene: (first frame of counts, counts, h, H, need, allowed frames)
        for sc in loaded:
            h = steps(history, sc.dt, "--history")
            H = steps(horizon, sc.dt, "--horizon")
            base, counts = eligible_counts(sc.tracks, h, H)
            most = int(counts.max()) if counts.size else 0
            need = n_targets if most >= n_targets else 1
            state.append([base, counts, h, H, need, counts >= need if most else counts > 0])
        if not any(st[5].any() for st in state):
            raise InputError(f"dataset {name}: no scene has a vehicle present for {history:g} s "
                             f"+ {horizon:g} s", file=dirs[0] if dirs else None)
        short = 0
        k = 0
        while k < n_scenarios and any(st[5].any() for st in state):
            for i in rng.permutation(len(loaded)):
                if k >= n_scenarios:
                    break
                base, counts, h, H, need, allowed = state[int(i)]
                if not allowed.any():
                    continue
                sc = loaded[int(i)]
                t0_frame = int(rng.choice(np.flatnonzero(allowed))) + base
                # later draws in this scene keep their evaluation windows apart
                lo, hi = t0_frame - H - base + 1, t0_frame + H - base
                allowed[max(lo, 0):max(hi, 0)] = False
                elig = eligible_at(sc.tracks, t0_frame, h, H)
                take = min(n_targets, len(elig))
                short += take < n_targets
                chosen = tuple(sorted(int(v) for v in rng.choice(elig, size=take, replace=False)))
                t0 = (t0_frame - sc.tracks.frames[0]) * sc.dt
                units.append(Unit(dataset=name, index=k, scenario_dir=str(dirs[int(i)]),
                                  t0=round(t0, 9), targets=chosen, eligible=len(elig),
                                  history=history, horizon=horizon,
                                  seed=unit_seed(seed, name, k), models=tuple(models),
                                  others=tuple(others), sample=sample,
                                  others_preset=others_preset))
                k += 1
        if k < n_scenarios:
            notes.append(f"{name}: only {k} distinct scenarios (non-overlapping {horizon:g} s "
                         f"evaluation windows with a vehicle present for {history:g} s + "
                         f"{horizon:g} s) exist in the data; {n_scenarios} were asked for")
        if short:
            notes.append(f"{name}: {short} of {k} scenarios have fewer than {n_targets} vehicles "
                         f"present for {history:g} s + {horizon:g} s; all that were present were taken")
    return units, notes


# --------------------------------------------------------------------------- simulate
def run_unit(unit: Unit) -> dict[str, Any]:
    """Run every model (and others-condition) of one scenario; returns plain data only."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from sumo_pf.scenario.folder import Scenario
    from sumo_pf.evaluation.prediction import predict

    sc = Scenario.load(unit.scenario_dir)
    rows: list[dict[str, Any]] = []
    curves: list[dict[str, Any]] = []
    estimates: list[dict[str, Any]] = []
    targets: list[dict[str, Any]] = []
    timing: dict[str, float] = {"estimate": 0.0, "simulate": 0.0, "samples": 0.0}
    spread: list[dict[str, Any]] = []
    for others in unit.others:
        for model in unit.models:
            name, options = parse_variant(model)
            res = predict(sc, name, t0=unit.t0, horizon=unit.horizon, history=unit.history,
                          targets=len(unit.targets), target_ids=list(unit.targets), seed=unit.seed,
                          others=others, progress=False,
                          others_preset=unit.others_preset if others == "idm" else "default",
                          fcd_output=False, sample=unit.sample, isolate=False,
                          model_options=options)
            m = res.metrics
            label = model + OTHERS_LABEL[others]
            values = scalar_metrics(m)
            for metric, value in values.items():
                rows.append({"dataset": unit.dataset, "scenario": unit.index, "model": label,
                             "metric": metric, "value": value})
            curves.append({"dataset": unit.dataset, "scenario": unit.index, "model": label,
                           "time_s": m["time_s"], "rmse_position_m": m["rmse_position_m"],
                           "rmse_speed_mps": m["rmse_speed_mps"],
                           "mean_error_position_m": m["mean_error_position_m"],
                           "n_targets": len(m["targets"]),
                           "events": {k: v for k, v in m["events_per_step"].items()}})
            targets.extend(target_records(m, unit, label))
            if unit.samples:
                t = time.perf_counter()
                spread.extend(sample_records(sc, unit, model, others, res, label))
                timing["samples"] += time.perf_counter() - t
            info = m.get("model_info") or {}
            if others == "replay" and isinstance(info, dict) and info.get("drivers"):
                for d in info["drivers"]:
                    estimates.append({"dataset": unit.dataset, "scenario": unit.index,
                                      "model": model, **d})
            elif others == "replay" and isinstance(info, dict) and info.get("not_estimable") is not None:
                # the particle-filter models report each driver's chosen (posterior mean)
                # parameters under "params"; fall-back drivers are no estimate, left out
                skip = {str(v) for v in info["not_estimable"]}
                for vid, p in (info.get("params") or {}).items():
                    if vid not in skip:
                        estimates.append({"dataset": unit.dataset, "scenario": unit.index,
                                          "model": model, "vehicle_id": int(vid),
                                          **{f"{k}_mean": v for k, v in p.items()},
                                          "sigma_mean": (info.get("sigma") or {}).get(vid)})
            if others == "replay" and isinstance(info, dict) and info.get("convergence"):
                estimates.append({"dataset": unit.dataset, "scenario": unit.index, "model": model,
                                  "convergence": info["convergence"]})
            rt = m.get("runtime_s", {})
            timing["estimate"] += float(rt.get("prepare", 0.0))
            timing["simulate"] += float(rt.get("simulate", 0.0))
    return {"unit": asdict(unit), "rows": rows, "curves": curves, "estimates": estimates,
            "targets": targets, "samples": spread, "timing": timing}


def sample_records(sc: Any, unit: Unit, model: str, others: str, res: Any,
                   label: str) -> list[dict[str, Any]]:
    """The K-sample records of one model and condition of ``unit``: K closed loops from
    one estimate for a model that can sample (:mod:`sumo_pf.evaluation.samples`), its one
    run ``res`` for a deterministic model (K = 1: no spread)."""
    from sumo_pf.evaluation import samples as S
    from sumo_pf.evaluation.controllers import make

    m = res.metrics
    name, options = parse_variant(model)
    ctrl = make(name, sample=True, **options)
    if S.can_sample(ctrl):
        runs = S.run_samples(sc, ctrl, unit.samples, t0=unit.t0, horizon=unit.horizon,
                             history=unit.history, targets=len(unit.targets),
                             target_ids=list(unit.targets), seed=unit.seed, others=others,
                             others_preset=unit.others_preset if others == "idm" else "default",
                             isolate=False)
        x, y, v, rec = runs.x, runs.y, runs.v, runs.rec
    else:
        tr = res.trajectories
        shape = (1, len(m["time_s"]) + 1, len(m["targets"]))
        x, y, v = (tr[c].to_numpy(dtype=float).reshape(shape) for c in ("s_sim", "d_sim", "v_sim"))
        rec = {k: tr[f"{k}_rec"].to_numpy(dtype=float).reshape(shape[1:]) for k in ("s", "d", "v")}
    recs = S.target_records(x, y, v, rec, checkpoints(m["time_s"]), m["targets"])
    return [{"dataset": unit.dataset, "scenario": unit.index, "history": float(unit.history),
             "model": label, **r} for r in recs]


def checkpoints(time_s: Sequence[float]) -> list[tuple[str, int]]:
    """(label, step index) of the whole seconds of the horizon and of the horizon itself:
    where the per-target errors are kept (1..5 s for the default 5 s horizon)."""
    out = [(f"{t:g}s", i) for i, t in enumerate(time_s)
           if abs(t - round(t)) < 1e-9 and round(t) > 0]
    if time_s and (not out or out[-1][1] != len(time_s) - 1):
        out.append((f"{time_s[-1]:g}s", len(time_s) - 1))
    return out


def target_records(m: dict[str, Any], unit: Unit, label: str) -> list[dict[str, Any]]:
    """One record per target of one run: its recorded speed change over the horizon and
    its position error at each checkpoint (NaN where it was absent), for the per-|dv|-bin
    and per-history tables, which pool squared errors over targets."""
    cps = checkpoints(m["time_s"])
    err = m["error_position_m_per_target"]
    out = []
    for j, vid in enumerate(m["targets"]):
        dv = m["dv_recorded_mps"][j]
        rec: dict[str, Any] = {"dataset": unit.dataset, "scenario": unit.index,
                               "history": float(unit.history), "model": label,
                               "vehicle_id": int(vid), "dv_mps": np.nan if dv is None else float(dv)}
        for name, i in cps:
            e = err[i][j]
            rec[f"error_position_{name}"] = np.nan if e is None else float(e)
        out.append(rec)
    return out


def scalar_metrics(m: dict[str, Any]) -> dict[str, float]:
    """The per-scenario numbers of the table from one run's metrics.json content."""
    return {
        "rmse_position_5s": float(m["rmse_position_m"][-1]),
        "rmse_speed_5s": float(m["rmse_speed_mps"][-1]),
        "mean_error_position_5s": float(m["mean_error_position_m"][-1]),
        "mean_error_speed_5s": float(m.get("mean_error_speed_mps", [np.nan])[-1]),
        "collisions_target": float(m["collisions_target"]),
        "collisions_target_collider": float(m["collisions_target_collider"]),
        "collisions_target_victim": float(m["collisions_target_victim"]),
        "collision_vehicle_steps_target": float(m["collision_vehicle_steps_target"]),
        "collisions_other_other": float(m["collisions_other"]),
        "collision_vehicle_steps_other_other": float(m["collision_vehicle_steps_other_other"]),
        "offroad": float(m["offroad"]),
        "offroad_recorded": float(m["recorded"]["offroad"]),
        "hard_brakes": float(m["hard_brakes"]),
        "hard_brakes_recorded": float(m["recorded"]["hard_brakes"]),
        "emergency_braking": float(m["emergency_braking"]),
        "n_targets": float(len(m["targets"])),
        # lateral motion: the 2-D error's parts and the lane-change counts (NaN if absent)
        "rmse_position_long_5s": float((m.get("rmse_position_long_m") or [np.nan])[-1]),
        "rmse_lateral_5s": float((m.get("rmse_lateral_m") or [np.nan])[-1]),
        **{f"lc_{k}": float((m.get("lane_changes") or {}).get(k, np.nan)) for k in
           ("targets", "recorded", "predicted", "true_positive", "end_lane_correct")},
    }


# --------------------------------------------------------------------------- the whole run
def histories_of(history: float | Sequence[float]) -> tuple[float, ...]:
    """The history lengths of a run, sorted and distinct; the longest is the main one."""
    hs = (float(history),) if isinstance(history, (int, float)) else tuple(float(h) for h in history)
    if not hs or any(not np.isfinite(h) or h <= 0 for h in hs):
        raise InputError(f"--history: expected positive numbers of seconds, got {history!r}")
    return tuple(sorted(set(hs)))


def bench(datasets: Sequence[Dataset], out: Path, n_scenarios: int = 15, n_targets: int = 20,
          history: float | Sequence[float] = 3.0, horizon: float = 5.0, seed: int = 0, workers: int = 1,
          dask: str | None = None, models: Sequence[str] = MODELS,
          others: Sequence[str] = ("replay", "idm"), cf_pairs: Path | None = None,
          cache: Path | None = None, progress: bool = True, command: str = "",
          others_preset: str = "estimated", force: bool = True,
          samples: int = DEFAULT_SAMPLES) -> BenchResult:
    """Everything ``sumo-pf bench`` does; writes the report into ``out`` atomically
    (an existing ``out`` is replaced only with ``force``). A cache folder this call
    created is removed again if the data or the settings are refused.

    ``history`` may be several lengths: the scenarios and targets are drawn once, for the
    longest (so every target has that much history, and each shorter one), and every unit
    is run again with each shorter history; the report's tables are the longest history's,
    its history table compares them on the same targets.

    ``samples`` = K > 0 also runs K posterior samples per target of every model that can
    sample, on the main (longest) history (:mod:`sumo_pf.evaluation.samples`); the other
    models' single runs stand beside them with no spread."""
    hs = histories_of(history)
    main_history = hs[-1]
    timings: dict[str, float] = {}
    t = time.perf_counter()
    cache = Path(cache) if cache else Path(out).with_name(Path(out).name + ".cache")
    new_cache = not cache.exists()
    try:
        scenarios = convert_sources(datasets, cache, progress)
        timings["convert"] = time.perf_counter() - t
        t = time.perf_counter()
        units, notes = draw_units(scenarios, n_scenarios, n_targets, main_history, horizon,
                                  seed, models, others, others_preset=others_preset)
    except InputError:
        if new_cache:
            shutil.rmtree(cache, ignore_errors=True)
        raise
    timings["draw"] = time.perf_counter() - t
    t = time.perf_counter()
    units = [replace(u, samples=int(samples)) for u in units]
    shorter = [replace(u, history=h, samples=0) for h in hs[:-1] for u in units]
    results = execute(units + shorter, run_unit, workers=workers, dask=dask, progress=progress)
    timings["simulate_wall"] = time.perf_counter() - t
    timings["estimate_in_workers"] = sum(r["timing"]["estimate"] for r in results)
    timings["simulate_in_workers"] = sum(r["timing"]["simulate"] for r in results)
    timings["samples_in_workers"] = sum(r["timing"].get("samples", 0.0) for r in results)
    main = results[:len(units)]
    res = BenchResult(units=units, rows=[row for r in main for row in r["rows"]],
                      curves=[c for r in main for c in r["curves"]],
                      estimates=[e for r in main for e in r["estimates"]],
                      timings=timings, notes=notes,
                      targets=[x for r in results for x in r["targets"]],
                      samples=[x for r in main for x in r.get("samples", [])])
    cf = None
    if cf_pairs is not None:
        t = time.perf_counter()
        from sumo_pf.evaluation.cfbench import calibration_benchmark

        cf = calibration_benchmark(cf_pairs, seed=seed, workers=workers)
        timings["cf_pairs"] = time.perf_counter() - t
    t = time.perf_counter()
    write_report(res, out, cf=cf, command=command, force=force, settings={
        "scenarios": n_scenarios, "targets": n_targets,
        "history": main_history if len(hs) == 1 else list(hs), "horizon": horizon,
        "seed": seed, "workers": workers, "dask": bool(dask), "models": list(models),
        "samples": int(samples),
        "others": list(others), "others_preset": others_preset,
        "datasets": {d.name: str(d.path) for d in datasets}})
    timings["report"] = time.perf_counter() - t
    return res
