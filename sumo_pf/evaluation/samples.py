"""K posterior samples per target: K closed loops from ONE estimate, and the metrics of
their spread (the mean prediction's RMSE, minADE/minFDE, NLL, interval coverage).

Why K separate closed loops and not K copies of each target in one SUMO run: the copies
of a target would drive on the same lane at the same place and be each other's leaders
(and colliders), so they would not be independent samples. The filter runs once; sample
0 is exactly the single-sample path (``predict(..., sample=True)``: the controller as
prepared, its draw continuing the stream ``default_rng([seed, 1])``), and sample k >= 1
redraws one particle per driver and its noise from its own stream
``default_rng([seed, 3, k])`` (:func:`sample_rng`; ``[seed, 2]`` is the others'
estimates'). A unit's K loops run one after another in its worker, so the samples are the
same bits for any number of workers.

A controller declares that it can sample by having ``redraw(rng) -> controller``
(:meth:`sumo_pf.evaluation.controllers.ParticleFilterIDM.redraw`): a copy that drives
another posterior draw without estimating again. A model without it is deterministic:
its K samples would all be its one run, so its rows show ADE = minADE and no spread.

What one idm-pf sample is (``ParticleFilterIDM``'s ``sample_sigma``, ``noise_clip``,
``sample_start``, ``noise_scale``; defaults ``SAMPLE_*`` in
:mod:`sumo_pf.evaluation.controllers`, chosen on development pairs by
``tools/tune_samples.py``, table ``tools/tune_samples.txt``): one particle by weight, with
its own parameters, rho AND noise std (not the posterior mean's); its deviation at t0 the
mean of that particle's Kalman law (drawing from the law covers 0.97 at 1 s: the law's
variance carries the prior-dominated sigma of a 3 s history); the AR(1) noise added after
SUMO's clamps of the IDM, with only the physical limits (emergency deceleration, no
reversing). Inside the clamps (the filter's own model) the noise is cut at a_max = 1 m/s^2
on one side only, and with sigma ~1 m/s^2 that cut drags the samples' mean behind the
truth (-0.97 m at 5 s on development pairs against -0.63 m). The single run
(``sample=False``, the posterior mean) stays idm-pf's headline point prediction: the mean of
the K ('mean pred.' of the K-sample table) is 0.32 m [0.25, 0.40] worse at 5 s on
development pairs (rule 2 of the tool).

The metrics, per target and checkpoint (1, 2, ... s):

* **mean prediction**: the error of the mean of the K positions (x and y) against the
  recording; pooled as a root-mean-square over targets;
* **minADE / minFDE** over K: the smallest, over the K samples, of the mean Euclidean
  error over the horizon's steps (ADE) and of the error at the horizon (FDE);
* **interval coverage**: is the recorded along-road position s (and speed) between the
  order statistics X_(i) and X_(K+1-i) of the K samples, i = round(0.05 (K + 1))? If the
  truth were exchangeable with the samples (a calibrated predictor) this holds with
  probability exactly (K + 1 - 2i) / (K + 1) (= 0.90 for K = 19, 39, ...), with no
  distributional assumption; :func:`rank_interval` gives that nominal level, which the
  report prints beside the coverage, with the coverage's own interval over targets
  (:func:`coverage_interval`: a bootstrap over scenarios, as targets of one scene are not
  independent). A Gaussian interval (mean +- 1.645 sd) is kept too;
* **NLL**: -log N(truth; mean, max(sd, floor)^2) of s and of the speed, with the sample
  mean and standard deviation (ddof 1) of the K samples and a floor of
  :data:`SD_FLOOR_S` m / :data:`SD_FLOOR_V` m/s. A Gaussian and not a kernel density:
  with K ~ 20 a KDE's value at the truth is set by its bandwidth rule more than by the
  samples, the spread of one driver's closed loop is unimodal, and a Gaussian NLL is
  what the trajectory-prediction literature reports. The floor keeps a (near-)
  deterministic spread finite. Lateral positions are left out: targets keep their t0
  lateral offset in the closed loop, so the samples do not differ sideways.
"""
from __future__ import annotations

from dataclasses import dataclass
from statistics import NormalDist
from typing import Any, Sequence

import numpy as np

from sumo_pf.errors import InputError

