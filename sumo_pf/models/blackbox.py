"""A learned black-box driving policy: a small MLP cloned from real car-following data.

This is the benchmark's "expressive model with no safety guarantee" row. It maps what a
driver sees (own speed, bumper gap, leader speed, own previous acceleration) to the next
longitudinal acceleration, with weights learned by behaviour cloning on the development
NGSIM I-80 car-following pairs only (17:00-17:30, :mod:`sumo_pf.data.split`;
``tools/train_blackbox.py``, which records every file it used). It sees nothing of a
scenario's history: ``prepare`` keeps nothing, and its first step's previous acceleration
is what SUMO reports for a just-inserted vehicle (0).

Inference is pure numpy from the weights stored in
``sumo_pf/models/fitted/blackbox_mlp.npz``, so running the policy needs no scikit-learn. Its output is clipped only to what a car can
physically do in SUMO ([-9, 4] m/s^2); there is deliberately NO safety layer: the
benchmark counts the collisions this policy causes.
"""
from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from sumo_pf.atomic import atomic_file
from sumo_pf.errors import InputError
from sumo_pf.models.idm import EMERGENCY_DECEL, clamp_accel, step

#: the committed model, produced by ``tools/train_blackbox.py --seed 0``.
DEFAULT_MODEL = Path(__file__).resolve().parent / "fitted" / "blackbox_mlp.npz"

#: physical output range (m/s^2): SUMO's emergency deceleration and a strong car's accel.
A_MIN = -EMERGENCY_DECEL
A_MAX = 4.0
#: gaps beyond this (and "no leader") look the same to the policy: the training pairs
#: (congested I-80) hardly ever show larger gaps, so the net knows nothing beyond it.
GAP_MAX = 100.0
#: time-headway feature gap / max(v, V_FLOOR), clipped to [0, THW_MAX] s.
THW_MAX = 10.0
V_FLOOR = 0.5

#: feature name -> meaning, in the column order of :func:`features`.
FEATURES: tuple[str, ...] = ("v", "gap", "dv", "thw", "a_prev")
ACTIVATIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "tanh": np.tanh,
    "relu": lambda z: np.maximum(z, 0.0),
    "logistic": lambda z: 0.5 * (1.0 + np.tanh(0.5 * z)),  # = 1 / (1 + exp(-z)), overflow-free
    "identity": lambda z: z,
}
FORMAT_VERSION = 1


def features(v: np.ndarray, gap: np.ndarray, v_lead: np.ndarray, a_prev: np.ndarray) -> np.ndarray:
    """The (n, len(FEATURES)) feature matrix; shared by training and inference so both see
    the same transformation. No leader (gap inf/NaN) = a leader at ``GAP_MAX`` driving at
    the own speed: the training data always has a leader, so that is the nearest thing
    the net has seen to a free road."""
    v = np.asarray(v, dtype=float).ravel()
    gap = np.broadcast_to(np.asarray(gap, dtype=float), v.shape)
    v_lead = np.broadcast_to(np.asarray(v_lead, dtype=float), v.shape)
    a_prev = np.broadcast_to(np.asarray(a_prev, dtype=float), v.shape)
    free = ~np.isfinite(gap) | ~np.isfinite(v_lead)
    g = np.clip(np.where(free, GAP_MAX, gap), 0.0, GAP_MAX)
    dv = np.where(free, 0.0, v_lead - v)
    thw = np.clip(g / np.maximum(v, V_FLOOR), 0.0, THW_MAX)
    return np.column_stack([v, g, dv, thw, a_prev])


