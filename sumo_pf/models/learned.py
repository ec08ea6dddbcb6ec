"""A learned trajectory predictor as a closed-loop policy: a small GRU over the target's and
its leader's recent history, trained with a multi-step rollout loss.

Why a recurrent policy and not an open-loop trajectory net: the benchmark drives every
model in the same closed loop (SUMO realises one acceleration per step, the other vehicles
replayed or simulated), so a learned peer must be a policy too. The GRU reads, at every
step, what any car-following model sees (own speed, bumper gap, leader speed, time headway,
own previous acceleration: :func:`sumo_pf.models.blackbox.features`, one transformation for
both learned models) and keeps its own memory. ``prepare`` runs it over the HISTORY window
(the recorded states up to t0, nothing after), so the memory at t0 holds how this driver
has just been driving; each step then outputs the next acceleration.

Training (``tools/train_learned.py``, torch in a private venv, development pairs only)
rolls the policy out for 5 s behind the recorded leader from each window's t0 (the
benchmark's "others replayed") and minimises the position and speed error along the whole
rollout, so the net is judged on what it will be asked, not on one-step imitation.
Inference here is numpy only, from ``fitted/learned_gru.npz``; the file's ``meta_json``
records the training inputs, seed and command. Output is clipped to the physical range of
the black box ([-9, 4] m/s^2) and nothing else: no safety layer, collisions are counted.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pandas as pd

from sumo_pf.data.tracks import Tracks, gaps
from sumo_pf.errors import InputError
from sumo_pf.models.blackbox import A_MAX, A_MIN, FEATURES, features, model_arrays, write_npz
from sumo_pf.models.controllers import Base, ControlInput

#: the committed model, produced by ``tools/train_learned.py`` (seed 0)
DEFAULT_MODEL = Path(__file__).resolve().parent / "fitted" / "learned_gru.npz"
FORMAT_VERSION = 1
#: a scenario's step may differ from the training step by this much (s)
DT_TOL = 1e-9


def sigmoid(z: np.ndarray) -> np.ndarray:
    """1 / (1 + exp(-z)) without overflow warnings (torch's sigmoid to round-off)."""
    return 0.5 * (1.0 + np.tanh(0.5 * z))


@dataclass
class GRUModel:
    """GRU cell (torch.nn.GRUCell's layout: gates r, z, n stacked in ``w_ih`` (3H, I) and
    ``w_hh`` (3H, H)) plus a linear read-out ``a = w_out . h + b_out`` (m/s^2, before
    clipping); inputs are :data:`FEATURES`, standardised by ``x_mean`` / ``x_std``."""

    w_ih: np.ndarray
    w_hh: np.ndarray
    b_ih: np.ndarray
    b_hh: np.ndarray
    w_out: np.ndarray
    b_out: float
    x_mean: np.ndarray
    x_std: np.ndarray
    dt: float
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def hidden(self) -> int:
        return int(self.w_hh.shape[1])

    @property
    def n_parameters(self) -> int:
        return int(self.w_ih.size + self.w_hh.size + self.b_ih.size + self.b_hh.size
                   + self.w_out.size + 1)

    def initial_state(self, n: int) -> np.ndarray:
        return np.zeros((n, self.hidden))

    def cell(self, h: np.ndarray, x: np.ndarray) -> np.ndarray:
        """One GRU update of the (n, H) state with the (n, I) raw feature rows."""
        xs = (x - self.x_mean) / self.x_std
        gi = xs @ self.w_ih.T + self.b_ih
        gh = h @ self.w_hh.T + self.b_hh
        H = self.hidden
        r = sigmoid(gi[:, :H] + gh[:, :H])
        z = sigmoid(gi[:, H:2 * H] + gh[:, H:2 * H])
        n = np.tanh(gi[:, 2 * H:] + r * gh[:, 2 * H:])
        return (1.0 - z) * n + z * h

    def readout(self, h: np.ndarray) -> np.ndarray:
        """Acceleration per row of ``h``, clipped to the physical range only."""
        return np.clip(h @ self.w_out + self.b_out, A_MIN, A_MAX)

    def step(self, h: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Read one step's features, return the new state and the acceleration."""
        h = self.cell(h, x)
        return h, self.readout(h)

    def warm(self, x: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """The state after reading the (L, n, I) history features in order; ``mask``
        (L, n) False = no row for that vehicle at that step (the state passes through)."""
        h = self.initial_state(x.shape[1])
        for k in range(x.shape[0]):
            new = self.cell(h, x[k])
            h = new if mask is None else np.where(mask[k][:, None], new, h)
        return h


# --------------------------------------------------------------------------- file format

def save_model(model: GRUModel, path: str | Path) -> None:
    """Write ``model`` as a byte-reproducible .npz (:func:`blackbox.write_npz`)."""
    arrays = {
        "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
        "kind": np.array("gru"),
        "feature_names": np.array(list(FEATURES)),
        "w_ih": model.w_ih, "w_hh": model.w_hh, "b_ih": model.b_ih, "b_hh": model.b_hh,
        "w_out": model.w_out, "b_out": np.array(model.b_out),
        "x_mean": model.x_mean, "x_std": model.x_std, "dt": np.array(model.dt),
        "meta_json": np.array(json.dumps(model.meta, sort_keys=True, indent=1)),
    }
    write_npz({k: (np.asarray(v, dtype=np.float64) if np.asarray(v).dtype.kind == "f" else v)
               for k, v in arrays.items()}, path)


def load_model(path: str | Path | None = None) -> GRUModel:
    """Read a model file; anything missing, mis-shaped or non-finite is one InputError
    naming the file and the array."""
    path = Path(path) if path is not None else DEFAULT_MODEL
    need = model_arrays(path, "learned-predictor model", FORMAT_VERSION)
    try:
        if str(need("kind")) != "gru":
            raise InputError(f"model kind {str(need('kind'))!r}, expected 'gru'", file=path,
                             column="kind")
        names = tuple(str(s) for s in need("feature_names"))
        f = {k: need(k).astype(float) for k in ("w_ih", "w_hh", "b_ih", "b_hh", "w_out",
                                                 "b_out", "x_mean", "x_std", "dt")}
        meta = json.loads(str(need("meta_json")))
    except InputError:
        raise
    except (TypeError, ValueError) as exc:
        raise InputError(f"malformed learned-predictor model file: {exc}", file=path) from None
    if names != FEATURES:
        raise InputError(f"model expects features {list(names)}, this sumo-pf computes "
                         f"{list(FEATURES)}", file=path, column="feature_names")
    n_in = len(FEATURES)
    H = f["w_hh"].shape[1] if f["w_hh"].ndim == 2 else -1
    shapes = {"w_ih": (3 * H, n_in), "w_hh": (3 * H, H), "b_ih": (3 * H,), "b_hh": (3 * H,),
              "w_out": (H,), "b_out": (), "x_mean": (n_in,), "x_std": (n_in,), "dt": ()}
    for name, shape in shapes.items():
        if H < 1 or f[name].shape != shape:
            raise InputError(f"array {name} has shape {f[name].shape}, expected "
                             f"{shape if H >= 1 else '(3H, H)'}", file=path, column=name)
        if not np.isfinite(f[name]).all():
            raise InputError("holds a non-finite number", file=path, column=name)
    if not (f["x_std"] > 0).all():
        raise InputError("feature scaler std must be positive", file=path, column="x_std")
    if not f["dt"] > 0:
        raise InputError("the training step dt must be positive", file=path, column="dt")
    return GRUModel(f["w_ih"], f["w_hh"], f["b_ih"], f["b_hh"], f["w_out"], float(f["b_out"]),
                    f["x_mean"], f["x_std"], float(f["dt"]), meta)


# --------------------------------------------------------------------------- history

def history_arrays(tracks: Tracks, ids: Sequence[int]) -> dict[str, np.ndarray]:
    """Per frame of ``tracks`` (L rows) and target (n columns): speed, gap to the recorded
    leader (NaN = none), the leader's speed and the acceleration ``(v_t - v_{t-1}) / dt``
    (0 at a target's first row), plus ``mask`` (the target has a row). Recorded values
    only: what ``tracks`` (the history window) holds, nothing after its last frame."""
    df = tracks.df
    f0, f1 = tracks.frames
    L, n = f1 - f0 + 1, len(ids)
    out = {k: np.full((L, n), np.nan) for k in ("v", "gap", "v_lead", "a")}
    out["mask"] = np.zeros((L, n), dtype=bool)
    is_target = df["vehicle_id"].isin(list(ids)).to_numpy()
    rows = df[is_target]
    if rows.empty:
        return out
    speed = pd.Series(df["v"].to_numpy(dtype=float),
                      index=pd.MultiIndex.from_arrays([df["vehicle_id"].to_numpy(),
                                                       df["frame"].to_numpy()]))
    g = gaps(df)[is_target]  # the leaders' rows are needed: gaps of the whole table
    vl = speed.reindex(pd.MultiIndex.from_arrays([rows["leader_id"].to_numpy(),
                                                  rows["frame"].to_numpy()])).to_numpy()
    col = pd.Index(list(ids)).get_indexer(rows["vehicle_id"].to_numpy())
    k = rows["frame"].to_numpy() - f0
    out["v"][k, col] = rows["v"].to_numpy(dtype=float)
    out["gap"][k, col] = g
    out["v_lead"][k, col] = vl
    out["mask"][k, col] = True
    v = out["v"]
    a = np.zeros((L, n))
    a[1:] = (v[1:] - v[:-1]) / float(tracks.dt)
    a[1:][~(out["mask"][1:] & out["mask"][:-1])] = 0.0
    out["a"] = np.where(out["mask"], a, 0.0)
    return out


class LearnedPolicy(Base):
    """``learned``: the GRU policy in the closed loop, vectorised over targets.

    ``prepare`` reads the history window up to (not including) t0 into the memory and keeps
    the acceleration of the last history step (t0 - dt -> t0), which is what the net sees
    as "previous acceleration" at the first step (SUMO reports 0 for a vehicle it has just
    inserted); from the second step on it sees SUMO's realised acceleration."""

    name = "learned"

    def __init__(self, model: GRUModel | str | Path | None = None, **kw: Any) -> None:
        super().__init__(**kw)
        self.model = model if isinstance(model, GRUModel) else load_model(model)
        self.h: np.ndarray | None = None
        self.a_last: np.ndarray | None = None

    def prepare(self, history_tracks: Tracks, target_ids: Sequence[int],
                rng: np.random.Generator) -> None:
        super().prepare(history_tracks, target_ids, rng)
        dt = float(history_tracks.dt)
        if abs(dt - self.model.dt) > DT_TOL:
            raise InputError(f"model learned was trained at a step of {self.model.dt:g} s; this "
                             f"scenario's step is {dt:g} s (resample it, or train at that step)")
        hist = history_arrays(history_tracks, self.ids)
        if len(self.ids) and not hist["mask"][-1].all():
            missing = self.ids[~hist["mask"][-1]].tolist()
            raise InputError(f"model learned: target(s) {missing[:10]} have no row at t0")
        v = np.where(hist["mask"], hist["v"], 0.0)  # rows a target lacks pass the memory by
        x = features(v.ravel(), hist["gap"].ravel(), hist["v_lead"].ravel(),
                     hist["a"].ravel()).reshape(hist["v"].shape + (len(FEATURES),))
        # the memory reads the steps before t0; the t0 row is the first closed-loop input
        self.h = self.model.warm(x[:-1], hist["mask"][:-1])
        self.a_last = hist["a"][-1].copy()
        self.info = {"hidden": self.model.hidden, "history_steps": int(len(x) - 1),
                     "weights": str(self.model.meta.get("file", DEFAULT_MODEL.name))}

    def accelerations(self, inp: ControlInput) -> np.ndarray:
        if self.h is None:
            raise RuntimeError("call prepare() first")
        if not np.array_equal(inp.ids, self.ids):
            raise InputError("model learned: the closed loop's targets are not the prepared ones")
        a_prev = self.a_last if inp.step == 0 else inp.a
        self.h, a = self.model.step(self.h, features(inp.v, inp.gap, inp.v_lead, a_prev))
        return a
