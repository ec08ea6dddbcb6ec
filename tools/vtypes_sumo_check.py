"""Exported driver types in networks sumo-pf did not make: what a SUMO user gets.

Measures, with the plain ``sumo`` binary (``sumo -n NET -r ROUTES -a TYPES``) on
``netgenerate`` straight roads:
  1. free-flow speeds under a lower (13.89 m/s) and a higher (40 m/s) limit than the
     recorded one (29.06 m/s = 65 mph), for ``--speed relative`` and ``absolute``: do the
     drivers keep their estimated spread?
  2. step length: SUMO's warnings for types written for 0.1 s loaded at 0.1 s and at SUMO's
     default 1 s, and for types written with ``--step-length 1``; car-following at 1 s
     against the estimated model (sumo-pf's IDM at 0.1 s);
  3. noise: the acceleration-residual std in SUMO with the ``IDMNoise`` hook
     (``sumo_pf.sumo.vtypes.IDMNoise``) against sigma, and free-flow speed std against
     sumo-pf's own stochastic IDM (numpy, ``sumo_pf.models.idm``), several seeds.
Drivers: synthetic, from a generator with the declared seed 20261217 (no data tuned on).

Run:  PYTHONPATH=. python tools/vtypes_sumo_check.py > tools/vtypes_sumo_check.txt
The helpers (network, routes, run, FCD) are also used by tests/sumo/test_export_vtypes.py.
"""
from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
from lxml import etree

SEED = 20261217
RECORDED_LIMIT = 29.06  # 65 mph, the I-80 / US-101 limit
EDGE = "A0B0"


def sumo_bin(name: str) -> str:
    """The venv's SUMO binary beside this Python (the project's SUMO)."""
    p = Path(sys.executable).parent / name
    return str(p) if p.exists() else name


def netgenerate(folder: Path, speed: float, lanes: int = 1, length: float = 4000.0) -> Path:
    """A straight road from netgenerate (A0 -> B0 is the edge ``A0B0``)."""
    out = folder / f"road_{speed:g}_{lanes}.net.xml"
    subprocess.run([sumo_bin("netgenerate"), "--grid", "--grid.x-number", "2",
                    "--grid.y-number", "1", "--grid.x-length", repr(length),
                    "--default.lanenumber", str(lanes), "--default.speed", repr(speed),
                    "-o", str(out)], check=True, capture_output=True)
    return out


def synthetic_drivers(n: int = 24, seed: int = SEED, sigma: float = 0.3) -> pd.DataFrame:
    """A drivers table as ``sumo-pf estimate`` writes it (every parameter identified)."""
    rng = np.random.default_rng(seed)
    vals = {"v_des": rng.uniform(20.0, 34.0, n), "tau": rng.uniform(0.8, 1.8, n),
            "d_min": rng.uniform(1.5, 3.5, n), "a_max": rng.uniform(0.8, 2.0, n),
            "b_pref": rng.uniform(1.0, 2.5, n), "sigma": np.full(n, sigma)}
    d = {"vehicle_id": np.arange(1, n + 1), "n_obs": np.full(n, 300), "ess": np.full(n, 200.0),
         "log_evidence": np.full(n, -100.0), "estimable": np.full(n, True)}
    for p, v in vals.items():
        d |= {f"{p}_mean": v, f"{p}_std": 0.05 * v, f"{p}_q05": 0.92 * v, f"{p}_q95": 1.08 * v,
              f"{p}_identified": np.full(n, True)}
    return pd.DataFrame(d)


def routes(path: Path, departs: list[tuple[str, str, float]], depart_speed: str = "desired") -> Path:
    """``(vehicle id, type id, depart time)`` on the edge, sorted by time."""
    root = etree.Element("routes")
    etree.SubElement(root, "route", id="r", edges=EDGE)
    for vid, tid, t in sorted(departs, key=lambda x: x[2]):
        etree.SubElement(root, "vehicle", id=vid, type=tid, route="r", depart=repr(float(t)),
                         departSpeed=depart_speed, departLane="0", departPos="0")
    etree.ElementTree(root).write(str(path))
    return path


