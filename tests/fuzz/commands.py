"""Command cases: every numeric option of every command with values no user means
(nan, inf, negative, huge, empty), outputs that overlap inputs or cannot be written, two
writers at once, plug-in models that fail, and interruption by signals.

Each command has one cheap valid invocation (BASE); a case changes one thing in it.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Callable

from sumo_pf.cli.args import COUNT_MAX
from tests.fuzz.case import ACCEPT, REFUSE, Case, Plan, copy_in
from tests.fuzz.draw import option_values
from tests.fuzz.scenario import scenario_copy
from tests.fuzz.tables import FIXTURES, PAIRS_DIR

NGSIM = FIXTURES / "i80_18col_40-46s.txt"
DRIVERS = Path(__file__).parent / "data" / "drivers.csv"


def _pairs(work: Path) -> Path:
    d = work / "in" / "pairs"
    d.mkdir(parents=True)
    for src in sorted(PAIRS_DIR.glob("*.csv"))[:2]:
        (d / src.name).write_bytes(src.read_bytes())
    return d


def base(command: str, work: Path) -> tuple[list[str], list[Path]]:
    """(argv, outputs) of a cheap valid run of ``command`` with its inputs under work/in."""
    out = work / "out"
    if command == "convert":
        return ["convert", str(copy_in(NGSIM, work)), "--out", str(out / "s")], [out / "s"]
    if command == "replay":
        return ["replay", "--scenario", str(scenario_copy(work)), "--t0", "1", "--t1", "3"], []
    if command == "estimate":
        return ["estimate", "--scenario", str(scenario_copy(work)), "--window", "0:3",
                "--vehicles", "61,81", "--particles", "50", "--out", str(out / "d.csv")], [out / "d.csv"]
    if command == "fit":
        return ["fit", "--pairs", str(_pairs(work)), "--starts", "1", "--out", str(out / "p.json")], [out / "p.json"]
    if command == "export-vtypes":
        return ["export-vtypes", str(copy_in(DRIVERS, work)), "--speed-limit", "29.06",
                "--out", str(out / "v.add.xml")], [out / "v.add.xml"]
    if command == "run":
        return ["run", "--scenario", str(scenario_copy(work)), "--model", "const-speed", "--targets",
                "2", "--history", "1", "--horizon", "1", "--out", str(out / "r")], [out / "r"]
    if command == "bench":
        return ["bench", "--dataset", f"i80={copy_in(FIXTURES / 'i80_coifman-li_frames1000-1299.csv', work)}",
                "--scenarios", "1", "--targets", "2", "--models", "const-speed", "--others", "replay",
                "--history", "1", "--horizon", "1", "--no-progress", "--out", str(out / "b")], [out / "b"]
    raise KeyError(command)


#: option -> predicate on its value (as float) that a valid value meets; values failing it
#: must be refused with a message naming the option
OPTIONS: dict[str, dict[str, Callable[[float], bool]]] = {
    "convert": {"--time-range": lambda x: False},  # values are drawn as broken T0:T1 below
    # seconds from the scenario start (the sample spans 0..29.9 s; recording time 100..129.9 s)
    "replay": {"--t0": lambda x: 0 <= x <= 3, "--t1": lambda x: 1 <= x <= 29.9},
    # --particles, --final-moves (and fit --starts): budgets, not quantities - more is a slower, finer estimate
    # (12,619 particles and 60,959 final moves gave correct tables in a 64-case run), bounded
    # like every count option by cli.args.COUNT_MAX; a valid draw is no case (not run)
    "estimate": {"--particles": lambda x: x.is_integer() and 1 <= x <= COUNT_MAX,
                 "--seed": lambda x: x.is_integer() and 0 <= x < 2**32,
                 "--meas-std": lambda x: 0 < x <= 100,
                 "--final-moves": lambda x: x.is_integer() and 0 <= x <= COUNT_MAX},
    "fit": {"--starts": lambda x: x.is_integer() and 1 <= x <= COUNT_MAX, "--seed": lambda x: x.is_integer() and 0 <= x < 2**32},
    "export-vtypes": {"--length": lambda x: 0.5 <= x <= 30, "--width": lambda x: 0.5 <= x <= 4,
                      # the data's time step range (schema.DT_RANGE), and no longer than the
                      # exported driver's time gap (driver 81 of DRIVERS: tau 0.845219 s,
                      # identified): a longer step is refused (issue 11)
                      "--step-length": lambda x: 0.001 <= x <= 0.845219},
    # --history, --horizon: valid unless the 29.9 s case recording cannot hold them (the
    # other window is 1 s); a draw that might fit is no case (the code decides by the
    # vehicles present, which the oracle cannot), one that cannot must be refused
    "run": {"--history": lambda x: 0.1 <= x <= 28.9, "--horizon": lambda x: 0.1 <= x <= 28.9,
            # s from the scenario start, on the 0.1 s clock, history 1 s and horizon 1 s inside 0..29.9 s
            "--t0": lambda x: 1 <= x <= 28.9 and abs(x * 10 - round(x * 10)) < 1e-6,
            "--seed": lambda x: x.is_integer() and 0 <= x < 2**31,
            "--hard-brake": lambda x: -15.24 <= x < 0,  # schema BOUNDS["a"]
            "--offroad-tol": lambda x: 0 <= x <= 10,
            "--particles": lambda x: x.is_integer() and 1 <= x <= COUNT_MAX},  # a budget
    # --scenarios, --targets: "up to N" by design (documented in benchmark.draw_units: fewer are
    # drawn when the data holds fewer, and the report says so), bounded by COUNT_MAX
    "bench": {"--scenarios": lambda x: x.is_integer() and 1 <= x <= COUNT_MAX,
              "--targets": lambda x: x.is_integer() and 1 <= x <= COUNT_MAX,
              "--history": lambda x: 0.1 <= x <= 28.9, "--horizon": lambda x: 0.1 <= x <= 28.9,
              # --workers: a resource choice; the results are the same for any count
              # (evaluation.executors.execute), more workers than units are never started
              "--seed": lambda x: x.is_integer() and 0 <= x < 2**31,
              "--workers": lambda x: x.is_integer() and 1 <= x <= COUNT_MAX},
}
FIXED = ["nan", "inf", "-inf", "-1", "0", "", "1e12", str(2**63), "-0.5"]
TEXT_OPTIONS = {"convert": {"--time-range": ["nan:5", "0:inf", "nan:nan", "1e308:", "abc", ""]},
                "estimate": {"--window": ["nan:2", "0:inf", "0:1e12", "2:1", ""],
                             "--vehicles": ["", "abc", str(2**63), "-1"],
                             "--v-des-prior": ["nan:5", "5:1", "0:inf"]},
                "run": {"--target-ids": ["", "abc", str(2**63)]}}


def _valid(pred: Callable[[float], bool], text: str) -> bool:
    try:
        x = float(text)
    except ValueError:
        return False
    return math.isfinite(x) and pred(x)


def _with(command: str, option: str, value: str) -> Callable[[Path], Plan]:
    """BASE with ``option=value`` (the ``=`` form: argparse takes ``-inf`` for an option)."""
    def build(work: Path) -> Plan:
        argv, outs = base(command, work)
        if option in argv:
            i = argv.index(option)
            argv[i:i + 2] = [f"{option}={value}"]
        else:
            argv.append(f"{option}={value}")
        return Plan(argv, inputs=[work / "in"], outputs=outs, names=(option,), timeout=90)
    return build


def arg_cases(command: str, seed: int, n_random: int) -> list[Case]:
    cls = f"args-{command}"
    out = [Case(cls, "valid", ACCEPT, lambda w: _ok(command, w))]
    for opt, pred in OPTIONS[command].items():
        for v in FIXED:
            if not _valid(pred, v):
                out.append(Case(cls, f"{opt}={v}", REFUSE, _with(command, opt, v)))
    for opt, values in TEXT_OPTIONS.get(command, {}).items():
        out += [Case(cls, f"{opt}={v}", REFUSE, _with(command, opt, v)) for v in values]
    opts = list(OPTIONS[command].items())
    for k, v in enumerate(option_values(n_random, seed) if n_random else []):
        opt, pred = opts[k % len(opts)]
        if opt != "--time-range" and not _valid(pred, v):
            out.append(Case(cls, f"random {opt}={v}", REFUSE, _with(command, opt, v)))
    return out


def _ok(command: str, work: Path) -> Plan:
    argv, outs = base(command, work)
    return Plan(argv, inputs=[work / "in"], outputs=outs, verify=lambda w: _sane(command, outs), timeout=120)


def _sane(command: str, outs: list[Path]) -> str | None:
    """What a correct output of the valid run holds."""
    if command == "estimate":
        import pandas as pd
        d = pd.read_csv(outs[0])
        return None if sorted(d["vehicle_id"]) == [61, 81] else f"drivers {list(d['vehicle_id'])}"
    if command == "fit":
        return None if isinstance(json.loads(outs[0].read_text()), dict) else "not a JSON object"
    if command == "export-vtypes":
        text = outs[0].read_text()
        return None if "<vType" in text and 'width="-' not in text else "no vType"
    if command == "run":
        return None if (outs[0] / "metrics.json").exists() else "no metrics.json"
    return None
