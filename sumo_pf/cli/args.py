"""The argument types every command shares (argparse ``type=`` functions).

Why one module: "a number" means the same for every option of every command - finite (no
nan, no inf), in its range, shown back to the user as typed - so a value that makes no
sense is refused by argparse as one line, exit 2, before any work starts.
"""
from __future__ import annotations

import argparse
import math
import re
from typing import Sequence

#: SUMO takes a signed 32-bit seed; larger ones reach its option parser as an error
SEED_MAX = 2**31 - 1
#: options whose value may start with '-' (``--window -1:2``): see :func:`join_negative`
RANGE_OPTIONS = ("--window", "--time-range", "--v-des-prior")
_NUMBERISH = re.compile(r"^-[0-9.]*(?:[eE][-+]?[0-9]+)?:")


def _float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def finite_float(text: str) -> float:
    """Any finite number."""
    return _float(text)


def positive_float(text: str) -> float:
    """A finite number > 0 (a duration, a length, a noise level)."""
    value = _float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
    return value


def nonnegative_float(text: str) -> float:
    """A finite number >= 0 (a start time, a tolerance)."""
    value = _float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be zero or positive, got {text!r}")
    return value


def negative_float(text: str) -> float:
    """A finite number < 0 (a deceleration threshold)."""
    value = _float(text)
    if not value < 0:
        raise argparse.ArgumentTypeError(f"must be negative, got {text!r}")
    return value


def deceleration(text: str) -> float:
    """A finite number < 0 and no harder than the data's plausible |a| (schema ``a``
    bound, 15 m/s^2): a braking threshold beyond it could never be crossed, so the event
    it counts would be off without a word."""
    from sumo_pf.data.schema import BOUNDS

    value = negative_float(text)
    if value < -BOUNDS["a"].hi:
        raise argparse.ArgumentTypeError(f"must be from -{BOUNDS['a'].hi:g} to 0 m/s^2 "
                                         f"(exclusive), got {text!r}")
    return value


def _ranges() -> dict[str, tuple[float, float, str, str]]:
    """kind -> (lo, hi, unit, why): the plausible range of an option that is a physical
    quantity the data also holds. The numbers are the Tracks schema's (one table of
    plausible ranges, :mod:`sumo_pf.data.schema`), so an option can never ask for what the
    data itself would refuse. Imported here, not at module level: the schema imports pandas
    and building the parser (``sumo-pf --help``) must stay fast."""
    from sumo_pf.data.schema import BOUNDS, DT_RANGE

    return {
        "vehicle length": (BOUNDS["length"].lo, BOUNDS["length"].hi, "m", BOUNDS["length"].why),
        "vehicle width": (BOUNDS["width"].lo, BOUNDS["width"].hi, "m", BOUNDS["width"].why),
        # the types are run at the step they were estimated at: the data's own time step range
        "step length": (DT_RANGE[0], DT_RANGE[1], "s", "the data's time step range"),
    }


def plausible(kind: str):
    """An argparse type: a finite number within the plausible range of ``kind`` (a key of
    :func:`_ranges`), refused as one line naming the range."""
    def check(text: str) -> float:
        value = _float(text)
        lo, hi, unit, _why = _ranges()[kind]
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be a {kind} from {lo:g} to {hi:g} {unit}, got {text!r}")
        return value
    check.__name__ = kind.replace(" ", "_")
    return check


def in_range(lo: float, hi: float, what: str):
    """An argparse type: a finite number from ``lo`` to ``hi`` (``what`` names the
    quantity and its unit in the refusal)."""
    def check(text: str) -> float:
        value = _float(text)
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be {what} from {lo:g} to {hi:g}, got {text!r}")
        return value
    check.__name__ = what.replace(" ", "_")
    return check


#: vehicle size and simulation step options (export-vtypes)
vehicle_length = plausible("vehicle length")
vehicle_width = plausible("vehicle width")
step_length = plausible("step length")


#: the largest count any option takes (particles, starts, workers, scenarios, targets, moves):
#: beyond it a run would take days or exhaust memory, so it is a typo, not a study
COUNT_MAX = 1_000_000