def run(folder: Path, net: Path, rou: Path, add: Path, step: float,
        end: float = 400.0) -> tuple[pd.DataFrame, list[str]]:
    """``sumo -n -r -a`` at ``step`` (ballistic, overtake-right as the types ask): the FCD
    (time, id, type, x, speed) and SUMO's warning lines."""
    fcd, log = folder / "fcd.xml", folder / "log.txt"
    r = subprocess.run([sumo_bin("sumo"), "-n", str(net), "-r", str(rou), "-a", str(add),
                        "--step-length", repr(step), "--step-method.ballistic", "true",
                        "--lanechange.overtake-right", "true", "--end", repr(end),
                        "--fcd-output", str(fcd), "--precision", "10", "--no-step-log", "true",
                        "--error-log", str(log), "--seed", "1"], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"sumo failed: {r.stderr.strip()}")
    warnings = [l for l in log.read_text().splitlines() if l.startswith("Warning")]
    rows = []
    for _, ts in etree.iterparse(str(fcd), tag="timestep"):
        t = float(ts.get("time"))
        for v in ts:
            rows.append((t, v.get("id"), v.get("type"), float(v.get("x")), float(v.get("speed"))))
        ts.clear()
    return pd.DataFrame(rows, columns=["t", "id", "type", "x", "v"]), warnings


def free_flow(fcd: pd.DataFrame) -> pd.Series:
    """Each vehicle's median speed on the road (departSpeed desired: free flow throughout)."""
    return fcd.groupby("id")["v"].median()


def export(folder: Path, drivers: pd.DataFrame, name: str, **kw):
    from sumo_pf.sumo.vtypes import export_vtypes

    csv = folder / f"{name}.csv"
    drivers.to_csv(csv, index=False, float_format="%.17g")
    add = folder / f"{name}.add.xml"
    info = export_vtypes(csv, add, **kw)
    return add, info


def spread_study(folder: Path, drivers: pd.DataFrame, add: Path, limit: float, step: float = 0.1):
    """One vehicle per driver on a netgenerate road with ``limit``, fastest first (no one
    catches up): (measured free-flow speed, the speed the type promises) per driver."""
    net = netgenerate(folder, limit, length=20000.0)
    order = drivers.sort_values("v_des_mean", ascending=False)["vehicle_id"]
    # 40 s apart: the IDM's interaction term at the resulting gaps (> 500 m) is < 0.1 %
    deps = [(f"v{vid}", f"driver_{vid}", 40.0 * k) for k, vid in enumerate(order)]
    fcd, warn = run(folder, net, routes(folder / "free.rou.xml", deps), add, step,
                    end=40.0 * len(deps) + 30.0)
    meas = free_flow(fcd)
    return np.array([meas[f"v{vid}"] for vid in drivers["vehicle_id"]]), warn


def _fmt(a: np.ndarray) -> str:
    return f"{a.min():.2f}..{a.max():.2f} m/s, mean {a.mean():.2f}, CV {a.std() / a.mean():.3f}"


