"""The page of ``sumo-pf validate``: REPORT.md and its figures, from the metrics and samples.

Generated, never edited by hand. Figures use the object-oriented matplotlib API on their
own Agg canvases (:func:`sumo_pf.evaluation.plots.new_figure`), like the benchmark's.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np

from sumo_pf.evaluation.plots import _META, new_figure
from sumo_pf.evaluation.validation import GOAL_RATIO, METRICS, MODEL_TEXT, MODELS, Measures

_COLOURS = {"recorded": "black", "per-driver": "tab:blue", "distribution": "tab:cyan",
            "population": "tab:green", "sumo-default": "tab:red", "idm-default": "tab:orange"}


def _style(name: str) -> dict[str, Any]:
    return {"color": _COLOURS.get(name, "grey"), "lw": 2.2 if name in ("recorded", "per-driver") else 1.3,
            "ls": "-" if name in ("recorded", "per-driver", "distribution") else "--"}


def _ecdf(ax: Any, x: np.ndarray, label: str, clip: float | None = None) -> None:
    x = np.sort(np.asarray(x, float)[np.isfinite(x)])
    if clip is not None:
        x = x[x <= clip]
    if len(x):
        ax.step(x, np.arange(1, len(x) + 1) / len(x), where="post", label=label, **_style(label))


def fig_distributions(rec: Measures, sims: Mapping[str, Measures], path: Path) -> None:
    """Empirical CDFs of speed, time headway, space gap and travel time."""
    fig = new_figure(figsize=(11, 7.2), constrained_layout=True)
    axes = fig.subplots(2, 2).ravel()
    clips = {"headway": 8.0, "gap": 80.0}
    for ax, key in zip(axes, ("speed", "headway", "gap", "travel_time")):
        _ecdf(ax, rec.samples[key], "recorded", clips.get(key))
        for m, s in sims.items():
            _ecdf(ax, s.samples[key], m, clips.get(key))
        text, unit = METRICS[key]
        ax.set(xlabel=f"{text} ({unit})" + (f", up to {clips[key]:g}" if key in clips else ""),
               ylabel="cumulative fraction")
        ax.grid(alpha=0.3)
        if not len(rec.samples[key]):
            ax.text(0.5, 0.5, "no vehicle crossed the section", transform=ax.transAxes, ha="center")
    axes[0].legend(fontsize=8)
    fig.savefig(path, dpi=90, metadata=_META)


def fig_per_lane(rec: Measures, sims: Mapping[str, Measures], path: Path) -> None:
    """Time-headway CDF per lane: recorded, our per-driver types and SUMO's default."""
    lanes = sorted(rec.per_lane["headway"])
    n = max(1, len(lanes))
    cols = min(4, n)
    rows = int(np.ceil(n / cols))
    fig = new_figure(figsize=(3.0 * cols, 2.6 * rows), constrained_layout=True)
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    for ax, lane in zip(axes, lanes):
        _ecdf(ax, rec.per_lane["headway"][lane], "recorded", 8.0)
        for m in ("per-driver", "sumo-default"):
            if m in sims:
                _ecdf(ax, sims[m].per_lane["headway"].get(lane, np.zeros(0)), m, 8.0)
        ax.set(title=f"lane {lane} (0 = rightmost)", xlabel="time headway (s)")
        ax.grid(alpha=0.3)
    for ax in axes[len(lanes):]:
        ax.set_visible(False)
    axes[0].legend(fontsize=7)
    fig.savefig(path, dpi=90, metadata=_META)


def fig_fundamental(rec: Measures, sims: Mapping[str, Measures], bin_s: float, path: Path) -> None:
    """Flow against density per time bin (the fundamental diagram), and both over time."""
    fig = new_figure(figsize=(12, 3.8), constrained_layout=True)
    ax0, ax1, ax2 = fig.subplots(1, 3)
    t = (np.arange(len(rec.series["flow"])) + 0.5) * bin_s
    for name, m in [("recorded", rec), *sims.items()]:
        st = _style(name)
        ax0.plot(m.series["density"], m.series["flow"], "o", ms=4 if name == "recorded" else 3,
                 color=st["color"], label=name)
        ax1.plot(t, m.series["flow"], **st, label=name)
        ax2.plot(t, m.series["density"], **st, label=name)
    ax0.set(xlabel="density (veh/km, all lanes)", ylabel="flow (veh/h, all lanes)",
            title=f"fundamental diagram, {bin_s:g} s bins")
    ax1.set(xlabel="time from the scenario start (s)", ylabel="flow (veh/h)")
    ax2.set(xlabel="time from the scenario start (s)", ylabel="density (veh/km)")
    for ax in (ax0, ax1, ax2):
        ax.grid(alpha=0.3)
    ax0.legend(fontsize=7)
    fig.savefig(path, dpi=90, metadata=_META)