def _int(text: str, low: int, what: str) -> int:
    try:
        value = int(str(text).strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
    if value > COUNT_MAX:
        raise argparse.ArgumentTypeError(f"must be at most {COUNT_MAX:,}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1 (a count of particles, starts, workers)."""
    return _int(text, 1, "a positive integer")


def nonnegative_int(text: str) -> int:
    """An integer >= 0."""
    return _int(text, 0, "a non-negative integer")


def seed(text: str) -> int:
    """A seed in 0 .. 2^31-1: the range SUMO's ``--seed`` accepts, so the same seed means
    the same draw in numpy and in SUMO."""
    value = _int(text, 0, f"an integer from 0 to {SEED_MAX}")
    if value > SEED_MAX:
        raise argparse.ArgumentTypeError(f"must be an integer from 0 to {SEED_MAX}, got {text!r}")
    return value


#: vehicle ids are int64 in every table (:mod:`sumo_pf.data.schema`)
ID_RANGE = (-2**63, 2**63 - 1)


def id_list(text: str) -> list[int]:
    """Comma- or space-separated integer vehicle ids, at least one, each an int64 (the
    ids' type in the data: a larger one can name no vehicle)."""
    try:
        ids = [int(t) for t in text.replace(",", " ").split()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"vehicle ids must be integers, got {text!r}") from None
    if not ids:
        raise argparse.ArgumentTypeError("needs at least one vehicle id")
    bad = [i for i in ids if not ID_RANGE[0] <= i <= ID_RANGE[1]]
    if bad:
        raise argparse.ArgumentTypeError(f"vehicle id {bad[0]} is outside the 64-bit integer "
                                         f"range of the data's ids")
    return ids


def interval(text: str, open_ends: bool = False) -> tuple[float, float]:
    """``A:B`` with A < B, both finite; with ``open_ends`` an empty side is -inf / inf."""
    parts = text.split(":")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"must be A:B, got {text!r}")
    ends = []
    for part, missing in zip(parts, (-math.inf, math.inf)):
        if open_ends and not part.strip():
            ends.append(missing)
            continue
        try:
            ends.append(_float(part))
        except argparse.ArgumentTypeError:
            raise argparse.ArgumentTypeError(f"must be A:B with finite numbers, got {text!r}") from None
    if not ends[1] > ends[0]:
        raise argparse.ArgumentTypeError(f"{text!r} is empty: the end must be after the start")
    return ends[0], ends[1]


def time_range(text: str) -> tuple[float, float]:
    """``T0:T1`` seconds, either side may be empty."""
    return interval(text, open_ends=True)


def join_negative(argv: Sequence[str], options: Sequence[str] = RANGE_OPTIONS) -> list[str]:
    """``--window -1:2`` -> ``--window=-1:2``: argparse takes a value starting with '-'
    for an option name; a range that starts below zero is a value."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a in options and i + 1 < len(argv) and _NUMBERISH.match(argv[i + 1]):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
        else:
            out.append(a)
            i += 1
    return out


#: ``--noise`` / ``--lateral`` (``sumo-pf run`` one value, ``sumo-pf bench`` a list of them)
NOISE_CHOICES: tuple[str, ...] = ("iid", "ar1")
#: "none" + :data:`sumo_pf.models.lateral.LATERAL_MODELS` (spelled out: --help stays light;
#: tests/cli/test_args.py checks they agree)
LATERAL_CHOICES: tuple[str, ...] = ("none", "const", "intent", "intent-cos", "intent-hold",
                                    "intent-cos-hold")
VIEW_END_CHOICES: tuple[str, ...] = ("free", "unknown")
VIEW_END_HELP = ("idm-pf only: a leader that left the recorded view is still there at its last "
                 "speed (unknown, the default: tools/tune_scene.py) or the road is free (free, "
                 "the scene as replayed)")
NOISE_HELP = ("idm-pf only: the filter's acceleration noise; iid (the paper's) or ar1 forces "
              "that noise for every target (default: gated driver memory, ar1 for targets "
              "whose iid sigma is at most 1.5 m/s^2, iid otherwise: tools/tune_prediction.py)")
LATERAL_HELP = ("the built-in models' lateral model: none keeps the t0 lateral offset, const "
                "extrapolates the lateral speed, intent finishes a lane change under way "
                "(intent-cos along a raised cosine; -hold: a keeping target holds its offset) "
                "(default: const for const-speed/const-accel, none for the IDM models: "
                "tools/tune_lateral_scene.py)")


def choice_list(choices: Sequence[str]):
    """A comma-separated list of distinct values from ``choices`` (bench's variants)."""
    def parse(text: str) -> tuple[str, ...]:
        values = tuple(v.strip() for v in text.split(","))
        bad = [v for v in values if v not in choices]
        if bad or not values:
            raise argparse.ArgumentTypeError(
                f"must be one or more of {', '.join(choices)} separated by commas, got {text!r}")
        if len(set(values)) != len(values):
            raise argparse.ArgumentTypeError(f"lists a value twice: {text!r}")
        return values
    return parse


def add_model_choices(p: argparse.ArgumentParser, several: bool = False) -> None:
    """``--noise``, ``--lateral`` and ``--view-end``, the same for ``run`` and ``bench`` (default None: the
    model's own default, the one configuration's); ``several`` takes comma lists."""
    kind = {"type": choice_list(NOISE_CHOICES)} if several else {"choices": NOISE_CHOICES}
    p.add_argument("--noise", default=None, metavar="iid|ar1[,...]" if several else None,
                   help=NOISE_HELP + ("; a list gives one row per value" if several else ""),
                   **kind)
    kind = {"type": choice_list(LATERAL_CHOICES)} if several else {"choices": LATERAL_CHOICES}
    p.add_argument("--lateral", default=None,
                   metavar="none|const|intent|...[,...]" if several else None,
                   help=LATERAL_HELP + ("; a list gives one row per value of each IDM model "
                                        "(constant speed, the reference of every ratio, keeps "
                                        "its own)" if several else ""), **kind)
    kind = {"type": choice_list(VIEW_END_CHOICES)} if several else {"choices": VIEW_END_CHOICES}
    p.add_argument("--view-end", default=None, metavar="free|unknown[,...]" if several else None,
                   help=VIEW_END_HELP + ("; a list gives one row per value" if several else ""),
                   **kind)