def main() -> int:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from machine import describe

    from sumo_pf.models import idm

    print(f"# tools/vtypes_sumo_check.py (machine: {describe()}; SUMO: "
          f"{subprocess.run([sumo_bin('sumo'), '--version'], capture_output=True, text=True).stdout.splitlines()[0]})")
    drivers = synthetic_drivers()
    v_des = drivers["v_des_mean"].to_numpy()
    print(f"drivers: {len(drivers)} synthetic (seed {SEED}), v_des {_fmt(v_des)}; recorded limit "
          f"{RECORDED_LIMIT} m/s")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        print("\n## 1. free-flow speed on netgenerate roads (sumo -n -r -a, step 0.1 s)")
        print("| --speed | road limit m/s | measured free-flow speeds | max abs(measured / (limit x v_des / recorded) - 1) | warnings |")
        print("| --- | --- | --- | --- | --- |")
        for mode in ("relative", "absolute"):
            add, _ = export(folder, drivers, mode, speed=mode,
                            speed_limit=RECORDED_LIMIT if mode == "relative" else None)
            for limit in (13.89, RECORDED_LIMIT, 40.0):
                meas, warn = spread_study(folder, drivers, add, limit)
                rel = np.abs(meas / (limit * v_des / RECORDED_LIMIT) - 1).max()
                print(f"| {mode} | {limit:g} | {_fmt(meas)} | {rel:.2e} | {len(warn)} |")

        print("\n## 2. step length")
        from sumo_pf.errors import InputError
        try:
            export(folder, drivers, "s1", speed_limit=RECORDED_LIMIT, step_length=1.0, data_step=0.1)
        except InputError as exc:
            why = str(exc).replace(f"{folder}/", "")  # no temporary folder in the output
            print(f"export --step-length 1 of all {len(drivers)} drivers: refused: {why}")
        drivers = drivers[drivers.tau_mean >= 1.0].reset_index(drop=True)
        v_des = drivers["v_des_mean"].to_numpy()
        print(f"below: the {len(drivers)} drivers with tau >= 1 s")
        add01, info01 = export(folder, drivers, "s01", speed_limit=RECORDED_LIMIT)
        add1, info1 = export(folder, drivers, "s1", speed_limit=RECORDED_LIMIT, step_length=1.0,
                             data_step=0.1)
        net = netgenerate(folder, RECORDED_LIMIT)
        slow, fast = drivers.iloc[int(np.argmin(v_des))], drivers.iloc[int(np.argmax(v_des))]
        deps = [("lead", f"driver_{slow.vehicle_id}", 0.0), ("foll", f"driver_{fast.vehicle_id}", 4.0)]
        rou = routes(folder / "cf.rou.xml", deps)
        print(f"export --step-length 0.1: warnings {list(info01.warnings)}")
        print(f"export --step-length 1 (data step 0.1): {list(info1.warnings)}")
        print("| types written for | sumo --step-length | SUMO warnings | first warning |")
        print("| --- | --- | --- | --- |")
        runs = {}
        for label, add in (("0.1 s", add01), ("1 s", add1)):
            for step in (0.1, 1.0):
                fcd, warn = run(folder, net, rou, add, step, end=150.0)
                runs[(label, step)] = fcd
                print(f"| {label} | {step:g} | {len(warn)} | {warn[0][:110] if warn else ''} |")
        # car-following: SUMO's follower against sumo-pf's IDM (one-step predictions)
        print("\ncar-following (follower behind a slower leader, 150 s): SUMO's realised "
              "acceleration against sumo_pf.models.idm on SUMO's own states")
        root = etree.parse(str(add01)).getroot()
        ft = root.find(f"vType[@id='driver_{fast.vehicle_id}']")
        sf = float(ft.get("speedFactor"))
        p = idm.IDMParams(v_des=min(float(ft.get("maxSpeed")), RECORDED_LIMIT * sf),
                          tau=float(ft.get("tau")), d_min=float(ft.get("minGap")),
                          a_max=float(ft.get("accel")), b_pref=float(ft.get("decel")))
        L = float(ft.get("length"))
        for key in (("0.1 s", 0.1), ("1 s", 1.0)):
            fcd = runs[key]
            dt = key[1]
            f = fcd[fcd.id == "foll"].set_index("t")
            lead = fcd[fcd.id == "lead"].set_index("t").reindex(f.index)
            gap = (lead["x"] - L - f["x"]).to_numpy()  # FCD x = front bumper
            v, vl = f["v"].to_numpy(), lead["v"].to_numpy()
            a_model = idm.clamp_accel(idm.idm_accel(v[:-1], gap[:-1], vl[:-1], p), v[:-1], dt, p)
            a_sumo = np.diff(v) / dt
            err = np.abs(a_sumo - a_model)
            print(f"- types for {key[0]} at step {dt:g}: max |a_SUMO - a_IDM(dt={dt:g})| = "
                  f"{err.max():.2e} m/s^2 over {len(err)} steps; min gap {np.nanmin(gap):.2f} m")
        # the 1 s study against the estimated model (0.1 s): gap and speed differences
        f01 = runs[("0.1 s", 0.1)]
        f1 = runs[("1 s", 1.0)]
        for label, other in (("types for 1 s (stepping 0.1) at 1 s", f1),
                             ("types for 0.1 s at 1 s (SUMO resets actionStepLength)", runs[("0.1 s", 1.0)])):
            a = f01[f01.id == "foll"].set_index("t")
            b = other[other.id == "foll"].set_index("t")
            t = b.index.intersection(a.index)
            dx = (a.loc[t, "x"] - b.loc[t, "x"]).abs()
            dv = (a.loc[t, "v"] - b.loc[t, "v"]).abs()
            print(f"- {label} vs the 0.1 s study: follower position differs by up to "
                  f"{dx.max():.2f} m, speed by up to {dv.max():.3f} m/s over {t.max():.0f} s")

        print("\n## 3. noise: the IDMNoise hook (libsumo) against sigma")
        print(noise_study(folder, drivers))
        print()
        print(noise_step_study(folder, drivers))
    return 0