def standardise(x: np.ndarray, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
    return (x - mean) / std


def unstandardise(z: np.ndarray, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
    return z * std + mean


@dataclass
class MLPModel:
    """A feed-forward net plus its scalers; ``predict`` is the whole policy before clipping.

    ``weights[i]`` has shape (inputs, outputs) as in scikit-learn's ``coefs_``; the output
    layer is linear and predicts the standardised acceleration.
    """

    weights: list[np.ndarray]
    biases: list[np.ndarray]
    activation: str
    x_mean: np.ndarray
    x_std: np.ndarray
    y_mean: float
    y_std: float
    feature_names: tuple[str, ...] = FEATURES
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def n_parameters(self) -> int:
        return int(sum(w.size for w in self.weights) + sum(b.size for b in self.biases))

    def predict_features(self, x: np.ndarray) -> np.ndarray:
        """Raw (unclipped) acceleration for a feature matrix from :func:`features`."""
        act = ACTIVATIONS[self.activation]
        h = standardise(np.asarray(x, dtype=float), self.x_mean, self.x_std)
        for w, b in zip(self.weights[:-1], self.biases[:-1]):
            h = act(h @ w + b)
        z = h @ self.weights[-1] + self.biases[-1]
        return unstandardise(z[:, 0], self.y_mean, self.y_std)

    def accel(self, v: np.ndarray, gap: np.ndarray, v_lead: np.ndarray,
              a_prev: np.ndarray) -> np.ndarray:
        """Acceleration per vehicle, clipped to the physical range [A_MIN, A_MAX] only."""
        return np.clip(self.predict_features(features(v, gap, v_lead, a_prev)), A_MIN, A_MAX)


# --------------------------------------------------------------------------- file format

def _npy_bytes(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.array(a, order="C"), allow_pickle=False)  # keeps 0-d
    return buf.getvalue()


def save_model(model: MLPModel, path: str | Path) -> None:
    """Write ``model`` as an .npz that ``np.load`` reads, atomically and byte-reproducibly
    (``np.savez`` stamps the wall-clock time into the zip; here every entry is dated
    1980-01-01 so the same model gives the same bytes)."""
    arrays: dict[str, np.ndarray] = {
        "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
        "n_layers": np.array(len(model.weights), dtype=np.int64),
        "activation": np.array(model.activation),
        "feature_names": np.array(list(model.feature_names)),
        "x_mean": np.asarray(model.x_mean, dtype=np.float64),
        "x_std": np.asarray(model.x_std, dtype=np.float64),
        "y_mean": np.array(model.y_mean, dtype=np.float64),
        "y_std": np.array(model.y_std, dtype=np.float64),
        "meta_json": np.array(json.dumps(model.meta, sort_keys=True, indent=1)),
    }
    for i, (w, b) in enumerate(zip(model.weights, model.biases)):
        arrays[f"W{i}"] = np.asarray(w, dtype=np.float64)
        arrays[f"b{i}"] = np.asarray(b, dtype=np.float64)
    write_npz(arrays, path)


def write_npz(arrays: dict[str, np.ndarray], path: str | Path) -> None:
    """``arrays`` as an .npz that ``np.load`` reads, atomically and byte-reproducibly: every
    entry dated 1980-01-01, in sorted order (shared by the learned predictor's file)."""
    with atomic_file(path) as tmp:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for name in sorted(arrays):
                info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zf.writestr(info, _npy_bytes(arrays[name]))


def read_npz(path: Path, what: str) -> dict[str, np.ndarray]:
    """Every array of the .npz ``path`` (no pickles); a missing or unreadable file is an
    InputError naming ``what`` it should have been."""
    if not path.is_file():
        raise InputError(f"no such {what} file", file=path)
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except Exception as exc:  # zipfile.BadZipFile, ValueError, OSError ...
        raise InputError(f"not a {what} (.npz) file: {type(exc).__name__}: {exc}",
                         file=path) from None


def model_arrays(path: Path, what: str, version: int) -> Callable[[str], np.ndarray]:
    """The arrays of a model file as ``need(name)`` (a missing array is an InputError naming
    it), after checking its ``format_version`` is ``version``: the start every model loader
    (this black box, :mod:`sumo_pf.models.learned`) shares."""
    arrays = read_npz(path, what)

    def need(name: str) -> np.ndarray:
        if name not in arrays:
            raise InputError(f"model file lacks the array {name!r}", file=path, column=name)
        return arrays[name]

    try:
        found = int(need("format_version"))
    except (TypeError, ValueError) as exc:
        raise InputError(f"malformed {what} file: {exc}", file=path) from None
    if found != version:
        raise InputError(f"model format version {found}, this sumo-pf reads {version}",
                         file=path, column="format_version")
    return need


def load_model(path: str | Path | None = None) -> MLPModel:
    """Read a model file; anything missing, mis-shaped or non-finite is an InputError
    (a policy that silently outputs NaN would poison a whole benchmark run)."""
    path = Path(path) if path is not None else DEFAULT_MODEL
    need = model_arrays(path, "black-box model", FORMAT_VERSION)
    try:
        n_layers = int(need("n_layers"))
        activation = str(need("activation"))
        names = tuple(str(s) for s in need("feature_names"))
        x_mean, x_std = need("x_mean").astype(float), need("x_std").astype(float)
        y_mean, y_std = float(need("y_mean")), float(need("y_std"))
        meta = json.loads(str(need("meta_json")))
        weights = [need(f"W{i}").astype(float) for i in range(n_layers)]
        biases = [need(f"b{i}").astype(float) for i in range(n_layers)]
    except InputError:
        raise
    except (TypeError, ValueError) as exc:
        raise InputError(f"malformed black-box model file: {exc}", file=path) from None
    if activation not in ACTIVATIONS:
        raise InputError(f"unknown activation {activation!r}; known: {', '.join(ACTIVATIONS)}",
                         file=path, column="activation")
    if names != FEATURES:
        raise InputError(f"model expects features {list(names)}, this sumo-pf computes "
                         f"{list(FEATURES)}", file=path, column="feature_names")
    n_in = len(FEATURES)
    if x_mean.shape != (n_in,) or x_std.shape != (n_in,) or not (x_std > 0).all():
        raise InputError("feature scaler must hold one mean and one positive std per feature",
                         file=path, column="x_std")
    if not y_std > 0:
        raise InputError("target scaler std must be positive", file=path, column="y_std")
    width = n_in
    for i, (w, b) in enumerate(zip(weights, biases)):
        if w.ndim != 2 or w.shape[0] != width or b.shape != (w.shape[1],):
            raise InputError(f"layer {i} has shapes {w.shape} / {b.shape}, expected "
                             f"({width}, k) / (k,)", file=path, column=f"W{i}")
        width = w.shape[1]
    if width != 1:
        raise InputError(f"the last layer has {width} outputs, expected 1", file=path,
                         column=f"W{n_layers - 1}")
    for name, a in (("x_mean", x_mean), ("x_std", x_std), *[(f"W{i}", w) for i, w in enumerate(weights)],
                    *[(f"b{i}", b) for i, b in enumerate(biases)]):
        if not np.isfinite(a).all():
            raise InputError("holds a non-finite number", file=path, column=name)
    if not (np.isfinite(y_mean) and np.isfinite(y_std)):
        raise InputError("target scaler is not finite", file=path, column="y_mean")
    return MLPModel(weights, biases, activation, x_mean, x_std, y_mean, y_std, names, meta)


# --------------------------------------------------------------------------- the policy

class BlackBoxPolicy:
    """The cloned policy as a closed-loop driver model: stateless, vectorised over targets.

    ``prepare`` keeps nothing from the history (the net sees only the current step); the
    observation arrays are per target vehicle.
    """

    name = "blackbox"

    def __init__(self, model: MLPModel | str | Path | None = None) -> None:
        self.model = model if isinstance(model, MLPModel) else load_model(model)

    def prepare(self, history_tracks: Any = None, target_ids: Sequence[int] | None = None,
                rng: np.random.Generator | None = None) -> None:
        """Nothing to estimate: behaviour cloning learned one policy for all drivers."""

    def accelerations(self, v: np.ndarray, gap: np.ndarray, v_lead: np.ndarray,
                      a_prev: np.ndarray, dt: float | None = None) -> np.ndarray:
        """Next acceleration per target (m/s^2), in [A_MIN, A_MAX]; ``dt`` is unused (the
        net was trained at the data's 0.1 s and outputs an acceleration, not a speed)."""
        return self.model.accel(v, gap, v_lead, a_prev)


def follow_recorded_leader(accel: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray],
                           x_lead: np.ndarray, v_lead: np.ndarray, leader_length: float,
                           x0: np.ndarray, v0: np.ndarray, a0: np.ndarray,
                           dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drive followers behind recorded leaders with ``accel(v, gap, v_lead, a_prev)``.

    ``x_lead``/``v_lead`` are (steps, pairs) front-bumper positions and speeds (or (steps,)
    for one pair); ``leader_length`` a scalar, (steps,) or (steps, pairs); the follower
    starts at ``x0, v0, a0`` (pairs,). Kinematics are SUMO's ballistic update
    (``idm.step``) with only SUMO's physical clamps (a >= -9, v >= 0): a crash is left
    to happen. Returns follower x, v, a of shape (steps, pairs).
    """
    x_lead = np.asarray(x_lead, dtype=float)
    v_lead = np.asarray(v_lead, dtype=float)
    if x_lead.ndim == 1:
        x_lead, v_lead = x_lead[:, None], v_lead[:, None]
    n = x_lead.shape[0]
    xs = np.empty_like(x_lead)
    vs = np.empty_like(x_lead)
    acc = np.zeros_like(x_lead)
    x = np.broadcast_to(np.asarray(x0, dtype=float), x_lead.shape[1:]).copy()
    v = np.broadcast_to(np.asarray(v0, dtype=float), x_lead.shape[1:]).copy()
    a_prev = np.broadcast_to(np.asarray(a0, dtype=float), x_lead.shape[1:]).copy()
    length = np.asarray(leader_length, dtype=float)
    length = length.reshape(-1, 1) if length.ndim == 1 and len(length) == n and n > 1 else length
    length = np.broadcast_to(length, x_lead.shape)
    for k in range(n):  # time steps are sequential; vehicles are vectorised
        xs[k], vs[k] = x, v
        gap = x_lead[k] - length[k] - x
        a = clamp_accel(accel(v, gap, v_lead[k], a_prev), v, dt)
        acc[k] = a
        x, v = step(x, v, a, dt)
        a_prev = a
    return xs, vs, acc


# --------------------------------------------------------------------------- training data

def speeds_from_positions(x: np.ndarray, dt: float, window: int = 9, order: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Lightly smoothed positions and their derivative (Savitzky-Golay, 0.9 s at 10 Hz):
    the learning target must be consistent with how positions move, and the recorded
    speed column is not exactly the derivative of the recorded positions."""
    from scipy.signal import savgol_filter

    x = np.asarray(x, dtype=float)
    w = min(window, len(x) - (1 - len(x) % 2))  # odd and <= len
    if w <= order:
        raise ValueError(f"need more than {order} samples to differentiate, got {len(x)}")
    return (savgol_filter(x, w, order, mode="interp"),
            savgol_filter(x, w, order, deriv=1, delta=dt, mode="interp"))


def pair_samples(x_follower: np.ndarray, x_leader: np.ndarray, leader_length: float | np.ndarray,
                 dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Behaviour-cloning samples of one recorded pair (SI, front bumpers): features at
    step t (rows t = 1 .. n-2) and the target a_t = (v_{t+1} - v_t) / dt, the acceleration
    that, integrated, reproduces the next recorded speed."""
    xf, vf = speeds_from_positions(x_follower, dt)
    xl, vl = speeds_from_positions(x_leader, dt)
    a = np.diff(vf) / dt  # a[t] moves v[t] -> v[t+1]
    gap = xl - np.asarray(leader_length, dtype=float) - xf
    t = np.arange(1, len(xf) - 1)
    return features(vf[t], gap[t], vl[t], a[t - 1]), a[t]
