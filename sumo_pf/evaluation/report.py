"""The benchmark's report: results.csv, REPORT.md and its figures, from a BenchResult.

Nothing here is edited by hand: ``sumo-pf bench`` regenerates every table and figure.
The honest table (a real RMSE over the targets of each scenario at 5 s; mean and standard
deviation over scenarios) stands first; the paper's own metric (mean Euclidean error,
+- half the range over scenarios) stands beside the paper's published numbers.
"""
from __future__ import annotations

import json
import platform
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sumo_pf.atomic import atomic_dir
from sumo_pf.evaluation.results import MODELS, BenchResult
from sumo_pf.models.lateral import CONST_DEFAULTS as _CONST_LATERAL


#: the paper's Table I (NGSIM and highD, 5 s, its metric): position / speed per model.
PUBLISHED: dict[str, dict[str, tuple[float, float]]] = {
    "ngsim": {"idm-pf": (5.90, 2.12), "idm-default": (27.78, 10.72), "blackbox": (10.42, 3.52),
              "const-speed": (6.24, 2.22), "const-accel": (12.64, 5.03), "idm-nlfit": (7.34, 2.69)},
    "highd": {"idm-pf": (8.02, 2.14), "idm-default": (18.30, 4.59), "blackbox": (13.63, 2.94),
              "const-speed": (2.42, 0.94), "const-accel": (11.01, 4.39), "idm-nlfit": (35.13, 10.05)},
}
WHY_DIFFERENT = (
    "The published numbers are not comparable to ours, for reasons found in the paper's own "
    "code (../shared/notes/paper-vs-code.md): its \"ours\" row is a deterministic IDM with the "
    "desired speed set to each vehicle's initial speed, not the particle filter; it estimated on "
    "the same window it evaluated on; its \"RMSE\" is a mean Euclidean error and its \"+-\" half "
    "the range over 15 scenarios picked where constant speed did worse (\"seeds with cv "
    "higher\"); non-sampled vehicles were deleted and IDM collisions were hard-coded zeros. "
    "Here scenarios and targets are drawn from a declared seed, estimation uses only the 3 s "
    "before t0, the other vehicles are replayed from the data (or all simulated, the "
    "'@all-sim' rows), and every counter is read from SUMO's state.")
#: the event totals of the summary (results.csv's names): collisions with a target (the
#: model's, collider / victim) apart from collisions between two non-targets, off-road and
#: hard brakes beside the recorded baseline of the same targets.
EVENTS = ("collisions_target", "collisions_target_collider", "collisions_target_victim",
          "collision_vehicle_steps_target", "collisions_other_other",
          "collision_vehicle_steps_other_other", "offroad", "offroad_recorded", "hard_brakes",
          "hard_brakes_recorded", "emergency_braking")
#: under each table: why off-road is not a comparison column.
OFFROAD_NOTE = ("Off-road is compared in the lateral table below (targets move sideways "
                "with their model's lateral model)")


def results_frame(res: BenchResult) -> pd.DataFrame:
    """Long format, sorted, so the file is identical for any executor."""
    df = pd.DataFrame(res.rows, columns=["dataset", "scenario", "model", "metric", "value"])
    return df.sort_values(["dataset", "scenario", "model", "metric"], kind="stable").reset_index(drop=True)


def summary_table(df: pd.DataFrame) -> pd.DataFrame:
    """Per dataset and model: mean and std over scenarios of the 5 s RMSEs, event totals,
    the pooled RMSE (root of the mean square over every target of every scenario), and the
    ratio to constant speed."""
    wide = df.pivot_table(index=["dataset", "model", "scenario"], columns="metric",
                          values="value", aggfunc="first").reset_index()
    out = []
    for (ds, model), g in wide.groupby(["dataset", "model"], sort=False):
        n = g["n_targets"].to_numpy()
        row = {"dataset": ds, "model": model, "scenarios": len(g), "targets": int(n.sum())}
        for m in ("rmse_position_5s", "rmse_speed_5s"):
            x = g[m].to_numpy()
            row[f"{m}_mean"] = float(np.mean(x))
            row[f"{m}_std"] = float(np.std(x, ddof=1)) if len(x) > 1 else 0.0
            row[f"{m}_pooled"] = float(np.sqrt(np.sum(n * x * x) / n.sum()))
        for m in ("mean_error_position_5s", "mean_error_speed_5s"):
            x = g[m].to_numpy()
            row[f"{m}_mean"] = float(np.mean(x))
            row[f"{m}_halfrange"] = float((x.max() - x.min()) / 2)
        for m in EVENTS:
            if m in g:
                row[m] = int(g[m].sum())
        out.append(row)
    t = pd.DataFrame(out)
    t = t.iloc[sorted(range(len(t)), key=lambda i: (t["dataset"].iloc[i], _model_key(t["model"].iloc[i])))]
    t = t.reset_index(drop=True)
    for ds, g in t.groupby("dataset"):
        for base_name in ("const-speed", "const-speed@all-sim"):
            ref = g[g["model"] == base_name]
            if ref.empty:
                continue
            suffix = "@all-sim" if base_name.endswith("@all-sim") else ""
            for m in ("rmse_position_5s_pooled", "rmse_speed_5s_pooled"):
                sel = (t["dataset"] == ds) & t["model"].str.endswith(suffix) if suffix else \
                    (t["dataset"] == ds) & ~t["model"].str.endswith("@all-sim")
                t.loc[sel, m.replace("_pooled", "_vs_cs")] = t.loc[sel, m] / float(ref[m].iloc[0])
    return t


