"""Outputs, concurrency, plug-ins and interruption: the cases about what a command does to
the disk and the process table rather than about what it reads.
"""
from __future__ import annotations

import signal
from pathlib import Path

from tests.fuzz.case import REFUSE, STOP, Case, Plan, copy_in
from tests.fuzz.commands import DRIVERS, NGSIM, base


def _outputs(work: Path, name: str) -> Plan:
    """One output-safety case; the whole work/in tree must be untouched afterwards."""
    x = lambda: copy_in(NGSIM, work)  # noqa: E731
    names: tuple[str, ...] = ("--out",)
    if name == "estimate_out_is_manifest":
        argv = base("estimate", work)[0][:-2]
        sc = Path(argv[argv.index("--scenario") + 1])
        argv += ["--out", str(sc / "scenario.json")]
        outs = [sc / "scenario.json"]
    elif name in ("run_out_is_scenario", "run_out_is_parent_of_scenario"):
        argv = base("run", work)[0][:-2]
        sc = Path(argv[argv.index("--scenario") + 1])
        outs = [sc if name == "run_out_is_scenario" else sc.parent]
        argv += ["--out", str(outs[0]), "--force"]
    elif name == "convert_out_is_input_folder":
        argv = ["convert", str(x()), "--out", str(work / "in"), "--force"]
        outs = [work / "in"]
    elif name == "convert_out_is_input_file":
        f = x()
        argv = ["convert", str(f), "--out", str(f), "--force"]
        outs = [f]
    elif name == "export_out_is_input":
        d = copy_in(DRIVERS, work)
        argv = ["export-vtypes", str(d), "--out", str(d)]
        outs = [d]
    elif name in ("estimate_existing_no_force", "fit_existing_no_force", "replay_existing_no_force",
                  "export_existing_no_force"):
        cmd = name.split("_")[0].replace("export", "export-vtypes")
        argv, outs = base(cmd, work)
        if cmd == "replay":
            outs = [work / "out" / "replay.csv"]
            argv += ["--out", str(outs[0])]
        outs[0].write_text("precious\n")
        return Plan(argv, inputs=[work / "in", outs[0]], outputs=[], names=(outs[0].name, "--force"))
    elif name in ("convert_out_under_file", "estimate_out_under_file", "run_out_under_file"):
        cmd = name.split("_")[0]
        argv, outs = base(cmd, work)
        blocker = work / "out" / "file"
        blocker.write_text("a file\n")
        target = blocker / "sub"
        argv = argv[:argv.index("--out")] + ["--out", str(target)] + argv[argv.index("--out") + 2:]
        return Plan(argv, inputs=[work / "in", blocker], outputs=[target], names=("file", "--out"))
    elif name == "convert_out_unwritable":
        # the message may name the path as typed instead of the option: that is as clear
        # (it is the one path on the command line that is written), and what atomic.py's one
        # "cannot write PATH: REASON" line says for every command
        argv = ["convert", str(x()), "--out", "/proc/1/sumo-pf-fuzz"]
        outs = []
        names += ("/proc/1/sumo-pf-fuzz",)
    elif name == "estimate_partial_multi_output":
        argv, outs = base("estimate", work)
        blocker = work / "out" / "file"
        blocker.write_text("a file\n")
        parts = [work / "out" / "particles.npz", work / "out" / "history.parquet"]
        argv = argv[:-2] + ["--particles-out", str(parts[0]), "--history-out", str(parts[1]),
                            "--out", str(blocker / "d.csv")]
        return Plan(argv, inputs=[work / "in", blocker], outputs=parts + [blocker / "d.csv"])
    elif name == "fit_partial_multi_output":
        argv, outs = base("fit", work)
        blocker = work / "out" / "file"
        blocker.write_text("a file\n")
        argv += ["--per-driver", str(blocker / "per.csv")]
        return Plan(argv, inputs=[work / "in", blocker], outputs=outs + [blocker / "per.csv"])
    else:
        raise KeyError(name)
    names += tuple(o.name for o in outs)
    return Plan(argv, inputs=[work / "in"], outputs=[o for o in outs if not o.exists()], names=names)


OUTPUTS = ["estimate_out_is_manifest", "run_out_is_scenario", "run_out_is_parent_of_scenario",
           "convert_out_is_input_folder", "convert_out_is_input_file", "export_out_is_input",
           "estimate_existing_no_force", "fit_existing_no_force", "replay_existing_no_force",
           "export_existing_no_force", "convert_out_under_file", "estimate_out_under_file",
           "run_out_under_file", "convert_out_unwritable", "estimate_partial_multi_output",
           "fit_partial_multi_output"]