def fig_lane_changes(result: Mapping[str, Any], path: Path) -> None:
    """Total lane changes in the section: recorded and per study (mean over seeds)."""
    models = [m for m in MODELS if m in result["models"]]
    first = result["runs"][models[0]][0]["distances"]["lane_changes"]
    vals = [first["total_recorded"]] + [float(np.mean(result["models"][m]["lane_changes_total"]))
                                        for m in models]
    names = ["recorded", *models]
    fig = new_figure(figsize=(6.5, 3.2), constrained_layout=True)
    ax = fig.subplots()
    ax.bar(names, vals, color=[_COLOURS.get(n, "grey") for n in names])
    ax.set(ylabel="lane changes in the section")
    ax.tick_params(axis="x", labelsize=8, rotation=15)
    ax.grid(alpha=0.3, axis="y")
    fig.savefig(path, dpi=90, metadata=_META)


def _cell(d: Mapping[str, Any] | None, nd: int) -> str:
    if not d:
        return "n/a"
    if abs(d["max"] - d["min"]) < 10 ** -(nd + 1):
        return f"{d['mean']:.{nd}f}"
    return f"{d['mean']:.{nd}f} [{d['min']:.{nd}f}, {d['max']:.{nd}f}]"


def distance_table(result: Mapping[str, Any], dname: str) -> str:
    models = [m for m in MODELS if m in result["models"]]
    head = "| quantity | " + " | ".join(models) + " |\n|---|" + "---|" * len(models) + "\n"
    lines = []
    for k, (text, unit) in METRICS.items():
        unit_txt = f" ({unit})" if dname == "wasserstein" and unit != "1" else ""
        cells = [_cell(result["models"][m][k][dname], 3 if dname == "ks" else 2) for m in models]
        lines.append(f"| {text}{unit_txt} | " + " | ".join(cells) + " |")
    return head + "\n".join(lines) + "\n"


def per_lane_table(result: Mapping[str, Any], key: str) -> str:
    """KS per lane (first seed of each model)."""
    models = [m for m in MODELS if m in result["models"]]
    lanes = sorted(result["runs"][models[0]][0]["distances"][f"{key}_per_lane"], key=int)
    head = "| lane | n recorded | " + " | ".join(models) + " |\n|---|---|" + "---|" * len(models) + "\n"
    lines = []
    for lane in lanes:
        d0 = result["runs"][models[0]][0]["distances"][f"{key}_per_lane"][lane]
        cells = []
        for m in models:
            ks = result["runs"][m][0]["distances"][f"{key}_per_lane"][lane]["ks"]
            cells.append("n/a" if ks is None else f"{ks:.3f}")
        lines.append(f"| {lane} | {d0['n_recorded']} | " + " | ".join(cells) + " |")
    return head + "\n".join(lines) + "\n"


