"""Train the black-box driving policy (sumo_pf.models.blackbox) by behaviour cloning.

A small scikit-learn MLPRegressor learns the next-step acceleration of real NGSIM I-80
followers from (speed, gap, relative speed, time headway, previous acceleration). The
fit is judged on followers held out BY DRIVER (never on the US-101 evaluation scenes):
one-step acceleration RMSE against "zero" and "keep the previous acceleration", then a
closed-loop check where each held-out follower is driven by the net behind its recorded
leader, against the IDM default preset. Weights go to an .npz that sumo_pf.models.blackbox
reads with numpy only. Same arguments -> same bytes (single-threaded BLAS, fixed seeds,
fixed zip timestamps).

Previous-acceleration noise (--a-prev-noise): with a clean a_prev the net learns "keep
the previous acceleration" (one-step RMSE 0.05 m/s^2) and then drifts in closed loop; noise
on that input during training (a standard behaviour-cloning remedy) makes it use the gap
and relative speed.

Only the development pairs are used (``--data development``, the default: I-80
17:00-17:30, :mod:`sumo_pf.data.split`); every file used is recorded by name in the
model's metadata (``training_data.files_used``), which ``tests/test_split.py`` checks.

  python tools/train_blackbox.py --pairs ../shared/data/cf_pairs/i80_teryzh/train \\
      --out sumo_pf/models/fitted/blackbox_mlp.npz --seed 0

Reproducing the committed file byte for byte (checked: identical): scikit-learn 1.9.1 and
numpy 2.4.6 (recorded in the file's meta), e.g. a private venv
(``python3 -m venv /work/venv-train && /work/venv-train/bin/pip install scikit-learn==1.9.1
numpy==2.4.6 scipy pandas numba``), run from the repository root with exactly the command
above and PYTHONPATH=. (the file records the command, so another --out gives the same
arrays in a different meta_json), then ``cmp`` with the committed file.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy: reproducible sums, polite on 2 cores

import argparse
import hashlib
import json
import re
import sys
import warnings
from pathlib import Path

import numpy as np

from sumo_pf.data import split as data_split
from sumo_pf.data.pairs import load_pairs
from sumo_pf.models import blackbox as bb
from sumo_pf.models import follower as cf
from sumo_pf.errors import InputError
from sumo_pf.models.idm import PRESETS

#: pair file name -> driver (run, follower id): the split unit, so one driver's pairs
#: (several leaders, repeated extractions) never straddle train and held-out.
DRIVER_RE = re.compile(r"_run(?P<run>.+)_f(?P<follower>\d+)_l(?P<leader>\d+)_\d+\.csv$")


def driver_of(name: str) -> str:
    m = DRIVER_RE.search(name)
    return f"{m['run']}:f{m['follower']}" if m else name


def pair_csvs(directory: Path) -> list[Path]:
    if not directory.is_dir():
        raise InputError("not a directory of pair files", file=directory)
    files = sorted(p for p in directory.glob("*.csv") if p.name != "manifest.csv")
    if not files:
        raise InputError("no *.csv pair files", file=directory)
    return files


def load_unique_pairs(files: list[Path]) -> tuple[list[cf.Pair], int, list[Path]]:
    """Read the pairs, dropping byte-identical copies (the I-80 folder holds repeated
    extractions of the same pair); returns the pairs, how many copies were dropped and
    the files kept."""
    seen: set[str] = set()
    keep: list[Path] = []
    for f in files:
        digest = hashlib.sha256(f.read_bytes()).hexdigest()
        if digest not in seen:
            seen.add(digest)
            keep.append(f)
    return load_pairs(keep), len(files) - len(keep), keep


def split_drivers(pairs: list[cf.Pair], frac: float, seed: int) -> set[str]:
    drivers = sorted({driver_of(p.name) for p in pairs})
    perm = np.random.default_rng(seed).permutation(len(drivers))
    return {drivers[i] for i in perm[: max(1, int(round(frac * len(drivers))))]}


def samples(pairs: list[cf.Pair]) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = zip(*(bb.pair_samples(p.s_f, p.s_l, p.leader_length, p.dt) for p in pairs))
    return np.vstack(xs), np.concatenate(ys)


def rmse(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(e))))


def closed_loop(model: bb.MLPModel, pairs: list[cf.Pair]) -> dict[str, float]:
    """Spacing RMSE (m) of the net and of IDM default behind each recorded leader, from
    the observed initial state; plus how many runs end in an overlap (gap < 0)."""
    out: dict[str, list[float]] = {"blackbox": [], "idm-default": []}
    crashes = {"blackbox": 0, "idm-default": 0}
    for p in pairs:
        _, vs = bb.speeds_from_positions(p.s_f, p.dt)
        a0 = (vs[1] - vs[0]) / p.dt
        xs, _, _ = bb.follow_recorded_leader(model.accel, p.s_l, p.v_l, p.leader_length,
                                             p.s_f[0], p.v_f[0], a0, p.dt)
        gap_bb = p.s_l - p.leader_length - xs[:, 0]
        s_idm, _, _ = cf.simulate_pair(p, PRESETS["default"])
        gap_idm = p.s_l - p.leader_length - s_idm[0]
        for name, g in (("blackbox", gap_bb), ("idm-default", gap_idm)):
            out[name].append(float(cf.spacing_error(g, p.gap)[0]))
            crashes[name] += int((g < 0).any())
    res: dict[str, float] = {"n_pairs": len(pairs)}
    for name, vals in out.items():
        res[f"{name}_spacing_rmse_mean"] = float(np.mean(vals))
        res[f"{name}_spacing_rmse_median"] = float(np.median(vals))
        res[f"{name}_runs_with_overlap"] = crashes[name]
    return res


def train(args: argparse.Namespace) -> dict:
    try:
        import sklearn
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.neural_network import MLPRegressor
    except ImportError:
        raise InputError("training needs scikit-learn: pip install 'sumo-pf[train]'") from None
    found = pair_csvs(Path(args.pairs))
    chosen = data_split.development_pair_files(found) if args.data == "development" else found
    if not chosen:
        raise InputError(f"no {args.data} pair files", file=Path(args.pairs))
    pairs, n_dupes, kept = load_unique_pairs(chosen)
    held = split_drivers(pairs, args.holdout, args.seed)
    tr = [p for p in pairs if driver_of(p.name) not in held]
    te = [p for p in pairs if driver_of(p.name) in held]
    x_tr, y_tr = samples(tr)
    x_te, y_te = samples(te)
    rng = np.random.default_rng(args.seed)
    x_fit = x_tr.copy()
    ia = bb.FEATURES.index("a_prev")
    x_fit[:, ia] += rng.normal(0.0, args.a_prev_noise, len(x_fit)) if args.a_prev_noise else 0.0
    x_mean, x_std = x_fit.mean(axis=0), x_fit.std(axis=0)
    y_mean, y_std = float(y_tr.mean()), float(y_tr.std())
    net = MLPRegressor(hidden_layer_sizes=tuple(args.hidden), activation=args.activation,
                       alpha=args.alpha, batch_size=args.batch_size,
                       learning_rate_init=args.learning_rate, max_iter=args.max_iter,
                       tol=1e-5, n_iter_no_change=5, random_state=args.seed, shuffle=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # max_iter is the budget
        net.fit(bb.standardise(x_fit, x_mean, x_std), (y_tr - y_mean) / y_std)
    model = bb.MLPModel([w.copy() for w in net.coefs_], [b.copy() for b in net.intercepts_],
                        args.activation, x_mean, x_std, y_mean, y_std)
    # the numpy inference must be the sklearn net, or the file would not be what we judged
    check = net.predict(bb.standardise(x_te[:1000], x_mean, x_std)) * y_std + y_mean
    assert np.allclose(check, model.predict_features(x_te[:1000]), atol=1e-9)
    fit = {
        "train_rmse": rmse(model.predict_features(x_tr) - y_tr),
        "heldout_rmse": rmse(model.predict_features(x_te) - y_te),
        "heldout_rmse_clipped": rmse(np.clip(model.predict_features(x_te), bb.A_MIN, bb.A_MAX) - y_te),
        "heldout_zero_rmse": rmse(y_te),
        "heldout_keep_prev_rmse": rmse(x_te[:, ia] - y_te),
        "epochs": int(net.n_iter_),
    }
    loop = closed_loop(model, te)
    model.meta = {
        "what": "behaviour-cloned longitudinal policy, sumo_pf.blackbox",
        "command": "python tools/train_blackbox.py " + " ".join(args.argv),
        "seed": args.seed,
        "sklearn_version": sklearn.__version__,
        "numpy_version": np.__version__,
        "hyperparameters": {"hidden": list(args.hidden), "activation": args.activation,
                            "alpha": args.alpha, "batch_size": args.batch_size,
                            "learning_rate": args.learning_rate, "max_iter": args.max_iter,
                            "a_prev_noise": args.a_prev_noise, "holdout": args.holdout},
        "training_data": {
            "source": "NGSIM I-80 car-following pairs (TeRyZh reconstruction), see "
                      "../shared/data/SOURCES.md; feet converted to SI",
            "pairs_dir": str(args.pairs), "data": args.data,
            "files_in_dir": len(found), "files": len(chosen),
            "files_used": [f.name for f in kept],
            "duplicate_files_dropped": n_dupes, "train_pairs": len(tr), "heldout_pairs": len(te),
            "train_samples": int(len(y_tr)), "heldout_samples": int(len(y_te)),
            "split": "by driver (run, follower id)",
            "heldout_drivers": sorted(held),
            "heldout_files": sorted(p.name for p in te),
            "target": "a_t = (v_{t+1} - v_t) / dt, v = Savitzky-Golay derivative of positions "
                      "(9 samples, order 2)",
            "gap": "x_leader - leader_length - x_follower (front bumpers; equals the files' "
                   "spacing column to 1e-13 ft)",
        },
        "fit": fit,
        "closed_loop_heldout": loop,
        "features": list(bb.FEATURES),
        "gap_max": bb.GAP_MAX, "thw_max": bb.THW_MAX, "v_floor": bb.V_FLOOR,
        "output_clip": [bb.A_MIN, bb.A_MAX],
    }
    bb.save_model(model, args.out)
    written = bb.load_model(args.out)  # what the policy will run is what was judged
    assert np.array_equal(written.predict_features(x_te[:1000]), model.predict_features(x_te[:1000]))
    return {"fit": fit, "closed_loop": loop, "n_parameters": model.n_parameters,
            "bytes": Path(args.out).stat().st_size}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="train_blackbox.py", description=__doc__.split("\n\n")[0],
                                epilog=__doc__.split("\n\n", 1)[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--pairs", required=True, help="directory of I-80 pair CSV files (feet)")
    p.add_argument("--out", required=True, help="model file to write (.npz)")
    p.add_argument("--seed", type=int, default=0, help="split, noise and weight-init seed")
    p.add_argument("--hidden", type=lambda s: [int(x) for x in s.split(",")], default=[64, 64],
                   help="hidden layer widths, comma separated (default 64,64)")
    p.add_argument("--activation", choices=["tanh", "relu"], default="tanh")
    p.add_argument("--alpha", type=float, default=1e-4, help="L2 penalty")
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--learning-rate", type=float, default=1e-3)
    p.add_argument("--max-iter", type=int, default=40, help="epochs (Adam)")
    p.add_argument("--a-prev-noise", type=float, default=0.3,
                   help="std (m/s^2) of noise added to the previous-acceleration input in training")
    p.add_argument("--data", choices=["development", "all"], default="development",
                   help="which pair files: the declared development periods (default) or all")
    p.add_argument("--holdout", type=float, default=0.2, help="fraction of drivers held out")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    try:
        res = train(args)
    except InputError as exc:
        print(f"train_blackbox: error: {exc.one_line()}", file=sys.stderr)
        return 2
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