#: the predicted interval's level
LEVEL = 0.90
#: standard-deviation floors of the Gaussian NLL: position (m) and speed (m/s), about the
#: resolution of the recorded positions / speeds, so a spread of zero is not infinitely sure
SD_FLOOR_S = 0.1
SD_FLOOR_V = 0.1
#: the level of a coverage's interval (a proportion over targets: :func:`coverage_interval`)
WILSON_LEVEL = 0.90
#: the scenario bootstrap of :func:`coverage_interval`: resamples and its declared seed
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0
#: how the report and metrics.json name that interval
INTERVAL_METHOD = ("percentile bootstrap over scenarios (whole scenarios resampled, "
                   f"{BOOTSTRAP_RESAMPLES} times, seed {BOOTSTRAP_SEED}), widened to at least "
                   "the Wilson interval over targets")


def sample_rng(seed: int, k: int) -> np.random.Generator:
    """The declared stream of sample ``k`` >= 1 of a run with ``seed`` (sample 0 continues
    the prepare stream ``[seed, 1]``, as the single-sample path does)."""
    if k < 1:
        raise ValueError("sample 0 is the prepared controller's own draw")
    return np.random.default_rng([int(seed), 3, int(k)])


def can_sample(ctrl: Any) -> bool:
    """Does the controller declare that it can draw more posterior samples?"""
    return callable(getattr(ctrl, "redraw", None))


# --------------------------------------------------------------------------- maths
def rank_interval(K: int, level: float = LEVEL) -> tuple[int, int, float]:
    """0-based indices (lo, hi) into the K sorted samples of the central interval for
    ``level``, and its exact level under exchangeability, (K + 1 - 2i) / (K + 1).
    The level is NaN when K is too small to have one (K < 3)."""
    i = max(1, int(round((1.0 - level) / 2.0 * (K + 1))))
    nominal = (K + 1 - 2 * i) / (K + 1)
    if K < 3 or nominal <= 0:
        return 0, K - 1, float("nan")
    return i - 1, K - i, float(nominal)


def covered(samples: np.ndarray, truth: np.ndarray, level: float = LEVEL) -> np.ndarray:
    """Per column: is ``truth`` inside the rank interval of ``samples`` (K, ...)? Float
    (1/0), NaN where the truth or a sample is missing or K is too small."""
    samples = np.asarray(samples, dtype=float)
    K = samples.shape[0]
    lo, hi, nominal = rank_interval(K, level)
    truth = np.asarray(truth, dtype=float)
    out = np.full(truth.shape, np.nan)
    if not np.isfinite(nominal):
        return out
    srt = np.sort(samples, axis=0)
    ok = np.isfinite(truth) & np.isfinite(samples).all(axis=0)
    inside = (truth >= srt[lo]) & (truth <= srt[hi])
    out[ok] = inside[ok].astype(float)
    return out


def gaussian(samples: np.ndarray, floor: float) -> tuple[np.ndarray, np.ndarray]:
    """Mean and floored standard deviation (ddof 1) of ``samples`` (K, ...) over axis 0."""
    samples = np.asarray(samples, dtype=float)
    mean = samples.mean(axis=0)
    sd = samples.std(axis=0, ddof=1) if samples.shape[0] > 1 else np.zeros_like(mean)
    return mean, np.maximum(sd, floor)


def nll(samples: np.ndarray, truth: np.ndarray, floor: float) -> np.ndarray:
    """-log N(truth; mean, sd^2) with the samples' mean and floored sd (nats)."""
    mean, sd = gaussian(samples, floor)
    z = (np.asarray(truth, dtype=float) - mean) / sd
    return 0.5 * np.log(2.0 * np.pi) + np.log(sd) + 0.5 * z * z


def gaussian_covered(samples: np.ndarray, truth: np.ndarray, floor: float,
                     level: float = LEVEL) -> np.ndarray:
    """Is ``truth`` within mean +- z sd (the Gaussian's central ``level`` interval)?"""
    mean, sd = gaussian(samples, floor)
    z = NormalDist().inv_cdf(0.5 + level / 2.0)
    truth = np.asarray(truth, dtype=float)
    ok = np.isfinite(truth) & np.isfinite(mean)
    return np.where(ok, (np.abs(truth - mean) <= z * sd).astype(float), np.nan)


