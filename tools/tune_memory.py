"""Choose whether driver memory (AR(1) acceleration noise, ``noise="ar1"``) becomes the
recommended default, on DEVELOPMENT data only, re-runnably.

Protocol (closed-loop prediction of a follower behind its recorded leader, the
benchmark's 3 s history / 5 s horizon): every development pair file the I-80 manifest
lists (17:00-17:30, :mod:`sumo_pf.data.split`; no evaluation file is read) is cut into
windows with t0 every ``--stride`` s; the filter estimates the follower on the 3 s up to
t0 (all windows of all pairs in one call, one driver each), and the follower is then
driven for 5 s from its observed state at t0 behind the recorded leader by the
closed-loop controller itself (:class:`sumo_pf.models.controllers.IDMController` with the
posterior mean and, for ar1, :func:`sumo_pf.evaluation.controllers.driver_memory`;
ballistic steps of :func:`sumo_pf.models.idm.step`, the leader's frame k seen during step
k -> k+1, as in SUMO). Constant speed from the same state is the reference. Error = the
follower's position error, pooled as a root-mean-square over windows and the 50 horizon
steps; bins by the recorded speed change over the horizon (steady |dv| < 1 m/s,
accelerating dv >= 1, braking dv <= -1), as the benchmark bins its targets.

Several filter seeds; intervals are 90 % percentile bootstraps over PAIRS (2,000
resamples, seed 0; a pair's windows share its driver, so the pair is the unit) of the
seed-averaged pooled RMSE, its ratio to constant speed, and the paired difference
ar1 - iid. Rule (declared before the run): ar1 becomes the default if its difference to
iid has a 90 % interval wholly below 0 in every bin, or overall while the steady bin's
mean difference is not above 0; otherwise iid stays and ar1 remains an option.

Second part, synthetic drivers of the AR(1) law (:func:`sumo_pf.estimation.pf.model.
simulate_ar1`, generator seeds 0..K-1 from the declared development synthetic seeds)
behind recorded development leaders, known rho ~ U(0, 0.99): the coverage of rho's
reported 90 % interval and its mean width, from 3 s and from 30 s of data.

  OMP_NUM_THREADS=1 python tools/tune_memory.py --pairs ../shared/data/cf_pairs/i80_teryzh \\
      --seeds 0,1,2 --out tools/tune_memory.txt --force
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import sys
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from sumo_pf.atomic import write_text
from sumo_pf.data import split
from sumo_pf.data.pairs import Pair
from sumo_pf.errors import InputError
from sumo_pf.estimation.config import FilterConfig, default_config
from sumo_pf.models import idm

HISTORY_S = 3.0
HORIZON_S = 5.0
BINS: tuple[str, ...] = ("steady", "accelerating", "braking", "all")
MODELS: tuple[str, ...] = ("const-speed", "iid", "ar1")


def configs() -> dict[str, FilterConfig]:
    """The incumbent (the shipped default) and the candidate (the same with AR(1) noise)."""
    return {"iid": default_config(noise="iid"), "ar1": default_config(noise="ar1")}


def windows(pairs: Sequence[Pair], stride_s: float) -> dict[str, np.ndarray]:
    """Every (pair, t0) window: (W, H+1+F) arrays of follower s, v and leader back, v,
    the pair index of each window, and the bin of each (by the recorded dv over the horizon)."""
    dt = pairs[0].dt
    h, f, st = int(round(HISTORY_S / dt)), int(round(HORIZON_S / dt)), int(round(stride_s / dt))
    out: dict[str, list] = {k: [] for k in ("s", "v", "lb", "lv", "ll", "ls", "pair")}
    for k, p in enumerate(pairs):
        if abs(p.dt - dt) > 1e-9:
            raise InputError(f"pair {p.name} has dt {p.dt}, not {dt}")
        for t0 in range(h, p.n - f, st):
            sl = slice(t0 - h, t0 + f + 1)
            out["s"].append(p.s_f[sl])
            out["v"].append(p.v_f[sl])
            out["ls"].append(p.s_l[sl])
            out["lv"].append(p.v_l[sl])
            out["ll"].append(p.leader_length[sl])
            out["pair"].append(k)
    arr = {k: np.asarray(v) for k, v in out.items()}
    arr["lb"] = arr["ls"] - arr["ll"]
    dv = arr["v"][:, h + f] - arr["v"][:, h]
    arr["bin"] = np.where(np.abs(dv) < 1.0, 0, np.where(dv > 0, 1, 2))
    arr["h"], arr["f"], arr["dt"] = np.array(h), np.array(f), np.array(dt)
    return arr


#: the first commanded acceleration of every window, per model and seed (closed_loop)
FIRST: dict[str, list[np.ndarray]] = {}


def closed_loop(ctrl: object, w: dict[str, np.ndarray], name: str = "") -> np.ndarray:
    """(W, F) position error of the controller's follower over the horizon (the closed
    loop's ControlInput, the leader as recorded, SUMO's ballistic step); the first
    commanded accelerations go to :data:`FIRST` under ``name``."""
    from sumo_pf.models.controllers import ControlInput

    h, f, dt = int(w["h"]), int(w["f"]), float(w["dt"])
    W = w["s"].shape[0]
    s, v = w["s"][:, h].copy(), w["v"][:, h].copy()
    a_prev = np.zeros(W)
    err = np.empty((W, f))
    zeros = np.zeros(W)
    for k in range(f):
        gap = w["lb"][:, h + k] - s
        inp = ControlInput(ids=np.arange(W, dtype=np.int64), v=v, gap=gap, v_lead=w["lv"][:, h + k],
                           a=a_prev, s=s, d=zeros, lane=zeros.astype(np.int64), length=zeros + 5.0,
                           dt=dt, step=k)
        a = np.asarray(ctrl.accelerations(inp), dtype=float)
        if k == 0 and name:
            FIRST.setdefault(name, []).append(a.copy())
        s, v = idm.step(s, v, a, dt)
        a_prev = a
        err[:, k] = s - w["s"][:, h + k + 1]
    return err


def predict(w: dict[str, np.ndarray], name: str, config: FilterConfig | None, seed: int) -> np.ndarray:
    """(W, F) errors of one model: constant speed, or the filter's posterior mean."""
    from sumo_pf.estimation.pf.estimate import estimate_observations
    from sumo_pf.estimation.pf.observations import from_arrays
    from sumo_pf.evaluation.controllers import driver_memory
    from sumo_pf.models.controllers import ConstSpeed, IDMController, stack_params

    W = w["s"].shape[0]
    if config is None:
        return closed_loop(ConstSpeed(), w)
    h = int(w["h"])
    sl = slice(0, h + 1)
    obs = from_arrays(w["s"][:, sl], w["v"][:, sl], float(w["dt"]), lead_s=w["ls"][:, sl],
                      lead_v=w["lv"][:, sl], lead_length=w["ll"][:, sl])
    est = estimate_observations(obs, config=config, seed=seed)
    ids = est.vehicle_ids.tolist()
    if not est.has_posterior.all():
        raise RuntimeError(f"{name}: {int((~est.has_posterior).sum())} windows without a posterior")
    ctrl = IDMController()
    ctrl.ids = np.arange(W)
    ctrl.params = stack_params([est.params_for(v) for v in ids])
    if est.has_memory:
        resid, rho = driver_memory(est, ids, [], {}, np.random.default_rng(0))
        ctrl.set_memory(resid, rho)
    return closed_loop(ctrl, w, name)


