"""Train the learned predictor (sumo_pf.models.learned: a GRU policy) on development pairs and
compare it, on held-out development drivers, with constant speed, the black box and idm-fit.

Training: every window of a training pair (up to 3 s of recorded history, then 5 s) is
rolled out in closed loop behind the recorded leader (the benchmark's "others replayed"):
the GRU reads the history, then commands one acceleration per step from its own
simulated state (SUMO's ballistic update, no reversing, output clipped to [-9, 4] m/s^2);
the loss is the mean squared position error plus ``--speed-weight`` times the squared
speed error over the 5 s. The history length is drawn per batch (0.2-3 s), so the
policy also works with the benchmark's shorter histories. Adam, gradient-norm clipping,
the epoch with the lowest validation loss (validation drivers drawn from the training
drivers by the seed) is kept. torch runs single-threaded in float32; the exported weights
are checked against the numpy inference in float64.

Data: the declared development pairs only (I-80 17:00-17:30, sumo_pf.data.split), byte
copies dropped, split BY DRIVER with tools/train_blackbox.py's own split (seed 0, 20 %),
so the held-out drivers are the black box's held-out drivers too: the comparison is out
of sample for both. Seeds (--seeds) change initialisation, batch order, validation
drivers and history lengths; the first seed's model is written to --out.

Evaluation (numpy inference, the shipped code path): held-out pairs cut into
non-overlapping 5 s horizons, each with 3 s (and 0.4 s, 1 s) of history before t0; the
5 s position and speed RMSE pooled over windows; ratios to constant speed; 90 % bootstrap
intervals over held-out drivers. The black box starts with a previous acceleration of 0,
as SUMO reports for a just-inserted vehicle in the benchmark.

Needs torch (training only): python3 -m venv /work/venv-train &&
/work/venv-train/bin/pip install torch==2.13.0 numpy pandas scipy numba

  PYTHONPATH=. /work/venv-train/bin/python tools/train_learned.py \\
      --pairs ../shared/data/cf_pairs/i80_teryzh/train \\
      --out sumo_pf/models/fitted/learned_gru.npz --report tools/train_learned.txt --force
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import machine
from train_blackbox import driver_of, load_unique_pairs, pair_csvs, split_drivers

from sumo_pf.atomic import write_text
from sumo_pf.data import split as data_split
from sumo_pf.errors import InputError
from sumo_pf.models import blackbox as bb
from sumo_pf.models import learned as lm
from sumo_pf.models.idm import clamp_accel, idm_accel, step
from sumo_pf.models.population import POPULATION_FILE, load_population

HIST = 30        # steps of history (3 s at 0.1 s)
HORIZON = 50     # steps predicted (5 s)
HISTORIES = (4, 10, 30)  # the benchmark's 0.4, 1 and 3 s


# --------------------------------------------------------------------------- windows

def windows(pairs: list, stride: int) -> dict[str, np.ndarray]:
    """Every window (HIST history rows before t0, t0, HORIZON rows after) of ``pairs``
    whose t0 is a multiple of ``stride`` steps after the first possible one: arrays of
    shape (W, HIST + 1 + HORIZON) and the pair index of each window."""
    keys = ("s_f", "v_f", "s_l", "v_l", "leader_length")
    out: dict[str, list] = {k: [] for k in (*keys, "pair")}
    for i, p in enumerate(pairs):
        length = np.broadcast_to(np.asarray(p.leader_length, dtype=float), (p.n,))
        arrs = {"s_f": p.s_f, "v_f": p.v_f, "s_l": p.s_l, "v_l": p.v_l, "leader_length": length}
        for t0 in range(HIST, p.n - HORIZON, stride):
            for k in keys:
                out[k].append(np.asarray(arrs[k][t0 - HIST:t0 + HORIZON + 1], dtype=float))
            out["pair"].append(i)
    if not out["pair"]:
        raise InputError("no pair is long enough for a 3 s + 5 s window")
    return {k: np.asarray(v) for k, v in out.items()}


def history_features(w: dict[str, np.ndarray], dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(W, HIST, I) features of the recorded history rows before t0 (what
    LearnedPolicy.prepare computes from a Tracks history) and the acceleration of the
    last history step (t0 - dt -> t0), the first step's previous acceleration."""
    v = w["v_f"][:, :HIST + 1]
    a = np.zeros_like(v)
    a[:, 1:] = np.diff(v, axis=1) / dt
    gap = w["s_l"][:, :HIST + 1] - w["leader_length"][:, :HIST + 1] - w["s_f"][:, :HIST + 1]
    x = bb.features(v[:, :HIST].ravel(), gap[:, :HIST].ravel(), w["v_l"][:, :HIST].ravel(),
                    a[:, :HIST].ravel()).reshape(v.shape[0], HIST, len(bb.FEATURES))
    return x, a[:, HIST]