def markdown(result: Mapping[str, Any], figs: list[tuple[str, str]]) -> str:
    from sumo_pf._version import __version__

    info, g = result["info"], result["goal"]
    models = [m for m in MODELS if m in result["models"]]
    out = [f"# Does the calibrated SUMO study reproduce the recording? {info['scenario']}\n",
           "Generated by `sumo-pf validate` (sumo-pf " + __version__ + "); do not edit by hand.",
           f"Command: `{info['command']}`\n" if info.get("command") else "",
           f"Every recorded vehicle ({info['vehicles']}) departs at its first recorded frame, "
           "lane, position and speed; SUMO drives it from then on with the type of the study. "
           f"{info['with_own_type']} vehicles have their own type in the type file; "
           f"**{info['from_distribution']} do not and draw from the distribution** "
           f"({info['distribution']}). {info['types_not_in_scenario']} type(s) of the file name "
           "no vehicle of this scenario.\n",
           f"Measured inside the recorded section s = {info['section_m'][0]:.1f} .. "
           f"{info['section_m'][1]:.1f} m over {info['duration_s']:.1f} s (step {info['dt']:g} s, "
           f"lane speed limit {info['lane_speed']:g} m/s); flow and density in "
           f"{info['bin_s']:g} s bins; random studies over seeds {', '.join(map(str, info['seeds']))} "
           "(mean [min, max]).\n",
           "## The studies\n"]
    out += [f"- **{m}**: {MODEL_TEXT[m]}" for m in models]
    out.append("\n## Kolmogorov-Smirnov statistic (0 = same distribution, 1 = disjoint)\n")
    out.append(distance_table(result, "ks"))
    out.append("## Wasserstein-1 distance (in the quantity's unit)\n")
    out.append(distance_table(result, "wasserstein"))
    out.append(f"## Goal: our per-driver types at most {GOAL_RATIO:g} x SUMO default's distance\n")
    out.append("| distance | ours | SUMO default | ratio | met |\n|---|---|---|---|---|")
    for name, c in g["checks"].items():
        out.append(f"| {name} | n/a | n/a | n/a | no |" if c is None else
                   f"| {name} | {c['ours']:.3f} | {c['sumo_default']:.3f} | {c['ratio']:.2f} | "
                   f"{'yes' if c['met'] else 'no'} |")
    out.append(f"\nGoal {'met' if g['met'] else 'NOT met'} on this scene.\n")
    out.append("## Per lane (KS, first seed)\n")
    out.append("Time headway:\n")
    out.append(per_lane_table(result, "headway"))
    out.append("Space gap:\n")
    out.append(per_lane_table(result, "gap"))
    out.append("## Events in SUMO\n")
    out.append("Per seed. *Fast departures*: vehicles whose recorded speed is above their type's "
               "top speed (SUMO warns, departs them at the recorded speed and brakes them to it "
               "at once); a draw from the distribution only picks types that admit the vehicle's "
               "recorded speed, *no admissible type*: vehicles for which none did (given the "
               "fastest).\n")
    out.append("| study | collisions (distinct pairs) | emergency braking warnings | fast departures | no admissible type | lane changes |\n|---|---|---|---|---|---|")
    for m in models:
        r = result["models"][m]
        out.append(f"| {m} | {', '.join(map(str, r['collisions']))} | "
                   f"{', '.join(map(str, r['emergency_braking']))} | "
                   f"{', '.join(map(str, r['departure_above_desired']))} | "
                   f"{', '.join(map(str, r['no_admissible_type']))} | "
                   f"{', '.join(map(str, r['lane_changes_total']))} |")
    out.append("")
    for title, name in figs:
        out.append(f"## {title}\n\n![{title}]({name})\n")
    out.append("## Re-running a study in plain SUMO\n")
    out.append("The studies' files are in `study/` (one route file per seed where the "
               "distribution is drawn): `sumo -n NET -a TYPES -r study/MODEL.rou.xml "
               f"--step-length {info['dt']:g} --step-method.ballistic true --lanechange.overtake-right "
               "true --default.speeddev 0 --collision.action warn --time-to-teleport -1` with TYPES "
               "the type file (per-driver, distribution) or `study/MODEL.add.xml`.\n")
    return "\n".join(out)


def write_page(tmp: Path, result: Mapping[str, Any], rec: Measures,
               sims: Mapping[str, Measures]) -> None:
    """REPORT.md and its figures into ``tmp`` (the caller's atomic folder)."""
    figs = [("Distributions (speed, time headway, space gap, travel time)", "fig_distributions.png"),
            ("Time headway per lane", "fig_headway_lanes.png"),
            ("Fundamental diagram, flow and density over time", "fig_fundamental.png"),
            ("Lane changes", "fig_lane_changes.png")]
    fig_distributions(rec, sims, tmp / figs[0][1])
    fig_per_lane(rec, sims, tmp / figs[1][1])
    fig_fundamental(rec, sims, result["info"]["bin_s"], tmp / figs[2][1])
    fig_lane_changes(result, tmp / figs[3][1])
    (tmp / "REPORT.md").write_text(markdown(result, figs), encoding="utf-8")