def pooled(err: np.ndarray, pair: np.ndarray, sel: np.ndarray, n_pairs: int) -> tuple[np.ndarray, np.ndarray]:
    """Per pair: the sum of squared errors and the count of the windows in ``sel`` (what a
    pooled RMSE over any resample of pairs is made of)."""
    sq = np.bincount(pair[sel], weights=(err[sel] ** 2).sum(axis=1), minlength=n_pairs)
    n = np.bincount(pair[sel], minlength=n_pairs) * err.shape[1]
    return sq, n.astype(float)


def bootstrap(sq: dict[str, np.ndarray], n: np.ndarray, n_boot: int = 2000, seed: int = 0
              ) -> dict[str, np.ndarray]:
    """(n_boot,) pooled RMSE per model over resamples of pairs (one resample for all)."""
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(n), size=(n_boot, len(n)))
    return {m: np.sqrt(x[idx].sum(axis=1) / np.maximum(n[idx].sum(axis=1), 1.0)) for m, x in sq.items()}


def interval(x: np.ndarray) -> tuple[float, float]:
    return float(np.quantile(x, 0.05)), float(np.quantile(x, 0.95))


def dev_table(w: dict[str, np.ndarray], errs: dict[str, list[np.ndarray]], n_pairs: int) -> tuple[list[str], dict]:
    """Rows per bin: pooled RMSE per model (seed-averaged squared errors), ratios to
    constant speed and ar1 - iid, with bootstrap intervals; the per-seed values."""
    lines = ["| bin | windows (pairs) | const-speed (m) | iid (m) | ar1 (m) | iid / const | ar1 / const "
             "[90 %] | ar1 - iid (m) [90 %] | ar1 - iid per seed |", "|---|---|---|---|---|---|---|---|---|"]
    verdict = {}
    for b, name in enumerate(BINS):
        sel = np.ones(len(w["bin"]), bool) if name == "all" else w["bin"] == b
        if not sel.any():
            lines.append(f"| {name} | 0 | - | - | - | - | - | - | - |")
            continue
        sq, n = {}, None
        per_seed = []
        for m in MODELS:
            parts = [pooled(e, w["pair"], sel, n_pairs) for e in errs[m]]
            sq[m] = np.mean([p[0] for p in parts], axis=0)
            n = parts[0][1]
        for ei, ea in zip(errs["iid"], errs["ar1"]):
            ri = np.sqrt((ei[sel] ** 2).mean())
            ra = np.sqrt((ea[sel] ** 2).mean())
            per_seed.append(ra - ri)
        point = {m: float(np.sqrt(sq[m].sum() / n.sum())) for m in MODELS}
        bs = bootstrap(sq, n)
        r_lo, r_hi = interval(bs["ar1"] / bs["const-speed"])
        d_lo, d_hi = interval(bs["ar1"] - bs["iid"])
        d = point["ar1"] - point["iid"]
        verdict[name] = (d, d_lo, d_hi)
        lines.append(
            f"| {name} | {int(sel.sum())} ({int((np.bincount(w['pair'][sel], minlength=n_pairs) > 0).sum())}) | "
            f"{point['const-speed']:.3f} | {point['iid']:.3f} | {point['ar1']:.3f} | "
            f"{point['iid'] / point['const-speed']:.3f} | {point['ar1'] / point['const-speed']:.3f} "
            f"[{r_lo:.3f}, {r_hi:.3f}] | {d:+.3f} [{d_lo:+.3f}, {d_hi:+.3f}] | "
            f"{' / '.join(f'{x:+.3f}' for x in per_seed)} |")
    return lines, verdict