def noise_study(folder: Path, drivers: pd.DataFrame, seeds=(0, 1, 2), T: int = 1500) -> str:
    """Residual std of SUMO's accelerations with the hook, against sigma, for a free driver
    and a follower; free-flow speed std against sumo-pf's stochastic IDM in numpy."""
    import libsumo

    from sumo_pf.models import idm
    from sumo_pf.sumo.vtypes import IDMNoise

    dt = 0.1
    net = netgenerate(folder, RECORDED_LIMIT, length=60000.0)
    lines = ["| sigma m/s^2 | seed | residual std free (SUMO+hook) | residual std following | "
             "free speed std SUMO+hook | free speed std sumo-pf numpy |", "| --- | --- | --- | --- | --- | --- |"]
    for sigma in (0.1, 0.3, 0.6):
        d = drivers.copy()
        d["sigma_mean"] = sigma
        add, _ = export(folder, d, f"noise{sigma:g}", speed_limit=RECORDED_LIMIT)
        root = etree.parse(str(add)).getroot()
        tid = f"driver_{int(d.vehicle_id.iloc[0])}"
        vt = root.find(f"vType[@id='{tid}']")
        p = idm.IDMParams(v_des=min(float(vt.get("maxSpeed")), RECORDED_LIMIT * float(vt.get("speedFactor"))),
                          tau=float(vt.get("tau")), d_min=float(vt.get("minGap")),
                          a_max=float(vt.get("accel")), b_pref=float(vt.get("decel")))
        L = float(vt.get("length"))
        for seed in seeds:
            libsumo.start([sumo_bin("sumo"), "-n", str(net), "-a", str(add), "--step-length", "0.1",
                           "--step-method.ballistic", "true", "--lanechange.overtake-right", "true",
                           "--no-step-log", "true", "--no-warnings", "true", "--seed", str(seed)])
            try:
                libsumo.route.add("r", [EDGE])
                libsumo.vehicle.add("lead", "r", typeID=tid, depart="now", departPos="300",
                                    departSpeed="desired")
                libsumo.vehicle.add("foll", "r", typeID=tid, depart="now", departPos="0",
                                    departSpeed="desired")
                hook = IDMNoise(dt, seed=seed)
                rec = {k: np.full(T, np.nan) for k in ("xl", "vl", "xf", "vf")}
                for k in range(T):
                    libsumo.simulationStep()
                    hook.apply(libsumo)
                    rec["xl"][k], rec["vl"][k] = libsumo.vehicle.getPosition("lead")[0], libsumo.vehicle.getSpeed("lead")
                    rec["xf"][k], rec["vf"][k] = libsumo.vehicle.getPosition("foll")[0], libsumo.vehicle.getSpeed("foll")
            finally:
                libsumo.close()
            # residuals: SUMO's speed change minus the noise-free IDM from the same state
            vl = rec["vl"]
            res_free = np.diff(vl) / dt - idm.clamp_accel(idm.idm_accel(vl[:-1], np.inf, 0.0, p), vl[:-1], dt, p)
            gap = rec["xl"] - L - rec["xf"]
            vf = rec["vf"]
            a_m = idm.clamp_accel(idm.idm_accel(vf[:-1], gap[:-1], vl[:-1], p), vf[:-1], dt, p)
            res_cf = np.diff(vf) / dt - a_m
            # sumo-pf's stochastic IDM (numpy): a = a_IDM + sigma eps, SUMO's clamps, ballistic
            rng = np.random.default_rng(seed)
            v = np.full(1, p.v_des)
            x = np.zeros(1)
            vs = np.empty(T)
            for k in range(T):
                a = idm.clamp_accel(idm.idm_accel(v, np.inf, 0.0, p) + sigma * rng.standard_normal(1), v, dt, p)
                x, v = idm.step(x, v, a, dt)
                vs[k] = v[0]
            burn = 200
            lines.append(f"| {sigma:g} | {seed} | {res_free[burn:].std():.3f} | {res_cf[burn:].std():.3f} | "
                         f"{vl[burn:].std():.3f} | {vs[burn:].std():.3f} |")
    return "\n".join(lines)



