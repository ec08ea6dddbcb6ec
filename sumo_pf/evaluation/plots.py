"""The run's figures from its metrics dict.

Figures are regenerated from metrics.json, never edited by hand: RMSE over time (honest
RMSE beside the paper's mean error) and the cumulative undesirable events (paper Fig. 5).
Each is drawn on its own Agg canvas, never through pyplot: no display is needed, and the
caller's matplotlib backend (a notebook's) is left as it was.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

#: no timestamps in the PNG metadata: same metrics -> same bytes.
_META = {"Software": None}


def new_figure(**kw: Any) -> Figure:
    """A ``Figure(**kw)`` on its own Agg canvas, unknown to pyplot (see the module doc)."""
    fig = Figure(**kw)
    FigureCanvasAgg(fig)
    return fig


def _time(m: Mapping[str, Any]) -> list[float]:
    return list(m.get("time_s") or [(k + 1) * m["dt"] for k in range(len(m["rmse_position_m"]))])


def rmse_over_time(m: Mapping[str, Any], path: str | Path) -> None:
    t = _time(m)
    fig = new_figure(figsize=(9, 3.4), constrained_layout=True)
    ax1, ax2 = fig.subplots(1, 2)
    ax1.plot(t, m["rmse_position_m"], label="RMSE")
    ax1.plot(t, m["mean_error_position_m"], "--", label="mean error (paper)")
    ax1.set(xlabel="time after t0 (s)", ylabel="position error (m)")
    ax2.plot(t, m["rmse_speed_mps"], label="RMSE")
    if "mean_error_speed_mps" in m:
        ax2.plot(t, m["mean_error_speed_mps"], "--", label="mean error (paper)")
    ax2.set(xlabel="time after t0 (s)", ylabel="speed error (m/s)")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"{m.get('model', '')} on {m.get('scenario', '')}: "
                 f"{len(m.get('targets', []))} targets, seed {m.get('seed', '')}", fontsize=10)
    fig.savefig(path, dpi=100, metadata=_META)


def cumulative_events(m: Mapping[str, Any], path: str | Path) -> None:
    t = _time(m)
    fig = new_figure(figsize=(5.5, 3.4), constrained_layout=True)
    ax = fig.subplots()
    labels = {"collisions": "collision events", "collision_vehicle_steps": "vehicle-steps in collision",
              "offroad": "off-road (vehicle-steps)", "hard_brakes": "hard braking (vehicle-steps)",
              "emergency_braking": "SUMO emergency braking"}
    for key, series in m["events_per_step"].items():
        ax.step(t, series, where="post", label=labels.get(key, key))
    ax.set(xlabel="time after t0 (s)", ylabel="cumulative count",
           title=f"undesirable events: {m.get('model', '')}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=100, metadata=_META)