def ade_fde(x: np.ndarray, y: np.ndarray, s: np.ndarray, d: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """Per sample and target: the mean Euclidean error over the horizon's steps (row 0, t0,
    left out) and the error at its last step. ``x``, ``y``: (K, H + 1, n); ``s``, ``d``:
    the recording, (H + 1, n). Returns two (K, n) arrays."""
    err = np.hypot(np.asarray(x, float)[:, 1:] - s[1:], np.asarray(y, float)[:, 1:] - d[1:])
    with np.errstate(invalid="ignore"):
        return np.nanmean(err, axis=1), err[:, -1]


def wilson(k: float, n: float, level: float = WILSON_LEVEL) -> tuple[float, float]:
    """The Wilson score interval of a proportion k / n at ``level`` (the one
    implementation, :func:`sumo_pf.evaluation.calibration_check.wilson`, takes z)."""
    from sumo_pf.evaluation.calibration_check import wilson as wilson_z

    return wilson_z(int(k), int(n), z=NormalDist().inv_cdf(0.5 + level / 2.0))


def coverage_interval(hits: np.ndarray, scenarios: np.ndarray | None = None,
                      level: float = WILSON_LEVEL) -> tuple[float, float]:
    """The interval of the share of ``hits`` (1/0 per target) that respects the targets'
    clustering: targets of one scenario share its scene (its leaders, its traffic), so
    they are not independent and a binomial (Wilson) interval over targets is too narrow.

    A percentile bootstrap that resamples whole ``scenarios`` (the labels; None = one
    scenario), from the declared stream ``default_rng(BOOTSTRAP_SEED)`` (the same inputs,
    the same ends), joined with the Wilson interval over targets: with few scenarios the
    bootstrap alone is too narrow, and with one it has no spread at all, so the interval
    is never narrower than the independent-targets one."""
    hits = np.asarray(hits, dtype=float)
    lo, hi = wilson(float(hits.sum()), float(hits.size), level)
    if scenarios is None or hits.size == 0:
        return lo, hi
    _, cluster = np.unique(np.asarray(scenarios), return_inverse=True)
    m = int(cluster.max()) + 1
    if m < 2:
        return lo, hi
    k = np.bincount(cluster, weights=hits, minlength=m)
    n = np.bincount(cluster, minlength=m).astype(float)
    draw = np.random.default_rng(BOOTSTRAP_SEED).integers(0, m, size=(BOOTSTRAP_RESAMPLES, m))
    p = k[draw].sum(axis=1) / n[draw].sum(axis=1)
    b_lo, b_hi = np.quantile(p, [(1.0 - level) / 2.0, (1.0 + level) / 2.0])
    return float(min(lo, b_lo)), float(max(hi, b_hi))


def target_records(x: np.ndarray, y: np.ndarray, v: np.ndarray, rec: dict[str, np.ndarray],
                   checkpoints: Sequence[tuple[str, int]], targets: Sequence[int],
                   level: float = LEVEL) -> list[dict[str, Any]]:
    """One record per target: the K-sample metrics at each checkpoint (label, index into
    the horizon's steps 1..H, i.e. row index + 1 of the (H + 1, n) arrays).

    ``x``, ``y``, ``v``: (K, H + 1, n) what SUMO showed in each sample; ``rec``: the
    recording (``s``, ``d``, ``v`` as (H + 1, n)). K = 1 (a deterministic model) gives the
    errors with NaN spread metrics."""
    x, y, v = (np.asarray(a, dtype=float) for a in (x, y, v))
    K = x.shape[0]
    s, d, vr = rec["s"], rec["d"], rec["v"]
    ade, fde = ade_fde(x, y, s, d)
    mx, my = x.mean(axis=0), y.mean(axis=0)
    out: list[dict[str, Any]] = []
    spread = K > 1
    for j, vid in enumerate(targets):
        r: dict[str, Any] = {"vehicle_id": int(vid), "K": K,
                             "min_ade": float(np.nanmin(ade[:, j])) if np.isfinite(ade[:, j]).any() else np.nan,
                             "min_fde": float(np.nanmin(fde[:, j])) if np.isfinite(fde[:, j]).any() else np.nan,
                             "mean_ade": float(np.nanmean(ade[:, j])),
                             "mean_fde": float(np.nanmean(fde[:, j]))}
        for label, step in checkpoints:
            i = step + 1  # row of the (H + 1, n) arrays
            r[f"mean_error_{label}"] = float(np.hypot(mx[i, j] - s[i, j], my[i, j] - d[i, j]))
            if spread:
                xs, vs = x[:, i, j], v[:, i, j]
                r[f"cover_s_{label}"] = float(covered(xs, s[i, j], level))
                r[f"cover_v_{label}"] = float(covered(vs, vr[i, j], level))
                r[f"gcover_s_{label}"] = float(gaussian_covered(xs, s[i, j], SD_FLOOR_S, level))
                r[f"nll_s_{label}"] = float(nll(xs, s[i, j], SD_FLOOR_S))
                r[f"nll_v_{label}"] = float(nll(vs, vr[i, j], SD_FLOOR_V))
                r[f"sd_s_{label}"] = float(xs.std(ddof=1))
            else:
                for key in ("cover_s", "cover_v", "gcover_s", "nll_s", "nll_v", "sd_s"):
                    r[f"{key}_{label}"] = np.nan
        out.append(r)
    return out


# --------------------------------------------------------------------------- running
@dataclass
class SampleRuns:
    """K closed loops of one model on one selection: ``x``, ``y``, ``v`` (K, H + 1, n) as
    SUMO showed them, the recording ``rec`` and the selection."""

    x: np.ndarray
    y: np.ndarray
    v: np.ndarray
    rec: dict[str, np.ndarray]
    selection: Any
    time_s: list[float]
    #: the others' types the K loops drove with (None: replayed), for a point run of the
    #: same selection to reuse (``predict(prepared_others=...)``: one estimate of each driver)
    others_types: Any = None

    @property
    def K(self) -> int:
        return int(self.x.shape[0])


def _loops(scenario: Any, sel: Any, ctrls: Sequence[Any], seed: int, others: str,
           types: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The closed loop of every controller in turn (one libsumo run each); stacked states."""
    from sumo_pf.evaluation.closed_loop import simulate

    xs, ys, vs = [], [], []
    for c in ctrls:
        sim = simulate(scenario, sel, c, seed, others, types, fcd_output=False, progress=False)
        xs.append(sim.states["x"])
        ys.append(sim.states["y"])
        vs.append(sim.states["v"])
    return np.stack(xs), np.stack(ys), np.stack(vs)


def run_samples(scenario: Any, model: str | Any, K: int, t0: float | None = None,
                horizon: float = 5.0, history: float = 3.0, targets: int | str = 20,
                seed: int = 0, others: str = "replay", others_preset: str = "default",
                target_ids: list[int] | None = None,
                model_options: dict[str, Any] | None = None,
                isolate: bool | None = None) -> SampleRuns:
    """K closed loops of ``model`` (one that can sample) from one estimate on the
    history window: the same t0, targets and others as :func:`predict` with the same
    arguments, and sample 0 equal to ``predict(..., sample=True)`` bit for bit."""
    from sumo_pf.evaluation import metrics, others as others_mod
    from sumo_pf.evaluation.controllers import make
    from sumo_pf.evaluation.targets import choose
    from sumo_pf.sumo.isolation import run_isolated, should_isolate
    from sumo_pf.sumo.window import data_off_network

    if int(K) < 1:
        raise InputError(f"--samples must be at least 1, not {K}")
    others_mod.check(others, others_preset)
    tracks = scenario.tracks
    ctrl = make(model, sample=True, **(model_options or {})) if isinstance(model, str) else model
    if not can_sample(ctrl):
        raise InputError(f"--samples: model {getattr(ctrl, 'name', model)} cannot draw samples "
                         "(it has no redraw(rng); its prediction is deterministic)")
    sel = choose(tracks, history, horizon, targets, seed, t0=t0, target_ids=target_ids)
    h0, h1 = sel.history_frames
    history_tracks = tracks.window(h0, h1)
    ctrl.prepare(history_tracks, list(sel.targets), np.random.default_rng([int(seed), 1]))
    ctrls = [ctrl] + [ctrl.redraw(sample_rng(seed, k)) for k in range(1, int(K))]
    types = None
    if others == "idm":
        n_p = int((model_options or {}).get("n_particles", 500))
        types = others_mod.others_types(tracks, history_tracks, sel, others_preset, seed, n_p)
    args = (scenario, sel, ctrls, seed, others, types)
    if should_isolate(isolate):
        net = scenario.network
        x, y, v = run_isolated(_loops, *args, diagnose=lambda: data_off_network(tracks, net))
    else:
        x, y, v = _loops(*args)
    dt = float(tracks.dt)
    return SampleRuns(x=x, y=y, v=v, rec=metrics.recorded(tracks, sel), selection=sel,
                      time_s=[round((k + 1) * dt, 10) for k in range(sel.horizon_steps)],
                      others_types=types)


# --------------------------------------------------------------------------- summary
def summary(records: Sequence[dict[str, Any]], checkpoints: Sequence[str]) -> dict[str, Any]:
    """Pooled K-sample metrics over ``records`` (one per target): the mean prediction's
    RMSE and the mean minADE / minFDE / NLL per checkpoint, and each coverage with its
    :func:`coverage_interval` (clustered by the records' ``scenario``). For metrics.json
    and the report's table."""
    out: dict[str, Any] = {"targets": len(records)}
    if not records:
        return out
    K = int(records[0]["K"])
    out["K"] = K
    level = rank_interval(K)[2]
    out["interval_level"] = level if np.isfinite(level) else None
    col = lambda key: np.array([r.get(key, np.nan) for r in records], dtype=float)  # noqa: E731
    # the clusters of the coverage intervals: a benchmark's records name their scenario,
    # a run's (one scenario) do not
    scenes = (np.array([str(r["scenario"]) for r in records])
              if all("scenario" in r for r in records) else None)
    for key in ("min_ade", "min_fde", "mean_ade", "mean_fde"):
        out[key] = _nanmean(col(key))
    for c in checkpoints:
        e = col(f"mean_error_{c}")
        ok = np.isfinite(e)
        out[f"rmse_mean_{c}"] = float(np.sqrt(np.mean(e[ok] ** 2))) if ok.any() else None
        for key in ("nll_s", "nll_v", "sd_s"):
            out[f"{key}_{c}"] = _nanmean(col(f"{key}_{c}"))
        for key in ("cover_s", "cover_v", "gcover_s"):
            f = col(f"{key}_{c}")
            ok = np.isfinite(f)
            f = f[ok]
            if f.size:
                where = None if scenes is None else scenes[ok]
                lo, hi = coverage_interval(f, where)
                out[f"{key}_{c}"] = {"coverage": float(f.mean()), "n": int(f.size),
                                     "scenarios": 1 if where is None else len(set(where.tolist())),
                                     "interval": [lo, hi]}
            else:
                out[f"{key}_{c}"] = None
    return out


def summary_json(runs: SampleRuns, checkpoints: Sequence[tuple[str, int]]) -> dict[str, Any]:
    """metrics.json's "samples" of ``sumo-pf run --samples K``: the pooled :func:`summary`,
    the settings behind it, and the per-target records (NaN as null)."""
    recs = target_records(runs.x, runs.y, runs.v, runs.rec, checkpoints, runs.selection.targets)
    labels = [c for c, _ in checkpoints]
    out = {"checkpoints": labels, **summary(recs, labels),
           "streams": "sample 0: default_rng([seed, 1]) after the filter's seed (as --sample); "
                      "sample k >= 1: default_rng([seed, 3, k])",
           "sd_floor_s_m": SD_FLOOR_S, "sd_floor_v_mps": SD_FLOOR_V,
           "interval_level_of_coverage": WILSON_LEVEL, "coverage_interval": INTERVAL_METHOD,
           "per_target": [{k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                           for k, v in r.items()} for r in recs]}
    return out


def _nanmean(a: np.ndarray) -> float | None:
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else None


def table(records: Sequence[dict[str, Any]]) -> "Any":
    """The K-sample table: one row per dataset and model (records of the main history),
    with the flattened :func:`summary` (coverage, its interval's ends and n per checkpoint)
    and the mean prediction's RMSE at the horizon divided by constant speed's."""
    import pandas as pd

    if not records:
        return pd.DataFrame()
    df = pd.DataFrame(list(records))
    cps = [c[len("mean_error_"):] for c in df.columns if c.startswith("mean_error_")]
    rows = []
    for (ds, model), g in df.groupby(["dataset", "model"], sort=False):
        s = summary(g.to_dict("records"), cps)
        row: dict[str, Any] = {"dataset": ds, "model": model, "K": s["K"],
                               "targets": s["targets"],
                               "interval_level": s["interval_level"]}
        for key, val in s.items():
            if key in row or key == "targets":
                continue
            if isinstance(val, dict):
                row[key] = val["coverage"]
                row[f"{key}_lo"], row[f"{key}_hi"] = val["interval"]
                row[f"{key}_n"] = val["n"]
            else:
                row[key] = np.nan if val is None else val
        rows.append(row)
    out = pd.DataFrame(rows)
    last = f"rmse_mean_{cps[-1]}"
    key = lambda ds, model: (ds, model.partition("@")[2])  # noqa: E731 (condition suffix)
    base = {key(r.dataset, r.model): getattr(r, last) for r in out.itertuples()
            if r.model.partition("@")[0] == "const-speed"}
    out[f"{last}_vs_cs"] = [row[last] / base.get(key(row["dataset"], row["model"]), np.nan)
                            for _, row in out.iterrows()]
    return out