def first_command_lines(w: dict[str, np.ndarray]) -> list[str]:
    """Correlation of each model's first commanded acceleration with the driver's
    recorded mean acceleration over the last second of history (speed change / 1 s), per
    bin, averaged over seeds: does the prediction start where the driver is going?"""
    h, dt = int(w["h"]), float(w["dt"])
    m = int(round(1.0 / dt))
    a_last = (w["v"][:, h] - w["v"][:, h - m]) / (m * dt)
    out = ["| model | " + " | ".join(BINS) + " |", "|---|" + "---|" * len(BINS)]
    for name, runs in FIRST.items():
        cells = []
        for b, bn in enumerate(BINS):
            sel = np.ones(len(a_last), bool) if bn == "all" else w["bin"] == b
            cells.append(f"{np.mean([np.corrcoef(a[sel], a_last[sel])[0, 1] for a in runs]):+.2f}")
        out.append(f"| {name} | " + " | ".join(cells) + " |")
    return out


def choose(verdict: dict[str, tuple[float, float, float]]) -> tuple[str, str]:
    """The rule of the module doc -> (chosen noise, why)."""
    every = all(verdict[b][2] < 0.0 for b in BINS if b != "all" and b in verdict)
    overall = "all" in verdict and verdict["all"][2] < 0.0
    steady_ok = "steady" not in verdict or verdict["steady"][0] <= 0.0
    if every:
        return "ar1", "its difference to iid is below 0 (90 % interval) in every bin"
    if overall and steady_ok:
        return "ar1", "its overall difference to iid is below 0 (90 % interval) and it does not lose the steady bin"
    return "iid", "ar1 is not better beyond the interval overall with the steady bin kept, nor in every bin"


