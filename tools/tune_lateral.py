"""Choose the lateral models' settings on DEVELOPMENT data only (a synthetic generator).

The development I-80 pairs have no lateral positions, and SUMO's LC2013 in ``sumo-pf
synth`` changes lanes in one step and rarely (2 changes in 120 s of a 5-lane road), so the
settings of :mod:`sumo_pf.models.lateral` are chosen on episodes drawn by
:func:`episodes`, a lateral generator written here with declared assumptions (seeds from
:data:`sumo_pf.data.split.DEVELOPMENT_SYNTHETIC_SEEDS`):

* a 4-lane road of 3.66 m lanes; each episode is one vehicle over 3 s of history + 5 s of
  horizon at 0.1 s, longitudinal speed U(10, 30) m/s;
* lane changes arrive at rate 1/60 per second per vehicle (:data:`RATE`, declared: about
  one change a minute), so an 8 s episode overlaps a change with probability ~0.2; a
  change lasts U(3, 6) s (:data:`DURATION`, declared: lane changes are usually reported to
  last a few seconds) and follows a cosine profile between the two lane centres, to a lane
  that exists;
* around the lane centre the driver wanders (Ornstein-Uhlenbeck, std 0.15 m, time
  constant 3 s), and the recorded d carries Gaussian noise of 0.05 m (a smoothed
  trajectory, as CommonRoad's and re-extracted NGSIM's are).

This is the generator's assumption, not a measurement: the settings fit it, and the
US-101 scenes (evaluation data) only report how they do on real drivers.

Protocol (open loop, lateral only: the lateral models do not depend on the longitudinal
model): the model is prepared on the history and integrated over the horizon
(d' = d + vy dt, with the road bound); the lateral error at 5 s against the recorded d is
pooled as an RMSE over all episodes, and over the episodes with a change; lane-change
precision / recall as in :func:`sumo_pf.evaluation.metrics.lane_changes`. Rule: within
each model the setting with the lowest pooled 5 s lateral RMSE over all episodes wins
(with the paired 90 % bootstrap interval of its difference to "none", 2,000 resamples over
episodes, seed 0).

  OMP_NUM_THREADS=1 python tools/tune_lateral.py --seeds 0,1,2 --episodes 1500 \\
      --out tools/tune_lateral.txt --force
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import itertools
import sys
import time
from types import SimpleNamespace
from typing import Any

import numpy as np
import pandas as pd

from sumo_pf.atomic import atomic_file
from sumo_pf.data import split
from sumo_pf.data.tracks import lane_road
from sumo_pf.evaluation.controllers import IDM_LATERAL
from sumo_pf.evaluation.metrics import lane_changes, precision_recall
from sumo_pf.models.lateral import (CONST_DEFAULTS, INTENT_DEFAULTS, ConstLateral, CosineLateral,
                                    IntentLateral, RoadLanes)

#: s, range of the lane-change durations (declared)
DURATION = (3.0, 6.0)
#: lane changes per second per vehicle (declared)
RATE = 1.0 / 60.0
HISTORY, HORIZON, DT = 3.0, 5.0, 0.1
N_LANES, LANE_W = 4, 3.6576
WANDER_STD, WANDER_TAU, NOISE = 0.15, 3.0, 0.05
#: episodes per batch (one "window" of targets prepared together)
BATCH = 50


def episodes(seed: int, n: int) -> list[dict[str, Any]]:
    """``n`` episodes in batches of :data:`BATCH`, as the arrays :func:`run_model` needs."""
    rng = np.random.default_rng([seed, 7])
    road = lane_road([(i, -(N_LANES - i) * LANE_W, -(N_LANES - 1 - i) * LANE_W)
                      for i in range(N_LANES)], -1e4, 1e4)
    lanes = RoadLanes.from_road(road)
    centre = 0.5 * (lanes.d_right + lanes.d_left)
    h, H = int(round(HISTORY / DT)), int(round(HORIZON / DT))
    n_f = h + H + 1
    t = np.arange(n_f) * DT
    out = []
    for b0 in range(0, n, BATCH):
        m = min(BATCH, n - b0)
        lane0 = rng.integers(0, N_LANES, m)
        d_true = np.tile(centre[lane0], (n_f, 1))
        # changes: one may start in [-6, 8] s relative to the episode (rate x span)
        span = DURATION[1] + t[-1]
        has = rng.random(m) < RATE * span
        t_s = rng.uniform(-DURATION[1], t[-1], m)
        T = rng.uniform(*DURATION, m)
        direction = np.where(rng.random(m) < 0.5, 1, -1)
        direction = np.where(lane0 + direction >= N_LANES, -1, direction)
        direction = np.where(lane0 + direction < 0, 1, direction)
        w = np.clip((t[:, None] - t_s) / T, 0.0, 1.0)
        move = np.where(has, direction * LANE_W, 0.0) * 0.5 * (1.0 - np.cos(np.pi * w))
        d_true = d_true + move
        ou = np.empty((n_f, m))
        ou[0] = rng.normal(0.0, WANDER_STD, m)
        phi = np.exp(-DT / WANDER_TAU)
        for k in range(1, n_f):
            ou[k] = phi * ou[k - 1] + np.sqrt(1 - phi * phi) * WANDER_STD * rng.standard_normal(m)
        d_obs = d_true + ou + rng.normal(0.0, NOISE, (n_f, m))
        v = rng.uniform(10.0, 30.0, m)
        s = 100.0 + v * t[:, None]
        ids = np.arange(b0, b0 + m, dtype=np.int64)
        frames = np.arange(n_f)
        hist_df = pd.DataFrame({"vehicle_id": np.repeat(ids, h + 1), "frame": np.tile(frames[:h + 1], m),
                                "s": s[:h + 1].T.ravel(), "d": d_obs[:h + 1].T.ravel()})
        hist = SimpleNamespace(df=hist_df, dt=DT, road=road)
        width = np.full(m, 1.8)
        lo, hi = lanes.span(s[h:].ravel())
        lane_rec = lanes.lane_of(s[h:], d_obs[h:])
        out.append({"ids": ids, "d": d_obs, "s": s, "hist": hist, "h": h, "H": H, "dt": DT,
                    "d_min": lo.reshape(H + 1, -1) + 0.5 * width,
                    "d_max": hi.reshape(H + 1, -1) - 0.5 * width, "s_c": s[h:], "lanes": lanes,
                    "lane_rec": lane_rec,
                    "changed": has & (t_s < t[-1]) & (t_s + T > 0.0)})
    return out


def run_model(make: Any, wins: list[dict[str, Any]]) -> dict[str, Any]:
    """Open-loop lateral prediction of every window's targets; per target: lateral error at
    the horizon's end, recorded change flag, and the lane-change counts summed."""
    errs, changed = [], []
    counts = {"targets": 0, "recorded": 0, "predicted": 0, "true_positive": 0, "end_lane_correct": 0}
    for w in wins:
        h, H, dt = w["h"], w["H"], w["dt"]
        model = make()
        d_sim = np.empty((H + 1, len(w["ids"])))
        d_sim[0] = w["d"][h]
        if model is not None:
            model.prepare(w["hist"], w["ids"])
        for k in range(H):
            d = d_sim[k]
            if model is None:
                d_sim[k + 1] = d
                continue
            inp = SimpleNamespace(d=d, s=w["s"][h + k], dt=dt, d_min=w["d_min"][k],
                                  d_max=w["d_max"][k])
            d_sim[k + 1] = d + model.speeds(inp) * dt
        errs.append(d_sim[-1] - w["d"][-1])
        c = lane_changes(w["lanes"].lane_of(w["s_c"], d_sim), w["lane_rec"])
        for key in counts:
            counts[key] += c[key]
        changed.append(w["changed"])
    return {"err": np.concatenate(errs), "changed": np.concatenate(changed), "counts": counts}


