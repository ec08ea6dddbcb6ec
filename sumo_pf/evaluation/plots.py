"""The run's figures from its metrics dict.

Figures are regenerated from metrics.json, never edited by hand: RMSE over time (honest
RMSE beside the paper's mean error), the cumulative undesirable events (paper Fig. 5) and
several runs' RMSE on one figure (``sumo-pf compare``).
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


#: events_per_step key -> legend label (cumulative counts over the horizon)
EVENT_LABELS = {"collisions": "collision events", "collisions_target": "collision events with a target",
                "collision_vehicle_steps": "vehicle-steps in collision",
                "collision_vehicle_steps_target": "target vehicle-steps in collision",
                "offroad": "off-road (vehicle-steps)", "hard_brakes": "hard braking (vehicle-steps)",
                "emergency_braking": "SUMO emergency braking"}
#: the kinds of event named when none happened
EVENT_KINDS = {"collisions": "collisions", "offroad": "off-road", "hard_brakes": "hard braking",
               "emergency_braking": "SUMO emergency braking"}


def cumulative_events(m: Mapping[str, Any], path: str | Path) -> None:
    """The undesirable events that happened, cumulative over the horizon, one line each;
    a series that stayed at zero is named in the title instead of drawn (five zero lines
    on a -0.04..0.04 axis said nothing), and a run without events says "no events"."""
    t = _time(m)
    fig = new_figure(figsize=(5.5, 3.4), constrained_layout=True)
    ax = fig.subplots()
    series = {k: v for k, v in m["events_per_step"].items() if k in EVENT_LABELS}
    happened = {k: v for k, v in series.items() if v and max(v) > 0}
    zero = [EVENT_KINDS[k] for k in series if k in EVENT_KINDS and k not in happened]
    for key, values in happened.items():
        ax.step(t, values, where="post", label=f"{EVENT_LABELS[key]}: {max(values)}")
    horizon = t[-1] if t else 0.0
    ax.set(xlabel="time after t0 (s)", ylabel="cumulative count", xlim=(0, horizon or 1))
    title = f"undesirable events: {m.get('model', '')}"
    if happened:
        ax.set_ylim(0, max(max(v) for v in happened.values()) * 1.15)
        ax.yaxis.get_major_locator().set_params(integer=True)
        ax.legend(fontsize=8, loc="upper left")
        ax.grid(alpha=0.3)
        if zero:
            title += "\nnone: " + ", ".join(zero)
    else:
        ax.set_yticks([])
        ax.text(0.5, 0.5, f"no events in the {horizon:g} s horizon\n({', '.join(zero)}: all 0)",
                ha="center", va="center", transform=ax.transAxes, fontsize=9)
    ax.set_title(title, fontsize=9)
    fig.savefig(path, dpi=100, metadata=_META)


def label(m: Mapping[str, Any]) -> str:
    """A run's name in a comparison: its model, and the others' condition when simulated."""
    others = m.get("others", "replay")
    return m.get("model", "?") + ("" if others == "replay" else f" (others {others})")


def compare_figure(runs: list[Mapping[str, Any]], path: str | Path) -> None:
    """Several runs of the same targets on one figure: position and speed RMSE over the
    horizon, one line per run (a dashed grey line for constant speed, the usual baseline)."""
    fig = new_figure(figsize=(9, 3.6), constrained_layout=True)
    ax1, ax2 = fig.subplots(1, 2)
    for m in runs:
        t = _time(m)
        style = {"color": "0.4", "ls": "--"} if m.get("model") == "const-speed" else {}
        ax1.plot(t, m["rmse_position_m"], label=label(m), **style)
        ax2.plot(t, m["rmse_speed_mps"], label=label(m), **style)
    ax1.set(xlabel="time after t0 (s)", ylabel="position RMSE (m)")
    ax2.set(xlabel="time after t0 (s)", ylabel="speed RMSE (m/s)")
    for ax in (ax1, ax2):
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    m = runs[0]
    fig.suptitle(f"{m.get('scenario', '')}: the same {len(m.get('targets', []))} targets from "
                 f"t0 = {m.get('t0', 0):.1f} s (seed {m.get('seed', '')})", fontsize=10)
    fig.savefig(path, dpi=100, metadata=_META)