def synthetic(pairs: Sequence[Pair], n_drivers: int, config: FilterConfig, seed: int) -> list[str]:
    """Coverage of rho's 90 % interval on AR(1) drivers of known rho (module doc)."""
    from sumo_pf.estimation.pf.estimate import estimate_observations
    from sumo_pf.estimation.pf.model import simulate_ar1
    from sumo_pf.estimation.pf.observations import from_arrays

    dt = pairs[0].dt
    T = int(round(30.0 / dt)) + 1
    usable = [p for p in pairs if p.n >= T]
    seeds = list(split.DEVELOPMENT_SYNTHETIC_SEEDS)[:n_drivers]
    rows = {"3 s": [], "30 s": []}
    lb, lv, s0, v0, prm, sig, rho = [], [], [], [], [], [], []
    for k, g in enumerate(seeds):
        rng = np.random.default_rng(g)
        p = usable[k % len(usable)]
        lb.append(p.s_l[:T] - p.leader_length[:T])
        lv.append(p.v_l[:T])
        s0.append(p.s_f[0])
        v0.append(p.v_f[0])
        prm.append((rng.uniform(p.v_f[:10].mean() + 2, p.v_f[:10].mean() + 8), rng.uniform(0.8, 2.0),
                    rng.uniform(1.0, 4.0)))
        sig.append(rng.uniform(0.2, 0.8))
        rho.append(rng.uniform(0.0, 0.99))
    prm_a = np.asarray(prm)
    params = idm.IDMParams(v_des=prm_a[:, 0], tau=prm_a[:, 1], d_min=prm_a[:, 2],
                           a_max=config.fixed_values["a_max"], b_pref=config.fixed_values["b_pref"])
    gen = np.random.default_rng(seeds[0] + 1000)
    s, v, _ = simulate_ar1(np.asarray(lb), np.asarray(lv), np.asarray(s0), np.asarray(v0), params,
                           np.asarray(sig), np.asarray(rho), dt, gen)
    s_obs = s + 0.03 * gen.standard_normal(s.shape)
    v_obs = np.gradient(s_obs, dt, axis=1)
    rho = np.asarray(rho)
    for label, n in (("3 s", int(round(HISTORY_S / dt)) + 1), ("30 s", T)):
        obs = from_arrays(s_obs[:, :n], v_obs[:, :n], dt, lead_s=np.asarray(lb)[:, :n] + 5.0,
                          lead_v=np.asarray(lv)[:, :n], lead_length=5.0)
        d = estimate_observations(obs, config=config, seed=seed).drivers
        lo, hi = d["rho_q05"].to_numpy(), d["rho_q95"].to_numpy()
        cover = (lo <= rho) & (rho <= hi)
        rows[label] = [float(cover.mean()), float((hi - lo).mean()),
                       float(np.abs(d["rho_mean"].to_numpy() - rho).mean()),
                       float(np.corrcoef(d["rho_mean"].to_numpy(), rho)[0, 1])]
    out = ["| data per driver | drivers | rho 90 % interval coverage | mean width | mean abs error of the mean | corr(mean, truth) |",
           "|---|---|---|---|---|---|"]
    for label, r in rows.items():
        out.append(f"| {label} | {len(seeds)} | {r[0]:.2f} | {r[1]:.3f} | {r[2]:.3f} | {r[3]:.2f} |")
    return out