def candidates() -> dict[str, Any]:
    """"none" (keep the t0 offset), ConstLateral windows, and an IntentLateral grid."""
    out: dict[str, Any] = {"none": lambda: None}
    for w in (0.5, 1.0, 2.0, 3.0):
        out[f"const window={w:g}"] = lambda w=w: ConstLateral(window=w)
    for thr, u, win, sk, mg in itertools.product((0.5, 0.8, 0.95), (0.6, 1.0), (0.5, 1.0),
                                                  (0.1, 0.2), (0.3, 0.6)):
        out[f"intent threshold={thr:g} u={u:g} window={win:g} s_keep={sk:g} margin={mg:g}"] = (
            lambda thr=thr, u=u, win=win, sk=sk, mg=mg: IntentLateral(
                threshold=thr, u=u, window=win, s_keep=sk, margin=mg))
    # intent-cos has intent's settings (its own are declared); reported, not tuned here
    out["intent-cos (intent's shipped settings)"] = lambda: CosineLateral()
    return out


def bootstrap_diff(a: np.ndarray, b: np.ndarray, n: int = 2000, seed: int = 0) -> tuple[float, float]:
    """90 % bootstrap interval of RMSE(a) - RMSE(b), resampling targets (paired)."""
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(a), (n, len(a)))
    d = np.sqrt(np.mean(a[idx] ** 2, axis=1)) - np.sqrt(np.mean(b[idx] ** 2, axis=1))
    return float(np.quantile(d, 0.05)), float(np.quantile(d, 0.95))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--episodes", type=int, default=2000, help="episodes per seed")
    ap.add_argument("--out", default=None)
    ap.add_argument("--force", action="store_true")
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    bad = [s for s in seeds if s not in split.DEVELOPMENT_SYNTHETIC_SEEDS]
    if bad:
        print(f"tune_lateral: seeds {bad} are not development seeds", file=sys.stderr)
        return 2
    t_start = time.process_time()
    data = [episodes(seed, args.episodes) for seed in seeds]
    res = {}
    for name, make in candidates().items():
        parts = [run_model(make, w) for w in data]
        counts = {k: sum(p["counts"][k] for p in parts) for k in parts[0]["counts"]}
        res[name] = {"err": np.concatenate([p["err"] for p in parts]),
                     "changed": np.concatenate([p["changed"] for p in parts]), "counts": counts}
    base = res["none"]["err"]
    rows = []
    for name, r in res.items():
        e, ch = r["err"], r["changed"]
        prec, rec = precision_recall(r["counts"])
        lo, hi = bootstrap_diff(e, base) if name != "none" else (np.nan, np.nan)
        rows.append({"candidate": name, "rmse_lat_5s": float(np.sqrt(np.mean(e ** 2))),
                     "rmse_lat_5s_changers": float(np.sqrt(np.mean(e[ch] ** 2))) if ch.any() else np.nan,
                     "diff_to_none": float(np.sqrt(np.mean(e ** 2)) - np.sqrt(np.mean(base ** 2))),
                     "diff_lo": lo, "diff_hi": hi, "precision": prec, "recall": rec,
                     "end_lane_correct": r["counts"]["end_lane_correct"] / max(1, r["counts"]["targets"])})
    t = pd.DataFrame(rows)
    best = {}
    for family in ("const", "intent"):
        g = t[t["candidate"].str.startswith(family + " ")]
        best[family] = g.loc[g["rmse_lat_5s"].idxmin(), "candidate"]
    n_targets = len(base)
    n_changers = int(res["none"]["changed"].sum())
    lines = [
        "# tools/tune_lateral.py: lateral models' settings on development data",
        f"command: python tools/tune_lateral.py --seeds {args.seeds} --episodes {args.episodes}",
        f"Inputs: tools/tune_lateral.py:episodes(seed, {args.episodes}) for seed in {seeds} "
        f"(development seeds): changes at {RATE:.4f}/s lasting U{DURATION} s, wander "
        f"OU(std {WANDER_STD} m, tau {WANDER_TAU} s), noise {NOISE} m; no recorded data read.",
        f"episodes: {n_targets}; overlapping a lane change: {n_changers}; lane changes "
        f"(lane index) in the horizon: {res['none']['counts']['recorded']}",
        f"shipped: const {CONST_DEFAULTS}; intent {INTENT_DEFAULTS}",
        f"the IDM models' default lateral model: {IDM_LATERAL} (IDM_LATERAL, chosen on whole "
        "development scenes with lane changes by tools/tune_lateral_scene.py; this table "
        "chooses each model's settings only, not which model is the default)",
        f"best const: {best['const']}",
        f"best intent: {best['intent']}",
        f"CPU time {time.process_time() - t_start:.0f} s",
        "",
        "| candidate | lateral RMSE 5 s (m) | changers only (m) | diff to none (m) | 90 % interval | LC precision | LC recall | end lane correct |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['candidate']} | {r['rmse_lat_5s']:.3f} | {r['rmse_lat_5s_changers']:.3f} | "
                     f"{r['diff_to_none']:+.3f} | [{r['diff_lo']:+.3f}, {r['diff_hi']:+.3f}] | "
                     f"{r['precision']:.2f} | {r['recall']:.2f} | {r['end_lane_correct']:.3f} |")
    text = "\n".join(lines) + "\n"
    if args.out:
        if os.path.exists(args.out) and not args.force:
            print(f"tune_lateral: {args.out} exists (use --force)", file=sys.stderr)
            return 2
        with atomic_file(args.out, force=True) as tmp:
            tmp.write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
