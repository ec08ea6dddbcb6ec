"""What a prediction leaves behind: metrics.json, trajectories.parquet, fcd.xml, run.log,
the plots and others.add.xml, written atomically into one folder.

Why the care with bytes: the same run must give the same files (the benchmark and the
determinism tests compare them), so metrics.json has a fixed key order and no NaN, and
SUMO's FCD loses its "generated on <date>" comment. The run's timings (``runtime_s``, which
differ between identical runs) go to timings.json beside it, so metrics.json is the same
bytes for the same run.
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from sumo_pf.atomic import atomic_dir
from sumo_pf.evaluation.targets import Selection

if TYPE_CHECKING:
    from sumo_pf.evaluation.closed_loop import Simulated

#: the keys of the metrics that hold wall-clock times: timings.json, not metrics.json
TIMING_KEYS = ("runtime_s",)
#: the keys metrics.json starts with, in this order; the others follow as computed
_FIRST = ("model", "scenario", "seed", "dt", "t0", "t0_frame", "t0_time", "history", "horizon",
          "steps", "targets")


@dataclass
class Prediction:
    """Everything a prediction produced. ``metrics`` is what goes to metrics.json."""

    metrics: dict[str, Any]
    trajectories: pd.DataFrame
    selection: Selection
    log: str = ""
    controller_info: dict[str, Any] = field(default_factory=dict)
    fcd: bytes | None = None  # SUMO's FCD output of the whole scene
    others_xml: str | None = None  # the others' vTypes (--others idm), as loaded into SUMO


def trajectories(sel: Selection, sim: "Simulated", rec: dict[str, np.ndarray],
                 err_pos: np.ndarray, err_v: np.ndarray, dt: float,
                 first_frame: int = 0) -> pd.DataFrame:
    """One row per (step, target): what SUMO showed, the command, the recording, the errors.
    ``time`` is seconds from the scenario's start (``first_frame``), the clock of every
    time option and of fcd.xml; ``recording_time`` is the recording's own clock."""
    S, L = sim.states, sim.labels
    H1, n = S["x"].shape
    step = np.repeat(np.arange(H1), n)
    cmd = np.full((H1, n), np.nan)
    if sim.accel_cmd is not None:
        cmd[:-1] = sim.accel_cmd
    return pd.DataFrame({
        "vehicle_id": np.tile(np.asarray(sel.targets, dtype=np.int64), H1),
        "step": step, "frame": step + sel.t0_frame,
        "time": np.round((step + sel.t0_frame - first_frame) * dt, 9),
        "recording_time": np.round((step + sel.t0_frame) * dt, 9),
        "s_sim": S["x"].ravel(), "d_sim": S["y"].ravel(), "v_sim": S["v"].ravel(),
        "a_sim": S["a"].ravel(), "lane_sim": L["lane"].ravel(),
        "leader_sim": L["leader"].ravel(), "gap_sim": S["gap"].ravel(),
        "v_lead_sim": S["v_lead"].ravel(), "a_cmd": cmd.ravel(),
        "s_rec": rec["s"].ravel(), "d_rec": rec["d"].ravel(), "v_rec": rec["v"].ravel(),
        "lane_rec": rec["lane"].ravel().astype(np.int64),
        "error_position_m": err_pos.ravel(), "error_speed_mps": err_v.ravel(),
    })


def strip_generated(xml: bytes) -> bytes:
    """Drop SUMO's leading "generated on <date>" comment (it also names temporary paths),
    so the same run gives the same bytes."""
    start = xml.find(b"<!-- generated on")
    if start < 0:
        return xml
    end = xml.find(b"-->", start)
    return xml[:start] + xml[end + 3:].lstrip(b"\n")


_FCD_TIME = re.compile(rb'<timestep time="([0-9.eE+-]+)"')


def fcd_on_scenario_clock(xml: bytes, dt: float, first_frame: int) -> bytes:
    """SUMO's FCD of a run with each ``<timestep time=...>`` in seconds from the scenario's
    start, the clock of trajectories.parquet and of the scenario's own FCD.

    Why a relabel: the run's SUMO starts one step before t0 (its first step inserts the
    recorded states at t0, :mod:`sumo_pf.evaluation.closed_loop`), and SUMO labels a
    step's output with the time the step started, so its label for frame f is
    ``(f - 1) * dt``: one step behind the state it shows. The label keeps SUMO's
    number of decimals (more when dt needs them)."""
    def relabel(m: re.Match[bytes]) -> bytes:
        text = m.group(1).decode()
        frame = int(round(float(text) / dt)) + 1
        decimals = max(len(text.partition(".")[2]), _decimals(dt))
        return b'<timestep time="%s"' % f"{(frame - first_frame) * dt:.{decimals}f}".encode()
    return _FCD_TIME.sub(relabel, xml)


def _decimals(dt: float) -> int:
    """Decimals that write every multiple of ``dt`` exactly (0.1 -> 1, 0.04 -> 2)."""
    for k in range(10):
        if abs(round(dt * 10**k) - dt * 10**k) < 1e-9:
            return k
    return 10


def log_header(scenario: Any, sel: Selection, ctrl: Any, others: str) -> str:
    """The lines run.log starts with, before SUMO's own warnings."""
    return (f"# sumo-pf run: scenario {getattr(scenario, 'name', '')}, model "
            f"{getattr(ctrl, 'name', ctrl)}, others {others}\n"
            f"# t0 frame {sel.t0_frame}, history {sel.history_steps} steps, horizon "
            f"{sel.horizon_steps} steps, {len(sel.targets)} target(s) of {sel.eligible} eligible: "
            f"{list(sel.targets)}\n# SUMO's warnings follow\n")


def jsonable(x: Any) -> Any:
    """``x`` with numpy scalars and arrays as plain Python (keys as text)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    return x


def ordered(m: dict[str, Any]) -> dict[str, Any]:
    """``m`` with the description keys first (:data:`_FIRST`)."""
    return {**{k: m[k] for k in _FIRST if k in m}, **{k: v for k, v in m.items() if k not in _FIRST}}


def metrics_json(m: dict[str, Any]) -> str:
    """metrics.json text: fixed key order, NaN refused (it is not JSON)."""
    return json.dumps(jsonable(m), indent=1, allow_nan=False) + "\n"


def write_outputs(result: Prediction, out: str | Path, force: bool = False) -> Path:
    """Write metrics.json, timings.json, trajectories.parquet, fcd.xml, run.log, the plots
    and (with --others idm) others.add.xml into ``out`` atomically (a failure leaves no
    partial directory)."""
    from sumo_pf.evaluation import plots  # lazy: matplotlib is slow to import

    results = {k: v for k, v in result.metrics.items() if k not in TIMING_KEYS}
    timings = {k: v for k, v in result.metrics.items() if k in TIMING_KEYS}
    with atomic_dir(out, force=force) as tmp:
        (tmp / "metrics.json").write_text(metrics_json(results), encoding="utf-8")
        (tmp / "timings.json").write_text(metrics_json(timings), encoding="utf-8")
        result.trajectories.to_parquet(tmp / "trajectories.parquet", index=False)
        if result.fcd is not None:
            (tmp / "fcd.xml").write_bytes(result.fcd)
        if result.others_xml is not None:
            (tmp / "others.add.xml").write_text(result.others_xml, encoding="utf-8")
        (tmp / "run.log").write_text(result.log, encoding="utf-8")
        plots.rmse_over_time(result.metrics, tmp / "rmse.png")
        plots.cumulative_events(result.metrics, tmp / "events.png")
    return Path(out)