# --------------------------------------------------------------------------- torch

def torch_features(torch, v, gap, v_lead, a_prev):
    """:func:`sumo_pf.models.blackbox.features` for tensors (pairs always have a leader)."""
    g = torch.clamp(gap, 0.0, bb.GAP_MAX)
    thw = torch.clamp(g / torch.clamp(v, min=bb.V_FLOOR), 0.0, bb.THW_MAX)
    return torch.stack([v, g, v_lead - v, thw, a_prev], dim=-1)


def make_net(torch, hidden: int, x_mean: np.ndarray, x_std: np.ndarray):
    class Net(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.cell = torch.nn.GRUCell(len(bb.FEATURES), hidden)
            self.out = torch.nn.Linear(hidden, 1)
            self.register_buffer("x_mean", torch.tensor(x_mean, dtype=torch.float32))
            self.register_buffer("x_std", torch.tensor(x_std, dtype=torch.float32))

        def step(self, h, x):
            h = self.cell((x - self.x_mean) / self.x_std, h)
            return h, torch.clamp(self.out(h)[:, 0], bb.A_MIN, bb.A_MAX)

        def rollout(self, hx, a0, s0, v0, s_l, v_l, length, dt):
            """Warm up on the (B, L, I) history, then drive HORIZON steps behind the
            recorded leader (B, HORIZON) from (s0, v0); returns positions and speeds."""
            h = torch.zeros(hx.shape[0], hidden, dtype=hx.dtype)
            for k in range(hx.shape[1]):
                h = self.cell((hx[:, k] - self.x_mean) / self.x_std, h)
            s, v, a_prev = s0, v0, a0
            xs, vs = [], []
            for k in range(s_l.shape[1]):
                x = torch_features(torch, v, s_l[:, k] - length[:, k] - s, v_l[:, k], a_prev)
                h, a = self.step(h, x)
                a = torch.maximum(a, -v / dt)  # no reversing (the closed loop's clamp)
                s = s + v * dt + 0.5 * a * dt * dt
                v = v + a * dt
                a_prev = a
                xs.append(s)
                vs.append(v)
            return torch.stack(xs, 1), torch.stack(vs, 1)

    return Net()


def to_tensors(torch, w: dict[str, np.ndarray], hx: np.ndarray, a0: np.ndarray, idx: np.ndarray,
               dtype):
    T = lambda a: torch.tensor(a[idx], dtype=dtype)  # noqa: E731
    fut = np.s_[:, HIST:HIST + HORIZON]  # the leader at the step's start (t0 .. t0+H-1)
    nxt = np.s_[:, HIST + 1:]            # the follower's recorded state after each step
    return (T(hx), T(a0), T(w["s_f"][:, HIST]), T(w["v_f"][:, HIST]),
            T(w["s_l"][fut]), T(w["v_l"][fut]), T(w["leader_length"][fut]),
            T(w["s_f"][nxt]), T(w["v_f"][nxt]))


def export(net, dt: float, meta: dict) -> lm.GRUModel:
    sd = {k: v.detach().double().numpy().copy() for k, v in net.state_dict().items()}
    return lm.GRUModel(sd["cell.weight_ih"], sd["cell.weight_hh"], sd["cell.bias_ih"],
                       sd["cell.bias_hh"], sd["out.weight"][0], float(sd["out.bias"][0]),
                       sd["x_mean"], sd["x_std"], float(dt), meta)


def train_one(torch, seed: int, w_tr: dict, pairs_tr: list, dt: float, args) -> tuple:
    """Train one model; returns (net, validation RMSE per epoch, epoch kept, x_mean, x_std)."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    drivers = np.array([driver_of(pairs_tr[i].name) for i in w_tr["pair"]])
    names = sorted(set(drivers))
    val_drivers = set(rng.permutation(names)[: max(1, round(args.val_frac * len(names)))].tolist())
    is_val = np.isin(drivers, sorted(val_drivers))
    hx, a0 = history_features(w_tr, dt)
    fit_idx, val_idx = np.flatnonzero(~is_val), np.flatnonzero(is_val)
    flat = hx[fit_idx].reshape(-1, hx.shape[-1])
    x_mean, x_std = flat.mean(axis=0), np.maximum(flat.std(axis=0), 1e-6)
    net = make_net(torch, args.hidden, x_mean, x_std)
    opt = torch.optim.Adam(net.parameters(), lr=args.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=args.epochs)
    val = to_tensors(torch, w_tr, hx, a0, val_idx, torch.float32)
    best, best_state, curve, kept = np.inf, None, [], 0
    for epoch in range(args.epochs):
        net.train()
        order = rng.permutation(fit_idx)
        for b in range(0, len(order), args.batch):
            idx = order[b:b + args.batch]
            L = int(rng.integers(2, HIST + 1))  # history length of this batch (0.2-3 s)
            t = to_tensors(torch, w_tr, hx, a0, idx, torch.float32)
            s_hat, v_hat = net.rollout(t[0][:, HIST - L:], *t[1:7], dt)
            loss = ((s_hat - t[7]) ** 2).mean() + args.speed_weight * ((v_hat - t[8]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), args.clip)
            opt.step()
        sched.step()
        net.eval()
        with torch.no_grad():
            s_hat, _ = net.rollout(val[0], *val[1:7], dt)
            rmse5 = float(torch.sqrt(((s_hat[:, -1] - val[7][:, -1]) ** 2).mean()))
        curve.append(rmse5)
        if rmse5 < best:
            best, best_state = rmse5, {k: v.clone() for k, v in net.state_dict().items()}
            kept = epoch
    net.load_state_dict(best_state)
    return net, curve, kept, sorted(val_drivers)


# --------------------------------------------------------------------------- evaluation

def eval_windows(pairs: list) -> dict[str, np.ndarray]:
    """Non-overlapping 5 s horizons of the held-out pairs, each with 3 s of history."""
    return windows(pairs, stride=HORIZON)


def predict_policy(policy_step, w: dict, a0: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Drive every window HORIZON steps behind its recorded leader with
    ``policy_step(k, v, gap, v_lead, a_prev) -> a``; returns the final position and speed."""
    s, v, a_prev = w["s_f"][:, HIST].copy(), w["v_f"][:, HIST].copy(), a0.copy()
    for k in range(HORIZON):
        c = HIST + k
        gap = w["s_l"][:, c] - w["leader_length"][:, c] - s
        a = np.maximum(policy_step(k, v, gap, w["v_l"][:, c], a_prev), -v / dt)
        s, v = step(s, v, a, dt)
        a_prev = a
    return s, v


def learned_step(model: lm.GRUModel, w: dict, L: int, dt: float):
    hx, a0 = history_features(w, dt)
    state = {"h": model.warm(np.moveaxis(hx[:, HIST - L:], 1, 0))}

    def f(k, v, gap, v_lead, a_prev):
        state["h"], a = model.step(state["h"], bb.features(v, gap, v_lead, a_prev))
        return a
    return f, a0


def evaluate(models: dict, w: dict, dt: float, L: int = HIST) -> dict[str, np.ndarray]:
    """Squared 5 s position and speed errors per window, per model."""
    s_true, v_true = w["s_f"][:, -1], w["v_f"][:, -1]
    out = {}
    for name, how in models.items():
        if name == "const-speed":
            s, v = w["s_f"][:, HIST] + w["v_f"][:, HIST] * HORIZON * dt, w["v_f"][:, HIST]
        elif isinstance(how, lm.GRUModel):
            f, a0 = learned_step(how, w, L, dt)
            s, v = predict_policy(f, w, a0, dt)
        else:
            s, v = predict_policy(how, w, np.zeros(len(s_true)), dt)
        out[name] = np.stack([(s - s_true) ** 2, (v - v_true) ** 2])
    return out


def pooled(sq: np.ndarray, idx: np.ndarray | slice = slice(None)) -> np.ndarray:
    return np.sqrt(sq[:, idx].mean(axis=1))


def bootstrap(errs: dict, drivers: np.ndarray, fn, n_boot: int, seed: int) -> tuple[float, float]:
    """90 % interval of ``fn(errs, idx)`` over held-out drivers resampled with replacement."""
    rng = np.random.default_rng(seed)
    names = np.unique(drivers)
    rows = {d: np.flatnonzero(drivers == d) for d in names}
    vals = []
    for _ in range(n_boot):
        idx = np.concatenate([rows[d] for d in rng.choice(names, len(names))])
        vals.append(fn(errs, idx))
    return tuple(np.percentile(vals, [5, 95], axis=0))


# --------------------------------------------------------------------------- main

def reference_io(torch, net, model: lm.GRUModel) -> dict:
    """A fixed input (2 drivers, 4 history steps, 3 closed-loop steps) and the torch
    forward's accelerations in float64: the numpy inference must give these."""
    v = np.array([[10.0, 10.2, 10.3, 10.1, 10.0, 9.8, 9.5], [3.0, 2.5, 2.0, 1.0, 0.5, 0.2, 0.0]])
    gap = np.array([[20.0, 19.5, 19.0, 18.0, 17.0, 16.5, 16.0], [5.0, 4.0, 3.5, 3.0, 2.5, 2.4, np.inf]])
    v_lead = np.array([[9.0, 9.0, 8.5, 8.0, 8.0, 8.0, 7.5], [2.0, 1.5, 1.0, 0.5, 0.5, 0.5, np.nan]])
    a_prev = np.array([[0.0, 2.0, 1.0, -2.0, -1.0, -2.0, -3.0], [0.0, -5.0, -5.0, -10.0, -5.0, -3.0, -2.0]])
    x = np.stack([bb.features(v[:, k], gap[:, k], v_lead[:, k], a_prev[:, k]) for k in range(7)])
    double = make_net(torch, model.hidden, model.x_mean, model.x_std).double()
    double.load_state_dict({k: t.double() for k, t in net.state_dict().items()})
    with torch.no_grad():
        h = torch.zeros(2, model.hidden, dtype=torch.float64)
        xt = torch.tensor(x, dtype=torch.float64)
        for k in range(4):
            h = double.cell((xt[k] - double.x_mean) / double.x_std, h)
        acc = []
        for k in range(4, 7):
            h, a = double.step(h, xt[k])
            acc.append(a.numpy().copy())
    return {"v": v.tolist(), "gap": [[float(g) for g in r] for r in gap],
            "v_lead": [[float(g) for g in r] for r in v_lead], "a_prev": a_prev.tolist(),
            "warm_steps": 4, "accelerations": np.array(acc).T.tolist()}


def run(args: argparse.Namespace) -> str:
    try:
        import torch
    except ImportError:
        raise InputError("training needs torch: pip install 'sumo-pf[train]' (see the "
                         "docstring for a CPU-only venv)") from None
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    out, report = Path(args.out), Path(args.report)
    for p in (out, report):
        if p.exists() and not args.force:
            raise InputError("exists; pass --force to replace it", file=p)
    t_start, cpu_start = time.perf_counter(), time.process_time()
    log = lambda msg: print(f"[{time.perf_counter() - t_start:6.0f} s] {msg}", file=sys.stderr, flush=True)  # noqa: E731
    found = pair_csvs(Path(args.pairs))
    chosen = data_split.development_pair_files(found)
    if not chosen:
        raise InputError("no development pair files", file=Path(args.pairs))
    pairs, n_dupes, kept = load_unique_pairs(chosen)
    dts = {round(p.dt, 9) for p in pairs}
    if len(dts) != 1:
        raise InputError(f"pairs with several steps {sorted(dts)}")
    dt = dts.pop()
    held = split_drivers(pairs, 0.2, 0)  # the black box's own split (train_blackbox --seed 0)
    bb_model = bb.load_model()
    bb_held = set(bb_model.meta["training_data"]["heldout_files"])
    tr = [p for p in pairs if driver_of(p.name) not in held]
    te = [p for p in pairs if driver_of(p.name) in held]
    if {p.name for p in te} != bb_held:
        raise InputError("the held-out drivers differ from the black box's; retrain it with "
                         "tools/train_blackbox.py --seed 0 on the same folder first")
    w_tr = windows(tr, args.stride)
    w_te = eval_windows(te)
    te_drivers = np.array([driver_of(te[i].name) for i in w_te["pair"]])
    pop = load_population(POPULATION_FILE)

    def idm_fit(k, v, gap, v_lead, a_prev):
        return clamp_accel(idm_accel(v, gap, v_lead, pop), v, dt, pop)

    rows, per_seed, models = [], [], {}
    for seed in args.seeds:
        t0c = time.process_time()
        net, curve, kept_epoch, val_drivers = train_one(torch, seed, w_tr, tr, dt, args)
        meta = {"seed": seed, "epoch_kept": kept_epoch, "validation_rmse_5s": curve}
        model = export(net, dt, meta)
        ref = reference_io(torch, net, model)
        # the numpy inference must be the torch net, or the file would not be what we judged
        hx, a0 = history_features(w_te, dt)
        with torch.no_grad():
            t = to_tensors(torch, w_te, hx, a0, np.arange(len(a0)), torch.float32)
            s_t, v_t = net.rollout(*t[:7], dt)
        f, a0n = learned_step(model, w_te, HIST, dt)
        s_n, _ = predict_policy(f, w_te, a0n, dt)
        gap_tn = float(np.max(np.abs(s_t[:, -1].numpy() - s_n)))
        assert gap_tn < 1e-2, f"numpy and torch rollouts differ by {gap_tn} m"
        models[seed] = (model, ref, val_drivers, curve, kept_epoch, gap_tn)
        errs = evaluate({"const-speed": None, "blackbox": lambda k, v, g, vl, ap: bb_model.accel(v, g, vl, ap),
                         "idm-fit": idm_fit, "learned": model}, w_te, dt)
        per_seed.append(errs)
        rows.append((seed, time.process_time() - t0c, kept_epoch, errs))
        log(f"seed {seed}: kept epoch {kept_epoch}, validation {curve}, held-out learned "
            f"{pooled(errs['learned'])[0]:.3f} m, cs {pooled(errs['const-speed'])[0]:.3f} m")

    # the committed model: the first seed
    seed0 = args.seeds[0]
    model, ref, val_drivers, curve, kept_epoch, gap_tn = models[seed0]
    cmd = "python tools/train_learned.py " + " ".join(args.argv)
    model.meta = {
        "what": "GRU closed-loop policy, sumo_pf.models.learned",
        "file": out.name, "command": cmd, "seed": seed0, "seeds_compared": list(args.seeds),
        "torch_version": torch.__version__, "numpy_version": np.__version__,
        "hyperparameters": {"hidden": args.hidden, "epochs": args.epochs, "lr": args.lr,
                            "batch": args.batch, "stride": args.stride,
                            "speed_weight": args.speed_weight, "clip": args.clip,
                            "val_frac": args.val_frac, "history_steps": [2, HIST],
                            "horizon_steps": HORIZON},
        "training_data": {
            "source": "NGSIM I-80 car-following pairs (TeRyZh reconstruction), see "
                      "../shared/data/SOURCES.md; feet converted to SI",
            "pairs_dir": str(args.pairs), "data": "development",
            "files_in_dir": len(found), "files": len(chosen),
            "files_used": [f.name for f in kept], "duplicate_files_dropped": n_dupes,
            "split": "by driver (run, follower id), tools/train_blackbox.py's split (seed 0, 20 %)",
            "heldout_files": sorted(p.name for p in te),
            "validation_drivers": val_drivers,
            "train_windows": int(len(w_tr["pair"])), "heldout_windows": int(len(w_te["pair"])),
        },
        "validation_rmse_5s": curve, "epoch_kept": kept_epoch,
        "reference": ref,
    }
    lm.save_model(model, out)
    written = lm.load_model(out)
    f, a0n = learned_step(written, w_te, HIST, dt)
    g, a0m = learned_step(model, w_te, HIST, dt)
    assert np.array_equal(predict_policy(f, w_te, a0n, dt)[0], predict_policy(g, w_te, a0m, dt)[0])
    text = report_text(args, cmd, rows, per_seed, te_drivers, w_te, models, pairs, tr, te,
                       n_dupes, found, chosen, dt, out, time.perf_counter() - t_start,
                       time.process_time() - cpu_start, [f.name for f in kept])
    write_text(report, text, force=args.force)
    return text


def report_text(args, cmd, rows, per_seed, te_drivers, w_te, models, pairs, tr, te, n_dupes,
                found, chosen, dt, out, wall, cpu, inputs) -> str:
    names = ("const-speed", "blackbox", "idm-fit", "learned")
    L = ["# The learned predictor (GRU policy) on held-out development drivers", "",
         "Generated by:", f"  {cmd}", f"CPU: {machine.describe()}",
         f"Wall time: {wall:.0f} s, CPU time {cpu:.0f} s (a shared, loaded machine; torch "
         "single-threaded)", "",
         f"Data: {len(chosen)} development pair files of {len(found)} in the folder (I-80 "
         f"17:00-17:30), {n_dupes} byte copies dropped, {len(pairs)} pairs; split by driver "
         f"with tools/train_blackbox.py's split (seed 0): {len(tr)} training pairs, "
         f"{len(te)} held-out pairs of {len(set(te_drivers))} drivers (the black box's "
         f"held-out pairs: out of sample for both). Held-out windows: {len(w_te['pair'])} "
         f"non-overlapping 5 s horizons, each after 3 s of recorded history. Evaluation "
         "data (I-80 16:00-16:15, US-101, ...) were not read.", "",
         "Metric: pooled 5 s position RMSE (m) and speed RMSE (m/s) over the held-out "
         "windows, closed loop behind the recorded leader; 'x cs' = divided by constant "
         "speed's. The black box starts from a previous acceleration of 0 (as in the "
         "benchmark); idm-fit is the committed population fit.", "",
         "## Per training seed", "",
         "| seed | CPU s | epoch kept | " + " | ".join(f"{n} pos (x cs)" for n in names)
         + " | learned speed (x cs) | blackbox speed (x cs) |",
         "|---" * (5 + len(names)) + "|"]
    for seed, cpu_s, kept, errs in rows:
        cs = pooled(errs["const-speed"])
        cells = [f"{pooled(errs[n])[0]:.3f} ({pooled(errs[n])[0] / cs[0]:.3f})" for n in names]
        L.append(f"| {seed} | {cpu_s:.0f} | {kept} | " + " | ".join(cells)
                 + f" | {pooled(errs['learned'])[1]:.3f} ({pooled(errs['learned'])[1] / cs[1]:.3f})"
                 + f" | {pooled(errs['blackbox'])[1]:.3f} ({pooled(errs['blackbox'])[1] / cs[1]:.3f}) |")
    ratio = lambda e, n, i, j=0: pooled(e[n], i)[j] / pooled(e["const-speed"], i)[j]  # noqa: E731
    lr = np.array([[ratio(e, "learned", slice(None), j) for j in (0, 1)] for e in per_seed])
    bbr = [ratio(per_seed[0], "blackbox", slice(None), j) for j in (0, 1)]
    L += ["", "## Over seeds", "",
          f"learned, x const-speed over {len(per_seed)} seeds: position mean {lr[:, 0].mean():.3f} "
          f"(min {lr[:, 0].min():.3f}, max {lr[:, 0].max():.3f}, std {lr[:, 0].std(ddof=1) if len(lr) > 1 else 0:.3f}); "
          f"speed mean {lr[:, 1].mean():.3f} (min {lr[:, 1].min():.3f}, max {lr[:, 1].max():.3f}).",
          f"black box (one committed model), x const-speed: position {bbr[0]:.3f}, speed {bbr[1]:.3f}.", ""]
    e0 = per_seed[0]
    L += [f"## Committed model (seed {args.seeds[0]}): 90 % bootstrap intervals over held-out drivers "
          f"({args.n_boot} resamples)", "",
          "| model | pos. RMSE 5 s (m) | x cs | 90 % interval | speed RMSE 5 s (m/s) | x cs | 90 % interval |",
          "|---|---|---|---|---|---|---|"]
    for n in names:
        p, s = pooled(e0[n])
        cs = pooled(e0["const-speed"])
        lo, hi = bootstrap(e0, te_drivers, lambda e, i, n=n: [ratio(e, n, i, 0), ratio(e, n, i, 1)],
                           args.n_boot, 1)
        L.append(f"| {n} | {p:.3f} | {p / cs[0]:.3f} | [{lo[0]:.3f}, {hi[0]:.3f}] | {s:.3f} | "
                 f"{s / cs[1]:.3f} | [{lo[1]:.3f}, {hi[1]:.3f}] |")
    lo, hi = bootstrap(e0, te_drivers, lambda e, i: [pooled(e["learned"], i)[0] - pooled(e["blackbox"], i)[0],
                                                     pooled(e["learned"], i)[1] - pooled(e["blackbox"], i)[1]],
                       args.n_boot, 2)
    d = pooled(e0["learned"]) - pooled(e0["blackbox"])
    L += ["", f"learned - blackbox: position {d[0]:+.3f} m [{lo[0]:+.3f}, {hi[0]:+.3f}], "
          f"speed {d[1]:+.3f} m/s [{lo[1]:+.3f}, {hi[1]:+.3f}] (90 % interval over drivers).", ""]
    # history length: the committed model warmed up on 0.4, 1 and 3 s
    model = models[args.seeds[0]][0]
    L += ["## History length (committed model)", "",
          "| history | learned pos. RMSE 5 s (m) | x cs |", "|---|---|---|"]
    cs = pooled(e0["const-speed"])[0]
    for h in HISTORIES:
        e = evaluate({"learned": model}, w_te, dt, L=h)
        L.append(f"| {h * dt:.1f} s | {pooled(e['learned'])[0]:.3f} | {pooled(e['learned'])[0] / cs:.3f} |")
    m0 = models[args.seeds[0]]
    L += ["", f"Written: {out} ({out.stat().st_size} bytes, {model.n_parameters} parameters, "
          f"hidden {model.hidden}); numpy vs torch float32 rollouts differ by at most "
          f"{m0[5]:.2e} m at 5 s; validation 5 s RMSE per epoch "
          + ", ".join(f"{c:.3f}" for c in m0[3]) + f" (kept epoch {m0[4]}).", "",
          "Inputs (development, unique pair files used for training and held out):"]
    L += [f"- {name}" for name in sorted(inputs)]
    return "\n".join(L) + "\n"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="train_learned.py", description=__doc__.split("\n\n")[0],
                                epilog=__doc__.split("\n\n", 1)[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--pairs", required=True, help="directory of I-80 pair CSV files (feet)")
    p.add_argument("--out", required=True, help="model file to write (.npz), the first seed's")
    p.add_argument("--report", required=True, help="the comparison table to write (.txt)")
    p.add_argument("--seeds", type=lambda s: [int(x) for x in s.split(",")], default=[0, 1, 2, 3, 4])
    p.add_argument("--hidden", type=int, default=32)
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--lr", type=float, default=3e-3)
    p.add_argument("--batch", type=int, default=128)
    p.add_argument("--stride", type=int, default=5, help="steps between training windows' t0")
    p.add_argument("--speed-weight", type=float, default=4.0)
    p.add_argument("--clip", type=float, default=1.0, help="gradient-norm clip")
    p.add_argument("--val-frac", type=float, default=0.15)
    p.add_argument("--n-boot", type=int, default=1000)
    p.add_argument("--force", action="store_true")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    try:
        text = run(args)
    except InputError as exc:
        print(f"train_learned: error: {exc.one_line()}", file=sys.stderr)
        return 2
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