def noise_step_study(folder: Path, drivers: pd.DataFrame, sigma: float = 0.6,
                     seeds=(0, 1, 2, 3, 4), seconds: float = 600.0) -> str:
    """sigma at another step: SUMO at 0.1 s and 0.5 s with the hook (scale
    sqrt(0.1 / dt)) against sumo-pf's stochastic IDM at 0.1 s: free-flow speed std."""
    import libsumo

    from sumo_pf.models import idm
    from sumo_pf.sumo.vtypes import IDMNoise

    net = netgenerate(folder, RECORDED_LIMIT, length=60000.0)
    d = drivers.copy()
    d["sigma_mean"] = sigma
    tid = f"driver_{int(d.vehicle_id.iloc[0])}"
    out = {}
    for dt in (0.1, 0.5):
        add, _ = export(folder, d, f"nstep{dt:g}", speed_limit=RECORDED_LIMIT, step_length=dt,
                        data_step=0.1)
        for scale_name, scale in (("sqrt(0.1/dt)", float(np.sqrt(0.1 / dt))), ("1", 1.0)):
            if dt == 0.1 and scale_name == "1":
                continue
            stds = []
            for seed in seeds:
                libsumo.start([sumo_bin("sumo"), "-n", str(net), "-a", str(add), "--step-length", repr(dt),
                               "--step-method.ballistic", "true", "--no-step-log", "true",
                               "--no-warnings", "true", "--seed", str(seed)])
                try:
                    libsumo.route.add("r", [EDGE])
                    libsumo.vehicle.add("a", "r", typeID=tid, depart="now", departSpeed="desired")
                    hook = IDMNoise(dt, seed=seed, scale=scale)
                    n = int(round(seconds / dt))
                    v = np.empty(n)
                    for k in range(n):
                        libsumo.simulationStep()
                        hook.apply(libsumo)
                        v[k] = libsumo.vehicle.getSpeed("a")
                finally:
                    libsumo.close()
                stds.append(v[int(20.0 / dt):].std())
            out[f"SUMO + hook, step {dt:g} s, scale {scale_name}"] = stds
    vt = etree.parse(str(folder / "nstep0.1.add.xml")).getroot().find(f"vType[@id='{tid}']")
    p = idm.IDMParams(v_des=RECORDED_LIMIT * float(vt.get("speedFactor")), tau=float(vt.get("tau")),
                      d_min=float(vt.get("minGap")), a_max=float(vt.get("accel")),
                      b_pref=float(vt.get("decel")))
    stds = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        v, x = np.full(1, p.v_des), np.zeros(1)
        n = int(round(seconds / 0.1))
        vs = np.empty(n)
        for k in range(n):
            a = idm.clamp_accel(idm.idm_accel(v, np.inf, 0.0, p) + sigma * rng.standard_normal(1), v, 0.1, p)
            x, v = idm.step(x, v, a, 0.1)
            vs[k] = v[0]
        stds.append(vs[200:].std())
    out["sumo-pf stochastic IDM (numpy), step 0.1 s"] = stds
    lines = [f"free-flow speed std, m/s, sigma {sigma:g}, {seconds:g} s, seeds {list(seeds)} "
             "(mean, min..max over seeds):"]
    lines += [f"- {k}: {np.mean(s):.3f} ({min(s):.3f}..{max(s):.3f})" for k, s in out.items()]
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