def main() -> int:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from machine import describe as cpu_description
    from tune_config import checked_inputs

    p = argparse.ArgumentParser(prog="tune_memory.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--pairs", required=True, help="the I-80 pair folder (its manifest.csv)")
    p.add_argument("--seeds", default="0,1,2", help="filter seeds, comma separated")
    p.add_argument("--stride", type=float, default=2.0, help="seconds between t0 of one pair")
    p.add_argument("--max-pairs", type=int, default=0, help="only the first N pairs (0 = all)")
    p.add_argument("--synthetic", type=int, default=60, help="synthetic AR(1) drivers")
    p.add_argument("--out", default="tools/tune_memory.txt")
    p.add_argument("--force", action="store_true")
    args = p.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    pairs, files = checked_inputs("tune_memory", args)
    if args.max_pairs:
        pairs, files = pairs[: args.max_pairs], files[: args.max_pairs]
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    w = windows(pairs, args.stride)
    errs: dict[str, list[np.ndarray]] = {"const-speed": [predict(w, "const-speed", None, 0)] * len(seeds)}
    cpu: dict[str, float] = {}
    for name, cfg in configs().items():
        c0 = time.process_time()
        errs[name] = [predict(w, name, cfg, s) for s in seeds]
        cpu[name] = time.process_time() - c0
        print(f"{name}: {cpu[name]:.0f} s CPU", file=sys.stderr)
    lines, verdict = dev_table(w, errs, len(pairs))
    chosen, why = choose(verdict)
    syn = synthetic(pairs, args.synthetic, configs()["ar1"], seeds[0])
    command = ("OMP_NUM_THREADS=1 python tools/tune_memory.py --pairs ../shared/data/cf_pairs/i80_teryzh "
               f"--seeds {args.seeds} --stride {args.stride:g} --synthetic {args.synthetic}"
               + (f" --max-pairs {args.max_pairs}" if args.max_pairs else "")
               + f" --out {args.out} --force")
    text = [
        "# Driver memory (AR(1) acceleration noise) against the iid default, development data only", "",
        "Generated by:", f"  {command}", f"CPU: {cpu_description()}",
        f"Wall time: {time.perf_counter() - t_wall:.0f} s, CPU {time.process_time() - t_cpu:.0f} s "
        f"(filter CPU: iid {cpu['iid']:.0f} s, ar1 {cpu['ar1']:.0f} s for {len(seeds)} seeds; "
        "a shared, loaded machine)", "",
        f"Closed-loop 5 s prediction of the follower behind its recorded leader: {w['s'].shape[0]} windows "
        f"(t0 every {args.stride:g} s) from {len(pairs)} development pairs, {HISTORY_S:g} s history, "
        f"filter seeds {args.seeds}. Pooled position RMSE over windows and horizon steps "
        "(squared errors averaged over seeds); 90 % bootstrap intervals over pairs.", "",
        *lines, "",
        f"Chosen noise: {chosen} ({why}).", "",
        "Correlation of the first commanded acceleration with the driver's recorded mean "
        "acceleration over the last second of history (mean over seeds):", "",
        *first_command_lines(w), "",
        "Synthetic AR(1) drivers behind recorded development leaders (true rho ~ U(0, 0.99), sigma ~ "
        "U(0.2, 0.8), tau ~ U(0.8, 2), d_min ~ U(1, 4), v_des = first-second speed + U(2, 8), a_max 1, "
        "b_pref 1.5, position noise 0.03 m; generator seeds "
        f"{min(split.DEVELOPMENT_SYNTHETIC_SEEDS)}..{args.synthetic - 1}; filter seed {seeds[0]}):", "",
        *syn, "",
        "Candidates:",
        *[f"- {n}: default_config(noise={c.noise!r})" for n, c in configs().items()], "",
        "Inputs (development pair files, tests/test_split.py checks them):",
        *[f"- {Path(f).name}" for f in files]]
    write_text(args.out, "\n".join(text) + "\n")
    print("\n".join(text))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