PLUGIN = '''
import sys
import numpy as np
class RaisesInit:
    def __init__(self, **kw): raise RuntimeError("plug-in broke in __init__")
class RaisesPrepare:
    name = "raises-prepare"
    def prepare(self, history, ids, rng): raise ValueError("plug-in broke in prepare")
    def accelerations(self, inp): return np.zeros(len(inp.ids))
class ExitsPrepare:
    name = "exits"
    def prepare(self, history, ids, rng): sys.exit(7)
    def accelerations(self, inp): return np.zeros(len(inp.ids))
class RaisesStep:
    name = "raises-step"
    def prepare(self, history, ids, rng): self.n = len(ids)
    def accelerations(self, inp): raise ZeroDivisionError("plug-in broke in a step")
class NanAccel:
    name = "nan"
    def prepare(self, history, ids, rng): self.n = len(ids)
    def accelerations(self, inp): return np.full(self.n, np.nan)
class NotAModel:
    pass
'''
PLUGINS = ["RaisesInit", "RaisesPrepare", "ExitsPrepare", "RaisesStep", "NanAccel", "NotAModel",
           "Missing"]


def _plugin(work: Path, cls: str) -> Plan:
    mod = work / "in" / "plugins"
    mod.mkdir(parents=True)
    (mod / "fuzzplug.py").write_text(PLUGIN)
    argv, outs = base("run", work)
    argv[argv.index("const-speed")] = f"fuzzplug:{cls}"
    return Plan(argv, inputs=[work / "in"], outputs=outs, names=("fuzzplug",), path=mod)


def _two_writers(work: Path) -> Plan:
    argv, outs = base("convert", work)
    return Plan(argv, inputs=[work / "in"], outputs=outs, names=("exists", "--force"), parallel=2)


def _interrupt(work: Path, command: str, sig: int, at: float, when: str | None = None) -> Plan:
    argv, outs = base(command, work)
    if command == "bench":
        argv[argv.index("--scenarios") + 1] = "2"
        argv += ["--workers", "2"]
    return Plan(argv, inputs=[work / "in"], outputs=outs, mode="subprocess",
                signal=(sig, at, False), when=when, timeout=120)


#: (command, signal, seconds after start): during the imports (~1 s), the reading, the
#: SUMO run, the writing; a fresh interpreter on this machine finishes convert in ~1.5 s,
#: run in ~3 s, estimate in ~4 s
INTERRUPTS = [("convert", signal.SIGTERM, 0.8), ("convert", signal.SIGTERM, 1.2),
              ("convert", signal.SIGINT, 0.3), ("convert", signal.SIGINT, 1.2),
              ("run", signal.SIGTERM, 1.8), ("run", signal.SIGTERM, 2.4), ("run", signal.SIGINT, 0.5),
              ("run", signal.SIGINT, 2.2), ("estimate", signal.SIGTERM, 2.5),
              ("bench", signal.SIGTERM, 4.0), ("bench", signal.SIGTERM, 6.0), ("bench", signal.SIGINT, 5.0)]


#: (command, signal, glob): the signal is sent when the temporary output beside --out appears
WHILE_WRITING = [("convert", signal.SIGTERM, "out/.s.*.tmp"), ("run", signal.SIGTERM, "out/.r.*.tmp"),
                 ("run", signal.SIGINT, "out/.r.*.tmp"), ("estimate", signal.SIGTERM, "out/.d.csv.*.tmp"),
                 ("bench", signal.SIGTERM, "out/.b.*.tmp")]


def cases() -> dict[str, list[Case]]:
    return {
        "outputs": [Case("outputs", n, REFUSE, lambda w, n=n: _outputs(w, n)) for n in OUTPUTS],
        "plugin": [Case("plugin", c, REFUSE, lambda w, c=c: _plugin(w, c)) for c in PLUGINS],
        "concurrency": [Case("concurrency", f"two_converts_same_out_{k}", REFUSE, _two_writers) for k in range(3)],
        "interrupt": [Case("interrupt", f"{cmd}_{signal.Signals(sig).name}_at_{at:g}s", STOP,
                           lambda w, c=cmd, s=sig, a=at: _interrupt(w, c, s, a))
                      for cmd, sig, at in INTERRUPTS]
        + [Case("interrupt", f"{cmd}_{signal.Signals(sig).name}_while_writing", STOP,
                lambda w, c=cmd, s=sig, g=g: _interrupt(w, c, s, 0.0, g)) for cmd, sig, g in WHILE_WRITING],
    }