#: |dv| (m/s) below which a target's recorded speed change over the horizon is "steady"
DV_STEADY = 1.0
#: the per-|dv| bins in the table's order
BINS: tuple[str, ...] = ("steady", "accelerating", "braking")
BINS_SENTENCE = (
    "Each target is put in a bin by its recorded speed change over the horizon, dv = "
    "v(t0 + H) - v(t0): steady (|dv| < 1 m/s), accelerating (dv >= 1 m/s) or braking "
    "(dv <= -1 m/s); the pooled position RMSE of a bin is the root of the mean squared "
    "position error over its targets (all scenarios), 'x cs' divides it by constant "
    "speed's in the same bin and condition; 1-4 s and the targets themselves are in "
    "bins.csv and targets.csv.")


def target_frame(res: BenchResult) -> pd.DataFrame:
    """The per-target records (every history length), sorted, so the file is identical
    for any executor."""
    df = pd.DataFrame(res.targets)
    if df.empty:
        return df
    return df.sort_values(["dataset", "history", "scenario", "model", "vehicle_id"],
                          kind="stable").reset_index(drop=True)


def dv_bin(dv: np.ndarray | pd.Series) -> np.ndarray:
    """The bin of each recorded speed change (m/s); NaN (unknown) gets no bin ("")."""
    dv = np.asarray(dv, dtype=float)
    return np.where(np.abs(dv) < DV_STEADY, "steady",
                    np.where(dv >= DV_STEADY, "accelerating",
                             np.where(dv <= -DV_STEADY, "braking", "")))


def _error_columns(df: pd.DataFrame) -> list[str]:
    cols = [c for c in df.columns if c.startswith("error_position_")]
    return sorted(cols, key=lambda c: float(c[len("error_position_"):-1]))


def _pooled_errors(g: pd.DataFrame, cols: list[str]) -> dict[str, Any]:
    """Pooled RMSE (root of the mean square over the targets with a finite error) per
    checkpoint column, and the number of targets pooled at the last one."""
    out: dict[str, Any] = {"targets": 0}
    for c in cols:
        e = g[c].to_numpy(dtype=float)
        e = e[np.isfinite(e)]
        out["rmse_" + c[len("error_"):]] = float(np.sqrt(np.mean(e * e))) if e.size else np.nan
        out["targets"] = int(e.size)
    return out


def _ratio_to_cs(t: pd.DataFrame, keys: list[str], cols: list[str]) -> pd.DataFrame:
    """Adds ``<col>_vs_cs``: each row divided by constant speed's row with the same ``keys``
    in the same condition (replayed others or '@all-sim')."""
    t = t.copy()
    cond = t["model"].str.partition("@")[2]
    ref = t[t["model"].str.partition("@")[0] == "const-speed"].assign(_cond=cond)
    merged = t.assign(_cond=cond).merge(ref[keys + ["_cond"] + cols], on=keys + ["_cond"],
                                        how="left", suffixes=("", "_ref"))
    for c in cols:
        t[c + "_vs_cs"] = (merged[c] / merged[c + "_ref"]).to_numpy()
    return t


def bin_table(targets: pd.DataFrame, history: float | None = None) -> pd.DataFrame:
    """Per dataset, model and |dv| bin (at ``history``, default the longest): targets and
    pooled position RMSE at each checkpoint, and its ratio to constant speed's."""
    cols = _error_columns(targets)
    if targets.empty or not cols:
        return pd.DataFrame()
    h = float(targets["history"].max()) if history is None else float(history)
    df = targets[targets["history"] == h].assign(bin=lambda d: dv_bin(d["dv_mps"]))
    out = []
    for (ds, model), g in df.groupby(["dataset", "model"], sort=False):
        for b in BINS:
            out.append({"dataset": ds, "model": model, "bin": b,
                        **_pooled_errors(g[g["bin"] == b], cols)})
    t = pd.DataFrame(out)
    rcols = ["rmse_" + c[len("error_"):] for c in cols]
    t = _ratio_to_cs(t, ["dataset", "bin"], rcols)
    order = sorted(range(len(t)), key=lambda i: (t["dataset"].iloc[i], _model_key(t["model"].iloc[i]),
                                                 BINS.index(t["bin"].iloc[i])))
    return t.iloc[order].reset_index(drop=True)


def history_table(targets: pd.DataFrame) -> pd.DataFrame:
    """Per dataset, model and history length: the pooled position RMSE at the horizon over
    the same targets, and its ratio to constant speed's at the same history."""
    cols = _error_columns(targets)
    if targets.empty or not cols:
        return pd.DataFrame()
    last = cols[-1]
    out = [{"dataset": ds, "model": model, "history": h, **_pooled_errors(g, [last])}
           for (ds, model, h), g in targets.groupby(["dataset", "model", "history"], sort=False)]
    t = _ratio_to_cs(pd.DataFrame(out), ["dataset", "history"], ["rmse_" + last[len("error_"):]])
    order = sorted(range(len(t)), key=lambda i: (t["dataset"].iloc[i], _model_key(t["model"].iloc[i]),
                                                 t["history"].iloc[i]))
    return t.iloc[order].reset_index(drop=True)


def markdown_bins(bt: pd.DataFrame) -> str:
    """The per-|dv| bin tables, one per dataset: targets, pooled RMSE at the horizon, x cs."""
    if bt.empty:
        return ""
    last = [c for c in bt.columns if c.startswith("rmse_position_") and not c.endswith("_vs_cs")]
    last = sorted(last, key=lambda c: float(c[len("rmse_position_"):-1]))[-1]
    when = last[len("rmse_position_"):-1] + " s"
    lines = []
    for ds, g in bt.groupby("dataset", sort=True):
        head = " | ".join(f"{b}: targets | pooled pos. RMSE {when} (m) | x cs" for b in BINS)
        lines += [f"### {ds}", "", f"| model | {head} |", "|---|" + "---|" * (3 * len(BINS))]
        for model, r in g.groupby("model", sort=False):
            r = r.set_index("bin")
            cells = " | ".join(f"{r.loc[b, 'targets']} | {_fmt(r.loc[b, last])} | "
                               f"{_fmt(r.loc[b, last + '_vs_cs'])}" for b in BINS)
            lines.append(f"| {model} | {cells} |")
        lines.append("")
    return "\n".join(lines)


def markdown_history(ht: pd.DataFrame) -> str:
    """The history-length tables, one per dataset: pooled RMSE at the horizon (x cs)."""
    col = [c for c in ht.columns if c.startswith("rmse_position_") and not c.endswith("_vs_cs")][0]
    when = col[len("rmse_position_"):-1] + " s"
    hs = sorted(ht["history"].unique())
    lines = []
    for ds, g in ht.groupby("dataset", sort=True):
        n = sorted(set(g["targets"]))
        lines += [f"### {ds} ({'/'.join(map(str, n))} targets)", "",
                  "| model | " + " | ".join(f"{h:g} s of history: pooled pos. RMSE {when} (m) (x cs)"
                                           for h in hs) + " |",
                  "|---|" + "---|" * len(hs)]
        for model, r in g.groupby("model", sort=False):
            r = r.set_index("history")
            cells = " | ".join(f"{_fmt(r.loc[h, col])} ({_fmt(r.loc[h, col + '_vs_cs'])})"
                               if h in r.index else "-" for h in hs)
            lines.append(f"| {model} | {cells} |")
        lines.append("")
    return "\n".join(lines)


def _model_key(label: str) -> tuple[int, int, str]:
    """Table order: the benchmark's model order, each model's all-simulated row after it."""
    base, _, cond = label.partition("@")
    base = base.partition("[")[0]  # a bench --noise/--lateral variant sits with its model
    return (MODELS.index(base) if base in MODELS else len(MODELS), 1 if cond else 0, label)


def _fmt(x: Any, nd: int = 2) -> str:
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "-"
    return f"{x:.{nd}f}" if isinstance(x, float) else str(x)


def markdown_tables(t: pd.DataFrame) -> str:
    lines = []
    for ds, g in t.groupby("dataset", sort=True):
        lines += [f"### {ds}", "",
                  "| model | scen. | targets | pos. RMSE 5 s (m) mean +- std | pooled | x const-speed "
                  "| speed RMSE 5 s (m/s) mean +- std | pooled | x const-speed | collisions with a "
                  "target: events (target ran into / was hit) / target-steps | hard brakes: model "
                  "/ recorded | other-other collisions: events / veh-steps |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for _, r in g.iterrows():
            lines.append(
                f"| {r['model']} | {r['scenarios']} | {r['targets']} | "
                f"{r['rmse_position_5s_mean']:.2f} +- {r['rmse_position_5s_std']:.2f} | "
                f"{r['rmse_position_5s_pooled']:.2f} | {_fmt(r.get('rmse_position_5s_vs_cs'))} | "
                f"{r['rmse_speed_5s_mean']:.2f} +- {r['rmse_speed_5s_std']:.2f} | "
                f"{r['rmse_speed_5s_pooled']:.2f} | {_fmt(r.get('rmse_speed_5s_vs_cs'))} | "
                f"{r['collisions_target']} ({r['collisions_target_collider']} / "
                f"{r['collisions_target_victim']}) / {r['collision_vehicle_steps_target']} | "
                f"{r['hard_brakes']} / {r['hard_brakes_recorded']} | "
                f"{r['collisions_other_other']} / {r['collision_vehicle_steps_other_other']} |")
        lines += ["", _offroad_sentence(g), ""]
    return "\n".join(lines)


def _span(x: pd.Series) -> str:
    lo, hi = int(x.min()), int(x.max())
    return str(lo) if lo == hi else f"{lo}-{hi}"


def _offroad_sentence(g: pd.DataFrame) -> str:
    """One sentence under a dataset's table: off-road of the models beside the recording's."""
    return (f"{OFFROAD_NOTE} (here {_span(g['offroad'])} target-steps per model against "
            f"{_span(g['offroad_recorded'])} for the recorded targets; per model in "
            f"results.csv and metrics.json).")


#: the paragraph above the lateral tables
LATERAL_SENTENCE = (
    "Targets move sideways with their model's lateral model (sumo_pf.models.lateral): "
    f"const-speed and const-accel extrapolate the lateral speed of the last "
    f"{_CONST_LATERAL['window']:g} s of history, "
    "the other models keep the t0 lateral offset (the IDM models by default: "
    "tools/tune_scene.py; a row labelled [lateral=intent] runs the lateral-intent filter "
    "over {keep, left, right} that finishes or starts a lane change it sees under way, "
    "[lateral=const] the constant lateral speed). The position RMSE above is 2-D; here its longitudinal part "
    "alone (comparable with runs whose targets could not move sideways) and its lateral "
    "part, pooled over every target at 5 s. A lane change is a target whose lane (the one "
    "whose borders contain its centre) differs at some step of the horizon from its lane at "
    "t0; a predicted change is a true positive when the recording changes in the same "
    "direction first: precision = TP / predicted, recall = TP / recorded. 'end lane' is the "
    "share of targets in the recorded lane at the horizon's end. Off-road: target "
    "vehicle-steps, model / recorded.")


def lateral_section(res: BenchResult) -> str:
    """The lateral-motion section: per dataset and model the pooled 5 s longitudinal and
    lateral RMSE, lane-change counts, precision / recall, end-lane share and off-road;
    empty when the runs carry no lateral metrics (results from before lateral motion)."""
    df = results_frame(res)
    if df.empty or "rmse_lateral_5s" not in set(df["metric"]):
        return ""
    wide = df.pivot_table(index=["dataset", "model", "scenario"], columns="metric",
                          values="value", aggfunc="first").reset_index()
    lines = ["## Lateral motion and lane changes (5 s horizon)", "", LATERAL_SENTENCE, ""]
    for ds, g in wide.groupby("dataset", sort=True):
        lines += [f"### {ds}", "",
                  "| model | targets | pos. RMSE 5 s (m) pooled | longitudinal only | lateral | "
                  "lane changes: recorded / predicted / TP | precision | recall | end lane | "
                  "off-road: model / recorded |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for model in sorted(g["model"].unique(), key=_model_key):
            r = g[g["model"] == model]
            n = r["n_targets"].to_numpy(dtype=float)

            def pooled(col: str) -> float:
                x = r[col].to_numpy(dtype=float)
                ok = np.isfinite(x)
                return float(np.sqrt(np.sum(n[ok] * x[ok] ** 2) / n[ok].sum())) if ok.any() else np.nan

            tot = {k: float(np.nansum(r[f"lc_{k}"].to_numpy(dtype=float))) for k in
                   ("targets", "recorded", "predicted", "true_positive", "end_lane_correct")}
            prec = tot["true_positive"] / tot["predicted"] if tot["predicted"] else np.nan
            rec = tot["true_positive"] / tot["recorded"] if tot["recorded"] else np.nan
            end = tot["end_lane_correct"] / tot["targets"] if tot["targets"] else np.nan
            lines.append(
                f"| {model} | {int(n.sum())} | {_fmt(pooled('rmse_position_5s'))} | "
                f"{_fmt(pooled('rmse_position_long_5s'))} | {_fmt(pooled('rmse_lateral_5s'))} | "
                f"{int(tot['recorded'])} / {int(tot['predicted'])} / {int(tot['true_positive'])} | "
                f"{_fmt(prec)} | {_fmt(rec)} | {_fmt(end)} | "
                f"{int(r['offroad'].sum())} / {int(r['offroad_recorded'].sum())} |")
        lines.append("")
    return "\n".join(lines)


def paper_metric_tables(t: pd.DataFrame) -> str:
    lines = []
    for ds, g in t.groupby("dataset", sort=True):
        family = "highd" if ds.lower().startswith("highd") else "ngsim"
        pub = PUBLISHED[family]
        lines += [f"### {ds} (paper's metric; published numbers are the paper's {family.upper()} column)", "",
                  "| model | mean Euclidean error 5 s (m) +- half range | published | mean speed error 5 s (m/s) +- half range | published |",
                  "|---|---|---|---|---|"]
        for _, r in g[~g["model"].str.endswith("@all-sim")].iterrows():
            p = pub.get(r["model"])
            lines.append(f"| {r['model']} | {r['mean_error_position_5s_mean']:.2f} +- "
                         f"{r['mean_error_position_5s_halfrange']:.2f} | {p[0] if p else '-'} | "
                         f"{r['mean_error_speed_5s_mean']:.2f} +- {r['mean_error_speed_5s_halfrange']:.2f} | "
                         f"{p[1] if p else '-'} |")
        lines.append("")
    return "\n".join(lines)


# --------------------------------------------------------------------------- figures
def fig_rmse(curves: list[dict[str, Any]], path: Path) -> None:
    """Paper's Fig. 2: position RMSE over the horizon per model (pooled over scenarios)."""
    from sumo_pf.evaluation.plots import new_figure  # matplotlib only when drawing

    datasets = sorted({c["dataset"] for c in curves})
    fig = new_figure(figsize=(11, 3.6 * len(datasets)))
    axes = fig.subplots(len(datasets), 2, squeeze=False)
    for row, ds in enumerate(datasets):
        for col, key in enumerate(("rmse_position_m", "rmse_speed_mps")):
            ax = axes[row][col]
            for model in _models(curves, ds):
                cs = [c for c in curves if c["dataset"] == ds and c["model"] == model]
                n = np.array([c["n_targets"] for c in cs], dtype=float)[:, None]
                y = np.array([c[key] for c in cs], dtype=float)
                pooled = np.sqrt(np.nansum(n * y * y, axis=0) / n.sum())
                ax.plot(cs[0]["time_s"], pooled, label=model, **_style(model))
            ax.set_xlabel("time after t0 (s)")
            ax.set_ylabel(("position" if col == 0 else "speed") + " RMSE " + ("(m)" if col == 0 else "(m/s)"))
            ax.set_title(ds)
            ax.grid(alpha=0.3)
    axes[0][1].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def fig_events(curves: list[dict[str, Any]], path: Path) -> None:
    """Paper's Fig. 5: cumulative undesirable events, summed over scenarios: the targets'
    collision vehicle-steps + hard brakes (off-road is left out, as in the table: targets
    keep their t0 lateral offset, so it cannot differ between models)."""
    from sumo_pf.evaluation.plots import new_figure  # matplotlib only when drawing

    datasets = sorted({c["dataset"] for c in curves})
    fig = new_figure(figsize=(5.5 * len(datasets), 3.8))
    axes = fig.subplots(1, len(datasets), squeeze=False)
    for i, ds in enumerate(datasets):
        ax = axes[0][i]
        for model in _models(curves, ds):
            cs = [c for c in curves if c["dataset"] == ds and c["model"] == model]
            total = sum(np.asarray(c["events"].get("collision_vehicle_steps_target",
                                                   c["events"]["collision_vehicle_steps"]), float)
                        + np.asarray(c["events"]["hard_brakes"], float) for c in cs)
            ax.plot(cs[0]["time_s"], total, label=model, **_style(model))
        ax.set_xlabel("time after t0 (s)")
        ax.set_ylabel("cumulative undesirable events")
        ax.set_title(ds)
        ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def fig_convergence(estimates: list[dict[str, Any]], path: Path) -> bool:
    """Paper's Fig. 3: RMS distance of the particle set from its final mean per iteration."""
    from sumo_pf.evaluation.plots import new_figure  # matplotlib only when drawing

    conv = [e for e in estimates if "convergence" in e]
    if not conv:
        return False
    models = sorted({e["model"] for e in conv})
    datasets = sorted({e["dataset"] for e in conv})
    fig = new_figure(figsize=(5.5 * len(datasets), 3.8))
    axes = fig.subplots(1, len(datasets), squeeze=False)
    for i, ds in enumerate(datasets):
        ax = axes[0][i]
        for model in models:
            runs = [e["convergence"] for e in conv if e["dataset"] == ds and e["model"] == model]
            if not runs:
                continue
            params = sorted({p for r in runs for p in r if p != "step"})
            for p in params:
                ys = [np.asarray(r[p], float) for r in runs if p in r]
                k = min(len(y) for y in ys)
                ax.plot(np.arange(k), np.nanmean([y[:k] for y in ys], axis=0), label=f"{model}: {p}")
        ax.set_xlabel("filter iteration")
        ax.set_ylabel("RMS distance from final mean")
        ax.set_yscale("log")
        ax.set_title(ds)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return True


def fig_parameters(estimates: list[dict[str, Any]], path: Path) -> bool:
    """Paper's Fig. 4 and the parameter scatter: each target's posterior mean."""
    from sumo_pf.evaluation.plots import new_figure  # matplotlib only when drawing

    est = pd.DataFrame([e for e in estimates if "convergence" not in e])
    if est.empty or "v_des_mean" not in est:
        return False
    pairs = [("v_des_mean", "sigma_mean"), ("v_des_mean", "tau_mean"), ("tau_mean", "d_min_mean"),
             ("a_max_mean", "b_pref_mean")]
    # a pair is shown only where some model estimated both (a fixed value is no estimate)
    pairs = [p for p in pairs if p[0] in est and p[1] in est
             and any((g[list(p)].dropna().nunique() > 1).all() for _, g in est.groupby("model"))]
    fig = new_figure(figsize=(4.2 * len(pairs), 3.8))
    axes = fig.subplots(1, len(pairs), squeeze=False)
    for ax, (x, y) in zip(axes[0], pairs):
        for (ds, model), g in est.groupby(["dataset", "model"]):
            ok = g[x].notna() & g[y].notna()
            ax.scatter(g.loc[ok, x], g.loc[ok, y], s=8, alpha=0.6, label=f"{ds} {model}")
        ax.set_xlabel(x.replace("_mean", ""))
        ax.set_ylabel(y.replace("_mean", ""))
        ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return True


def _style(label: str) -> dict[str, Any]:
    """One colour per model (the benchmark's order), dashed for its all-simulated row."""
    import matplotlib

    key = _model_key(label)
    return {"color": matplotlib.colormaps["tab10"](key[0] % 10),
            "ls": "--" if key[1] else "-", "lw": 2.0 if label.startswith("idm-pf") else 1.2}


def _models(curves: list[dict[str, Any]], ds: str) -> list[str]:
    seen: list[str] = []
    for c in curves:
        if c["dataset"] == ds and c["model"] not in seen:
            seen.append(c["model"])
    return sorted(seen, key=_model_key)


# --------------------------------------------------------------------------- the report
def write_report(res: BenchResult, out: str | Path, cf: pd.DataFrame | None = None,
                 command: str = "", settings: dict[str, Any] | None = None,
                 force: bool = True) -> Path:
    """Write results.csv, summary.csv, REPORT.md, the figures and timings.json into ``out``
    atomically. The timings stand apart so that REPORT.md is the same bytes for the same run."""
    from sumo_pf._version import __version__

    df = results_frame(res)
    table = summary_table(df)
    per_target = target_frame(res)
    bins = bin_table(per_target)
    hist = history_table(per_target) if not per_target.empty and per_target["history"].nunique() > 1 \
        else pd.DataFrame()
    with atomic_dir(out, force=force) as tmp:
        (tmp / "timings.json").write_text(
            json.dumps({k: float(v) for k, v in res.timings.items()}, indent=1) + "\n",
            encoding="utf-8")
        df.to_csv(tmp / "results.csv", index=False, float_format="%.6g", lineterminator="\n")
        table.to_csv(tmp / "summary.csv", index=False, float_format="%.6g", lineterminator="\n")
        if not per_target.empty:
            per_target.to_csv(tmp / "targets.csv", index=False, float_format="%.6g",
                              lineterminator="\n")
            bins.to_csv(tmp / "bins.csv", index=False, float_format="%.6g", lineterminator="\n")
        if not hist.empty:
            hist.to_csv(tmp / "history.csv", index=False, float_format="%.6g", lineterminator="\n")
        if res.samples:
            samples_frame(res).to_csv(tmp / "samples.csv", index=False, float_format="%.6g",
                                      lineterminator="\n")
        units = pd.DataFrame([{"dataset": u.dataset, "scenario": u.index,
                               "scene": Path(u.scenario_dir).name, "t0": u.t0,
                               "eligible": u.eligible, "targets": " ".join(map(str, u.targets)),
                               "seed": u.seed} for u in res.units])
        units.to_csv(tmp / "scenarios.csv", index=False, lineterminator="\n")
        figs = []
        if res.curves:
            fig_rmse(res.curves, tmp / "fig_rmse.png")
            fig_events(res.curves, tmp / "fig_events.png")
            figs += [("RMSE over the horizon (paper's Fig. 2)", "fig_rmse.png"),
                     ("Cumulative undesirable events (paper's Fig. 5)", "fig_events.png")]
        if fig_convergence(res.estimates, tmp / "fig_convergence.png"):
            figs.append(("Filter convergence (paper's Fig. 3)", "fig_convergence.png"))
        if fig_parameters(res.estimates, tmp / "fig_parameters.png"):
            figs.append(("Estimated parameters per target (paper's Fig. 4 and scatter)", "fig_parameters.png"))
        if cf is not None:
            cf.to_csv(tmp / "cf_calibration.csv", index=False, float_format="%.6g", lineterminator="\n")
        text = _markdown(table, cf, figs, res, command, settings or {}, __version__,
                         bins=bins, hist=hist)
        (tmp / "REPORT.md").write_text(text, encoding="utf-8")
    return Path(out)


def _markdown(table: pd.DataFrame, cf: pd.DataFrame | None, figs: list[tuple[str, str]],
              res: BenchResult, command: str, settings: dict[str, Any], version: str,
              bins: pd.DataFrame | None = None, hist: pd.DataFrame | None = None) -> str:
    import numpy
    import pandas

    try:
        import libsumo

        sumo_version = str(libsumo.getVersion()[1]).replace("SUMO ", "")
    except Exception:  # pragma: no cover - reporting only
        sumo_version = "?"
    parts = [
        "# sumo-pf benchmark report",
        "",
        "Regenerated by the command below; do not edit by hand.",
        "",
        "```", command or "sumo-pf bench ...", "```",
        "",
        f"sumo-pf {version}, SUMO {sumo_version}, Python {platform.python_version()}, numpy "
        f"{numpy.__version__}, pandas {pandas.__version__}; {platform.machine()}, "
        f"{_cpus()} CPUs. Settings: `{json.dumps(settings, sort_keys=True)}`.",
        "",
        "Runtimes (s) are in timings.json beside this report (they differ between runs; "
        "everything here does not).",
        "",
        "## Development and evaluation data",
        "",
        split_statement(res),
        "",
        "## Prediction accuracy and safety (5 s horizon)",
        "",
        "Per scenario, the RMSE is a real root-mean-square over its target vehicles of the "
        "Euclidean position error (and of the speed error) at 5 s; the table gives its mean "
        "+- standard deviation over scenarios, and the pooled RMSE over every target of every "
        "scenario. 'x const-speed' is the pooled RMSE divided by constant speed's in the same "
        "condition. Rows without a suffix have the other vehicles replayed from the data; "
        "'@all-sim' rows simulate every other vehicle with SUMO's deterministic IDM (settings "
        "`others_preset`: `estimated` gives each other vehicle its own particle-filter estimate "
        "from the same history window, the same for every model). Collisions, off-road and hard brakes (a <= -3 m/s^2) are totals over all "
        "scenarios, read from SUMO's state. A collision event counts a colliding pair once; "
        "'collisions with a target' are the events in which at least one target takes part "
        "(the model's), say whether SUMO named the target the collider (it ran into "
        "something) or only the victim (a replayed vehicle, which cannot react, ran into it), "
        "and count target vehicle-steps only; 'other-other collisions' are events between two "
        "non-target vehicles and the non-targets' vehicle-steps in them (the traffic's, not "
        "the model's). Hard brakes are target vehicle-steps, beside the same count on the "
        "recorded trajectories of the same targets. Off-road counts target vehicle-steps "
        "whose footprint overhangs the outer border of the lanes that exist there by more "
        "than 0.5 m (lane borders from data are good to a few decimetres).",
        "",
        markdown_tables(table),
        lateral_section(res),
    ]
    if bins is not None and not bins.empty:
        parts += ["## Per |dv| bin: steady, accelerating, braking targets", "", BINS_SENTENCE, "",
                  markdown_bins(bins)]
    if hist is not None and not hist.empty:
        hs = sorted(hist["history"].unique())
        parts += ["## History length", "",
                  f"The same scenarios and targets (drawn so that each has {hs[-1]:g} s of "
                  f"history) run with {', '.join(f'{h:g}' for h in hs)} s of history before t0; "
                  "the tables above are the longest history's. The pooled position RMSE at the "
                  "horizon over every target, 'x cs' divided by constant speed's at the same "
                  "history and condition; per target in targets.csv, the table in history.csv.",
                  "", markdown_history(hist)]
    parts += samples_section(res)
    parts += [
        "## The paper's metric, beside its published numbers",
        "",
        WHY_DIFFERENT,
        "",
        paper_metric_tables(table),
    ]
    if cf is not None:
        parts += ["## Car-following calibration (I-80 pairs: estimate on the first half, validate on the second)",
                  "",
                  "Spacing RMSE of the follower simulated behind the recorded leader over the "
                  "second half. The literature's range for IDM is 22-30 % validation error "
                  "(Kesting and Treiber 2008).", "",
                  _markdown_frame(cf), ""]
    if res.notes:
        parts += ["## Notes", ""] + [f"- {n}" for n in res.notes] + [""]
    for title, f in figs:
        parts += [f"## {title}", "", f"![{title}]({f})", ""]
    return "\n".join(parts)


def samples_frame(res: BenchResult) -> pd.DataFrame:
    """The K-sample table (:func:`sumo_pf.evaluation.samples.table`), models in table order."""
    from sumo_pf.evaluation.samples import table

    t = table(res.samples)
    if t.empty:
        return t
    order = sorted(range(len(t)), key=lambda i: (t["dataset"].iloc[i], _model_key(t["model"].iloc[i])))
    return t.iloc[order].reset_index(drop=True)


def samples_section(res: BenchResult) -> list[str]:
    """REPORT.md's K-sample section: the mean prediction, minADE / minFDE, NLL and the
    coverage of the predicted 90 % interval per horizon, per dataset (samples.csv)."""
    from sumo_pf.evaluation import samples as S

    t = samples_frame(res)
    if t.empty:
        return []
    cps = [c[len("rmse_mean_"):] for c in t.columns if c.startswith("rmse_mean_") and not c.endswith("_vs_cs")]
    last = cps[-1]
    K = int(t["K"].max())
    if K <= 1:  # no model sampled: nothing beyond the tables above
        return []
    lo, hi, level = S.rank_interval(K)
    cov = lambda r, key, c: (f"{r[f'{key}_{c}']:.2f} [{r[f'{key}_{c}_lo']:.2f}, {r[f'{key}_{c}_hi']:.2f}]"  # noqa: E731
                             if np.isfinite(r.get(f"{key}_{c}", np.nan)) else "-")
    parts = [f"## K posterior samples per target (K = {K}, {res.units[0].history:g} s history)", "",
             f"Each model that can sample (the particle-filter models) runs K = {K} closed loops per "
             "scenario from ONE estimate on the history window: every driver's parameters are one "
             "particle drawn by weight and its acceleration noise is added every step (i.i.d. with "
             "the driver's sigma; a row labelled [noise=ar1]: the AR(1) deviation of driver "
             "memory, started from the drawn particle's own deviation at t0), each "
             "sample from its own declared random stream (sample 0 is `sumo-pf run --sample`). "
             "'mean pred.' is the pooled RMSE (over targets) at the horizon of the mean of the K "
             "positions, 'x cs' divided by constant speed's; minADE / minFDE are the smallest over "
             "the K samples of the mean Euclidean error over the horizon and of the error at its "
             f"end, averaged over targets. " + (
                 f"The interval runs from sorted sample number {lo + 1} to number {hi + 1} of the "
                 f"{K}, which holds the truth with probability exactly {level:.2f} if the truth is "
                 "exchangeable with the samples (a calibrated predictor; no distribution "
                 "assumed), of the along-road position s and of the speed; "
                 if np.isfinite(level) else "K < 3 samples make no interval; ") +
             f"'coverage' is the share of targets whose recorded value lies in it, with its "
             f"{S.WILSON_LEVEL:.0%} interval: a {S.INTERVAL_METHOD} (targets of one scenario "
             "share its scene and are not independent; a binomial interval over targets alone "
             "would be too narrow). NLL (nats, mean over targets) is that of the recorded "
             "s and speed under a Gaussian with the samples' mean and standard deviation, floored "
             f"at {S.SD_FLOOR_S:g} m and {S.SD_FLOOR_V:g} m/s (with K ~ 20 a kernel density's value at "
             "the truth depends on its bandwidth more than on the samples); lateral positions do "
             "not differ between samples (the lateral models are deterministic given the "
             "history), so intervals and NLL are of s and speed only. Deterministic models have "
             "no spread: one run, so minADE = ADE and minFDE = FDE, and no interval or NLL ('-'). "
             "The goal is coverage within 0.85-0.95 at every horizon.", ""]
    for ds, g in t.groupby("dataset", sort=False):
        head = (["model", "K", "targets", f"mean pred. RMSE {last} (m)", "x cs", "minADE (m)",
                 "minFDE (m)", f"NLL s {last}", f"NLL v {last}", f"sample sd s {last} (m)"]
                + [f"coverage s {c}" for c in cps] + [f"coverage v {last}"])
        lines = [f"### {ds}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for _, r in g.iterrows():
            spread = int(r["K"]) > 1
            cells = [r["model"], str(int(r["K"])) if spread else "1 (no spread)",
                     str(int(r["targets"])), _fmt(r[f"rmse_mean_{last}"]),
                     _fmt(r[f"rmse_mean_{last}_vs_cs"]), _fmt(r["min_ade"]), _fmt(r["min_fde"]),
                     _fmt(r[f"nll_s_{last}"]) if spread else "-",
                     _fmt(r[f"nll_v_{last}"]) if spread else "-",
                     _fmt(r[f"sd_s_{last}"]) if spread else "-"]
            cells += [cov(r, "cover_s", c) for c in cps] + [cov(r, "cover_v", last)]
            lines.append("| " + " | ".join(cells) + " |")
        parts += lines + [""]
    parts += ["The table in samples.csv (also the Gaussian interval's coverage, `gcover_s_*`).", ""]
    return parts


def split_statement(res: BenchResult) -> str:
    """Which of this run's datasets are development and which evaluation data, from the
    declared split (:mod:`sumo_pf.data.split`), so a reader knows which rows are in-sample."""
    from sumo_pf.data import split

    lines = []
    for ds in sorted({u.dataset for u in res.units}):
        scenes = sorted({Path(u.scenario_dir).name for u in res.units if u.dataset == ds})
        periods = {split.period_of_source(s) for s in scenes}
        if None in periods or len(periods) != 1:
            role = "not in the declared split (neither development nor evaluation)"
        else:
            p = next(iter(periods))
            clock = f" {p.start}-{p.end}" if p.start else ""
            role = f"**{p.role}** data ({p.location}{clock})"
        lines.append(f"- `{ds}`: {role}")
    lines += ["", "The recommended filter configuration (`tools/tune_config.py`), its likelihood "
              "(`tools/compare_likelihood.py`), the `idm-fit` population and the black box were "
              "chosen, fitted and trained on development data only: the I-80 car-following pairs "
              "of 17:00-17:15 and 17:15-17:30 (and synthetic drivers). Evaluation data (I-80 "
              "16:00-16:15: the Coifman-Li file, the 18-column file and its pair files; the US-101 "
              "scenes; OpenACC, McCarthy, Peachtree) were never used to choose anything. The "
              "car-following calibration table below, when run on the whole I-80 pair folder, "
              "mixes both: its 17:00-17:30 pairs are development pairs (the population was "
              "fitted on their first halves), its 16:00-16:15 pairs evaluation pairs. The split: "
              "`sumo_pf/data/split.py` and docs/method.md."]
    return "\n".join(lines)


def _markdown_frame(df: pd.DataFrame) -> str:
    """A DataFrame as a Markdown table (numbers to 3 decimals)."""
    cell = lambda x: f"{x:.3f}" if isinstance(x, float) else str(x)  # noqa: E731
    lines = ["| " + " | ".join(map(str, df.columns)) + " |", "|" + "---|" * len(df.columns)]
    lines += ["| " + " | ".join(cell(x) for x in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines)


def _cpus() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
