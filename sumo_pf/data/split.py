"""The declared development / evaluation split of the real data sumo-pf is tuned and judged on.

Why a module: "chosen on development data" is a claim a reviewer must be able to check.
The split is written here once, as data; ``docs/method.md`` states it in prose, the tools
that fit, train and tune (``sumo-pf fit`` via ``tools/fit_population.py``,
``tools/train_blackbox.py``, ``tools/tune_config.py``, ``tools/compare_likelihood.py``)
select their inputs with :func:`development_pair_files`, record those inputs beside their
outputs, and ``tests/test_split.py`` checks the records against :func:`check_training_inputs`.

The unit of the split is a recording period (location + clock time): NGSIM vehicle ids are
per period (follower 479 of 16:00-16:15 is not follower 479 of 17:00-17:15), and a period's
vehicles share its road and traffic, so a whole period is either development or evaluation.
Development: I-80 17:00-17:15 and 17:15-17:30 (car-following pair files only), synthetic
drivers from declared seeds, and the whole synthetic scenes of ``devsynth``
(``tools/make_devsynth.py``, seeds :data:`DEVSYNTH_SEEDS`) and ``devsynth-lc``, the same
with lane changes (seeds :data:`DEVSYNTH_LC_SEEDS`). Evaluation: everything of I-80 16:00-16:15 (the Coifman-Li
file, the 18-column file, the ``*0400pm*`` pair files), the US-101 CommonRoad scenes,
OpenACC, the McCarthy pairs and Peachtree. Nothing here reads a file: the module is
imported by tests that must run without ``../shared``.
"""
from __future__ import annotations

import re
from fnmatch import fnmatch
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

DEVELOPMENT = "development"
EVALUATION = "evaluation"


@dataclass(frozen=True)
class Period:
    """One recording period: ``location``, local clock ``start``-``end`` ("HH:MM"), its
    ``role`` and the file names (shell patterns, relative to ``../shared/data``) of it."""

    name: str
    location: str
    start: str | None
    end: str | None
    role: str
    files: tuple[str, ...]
    #: the period's tag inside car-following pair file names (run ``..._0400pm-0415pm``)
    pair_tag: str | None = None
    note: str = ""

    def minutes(self) -> tuple[int, int] | None:
        """(start, end) in minutes after midnight, or None when the clock time is unknown."""
        if self.start is None or self.end is None:
            return None
        return _minutes(self.start), _minutes(self.end)


def _minutes(hhmm: str) -> int:
    h, m = hhmm.split(":")
    return 60 * int(h) + int(m)


PAIRS_I80 = "cf_pairs/i80_teryzh/train"

#: every period of the real data, development first
PERIODS: tuple[Period, ...] = (
    Period("i80-1700", "I-80 (Emeryville, eastbound)", "17:00", "17:15", DEVELOPMENT,
           (f"{PAIRS_I80}/*0500pm-0515pm*",), pair_tag="0500pm-0515pm"),
    Period("i80-1715", "I-80 (Emeryville, eastbound)", "17:15", "17:30", DEVELOPMENT,
           (f"{PAIRS_I80}/*0515pm-0530pm*",), pair_tag="0515pm-0530pm"),
    Period("devsynth", "synthetic camera view (tools/make_devsynth.py)", None, None, DEVELOPMENT,
           ("devsynth/devsynth-s*.txt",),
           note="whole synthetic scenes (a 200 m view, leaders leaving it, smooth lane "
                "changes, correlated position noise) from DEVSYNTH_SEEDS: the development "
                "set of the prediction defaults (tools/tune_scene.py)"),
    Period("devsynth-lc", "synthetic camera view with lane changes (tools/make_devsynth.py "
           "--set devsynth-lc)", None, None, DEVELOPMENT, ("devsynth-lc/devsynth-lc-s*.txt",),
           note="devsynth's scenes below capacity with LC2013 parameters drawn per driver "
                "(~0.06 lane changes per vehicle and 5 s, NGSIM-like) from "
                "DEVSYNTH_LC_SEEDS: the development set of the lateral model "
                "(tools/tune_lateral_scene.py)"),
    Period("i80-1600", "I-80 (Emeryville, eastbound)", "16:00", "16:15", EVALUATION,
           ("ngsim/i80-0400-0415_camera6_coifman-li_part1.csv",
            "ngsim/i80-0400-0415_first60s_downsampled_18col.txt",
            f"{PAIRS_I80}/*0400pm-0415pm*"), pair_tag="0400pm-0415pm",
           note="the benchmark's I-80 dataset (Coifman-Li re-extraction, camera 6)"),
    Period("us101", "US-101 (Los Angeles, southbound)", None, None, EVALUATION,
           ("commonroad/us101/USA_US101-*.xml",),
           note="15 CommonRoad scenes of NGSIM US-101 (07:50-08:35; the files do not say "
                "which quarter hour), the benchmark's US-101 dataset"),
    Period("openacc", "ZalaZONE test track (Hungary), October 2019", None, None, EVALUATION,
           ("openacc/zalazone_*.csv",)),
    Period("mccarthy", "NGSIM, site not stated", None, None, EVALUATION,
           ("cf_pairs/mccarthy/ngsim_16pairs.csv",)),
    Period("peachtree", "Peachtree Street (Atlanta)", None, None, EVALUATION,
           ("ngsim/peachtree_*.csv",)),
)

#: synthetic drivers may be used for development from these generator seeds only
#: (the interval-calibration tests keep seeds of their own, never used for tuning)
DEVELOPMENT_SYNTHETIC_SEEDS: tuple[int, ...] = tuple(range(0, 100))
#: the recordings of the whole-scene development set ``devsynth`` (tools/make_devsynth.py)
DEVSYNTH_SEEDS: tuple[int, ...] = (40, 41, 42, 43)
#: the recordings of ``devsynth-lc`` (devsynth with lane changes, tools/make_devsynth.py)
DEVSYNTH_LC_SEEDS: tuple[int, ...] = (44, 45, 46, 47)

#: file name of an I-80 pair: ``..._run<run>_f<follower>_l<leader>_<n>.csv``
PAIR_RE = re.compile(r"_run(?P<run>.+?)_f(?P<follower>\d+)_l(?P<leader>\d+)_\d+\.csv$")
_TAG_RE = re.compile(r"(\d{4}[ap]m-\d{4}[ap]m)")


def period(name: str) -> Period:
    for p in PERIODS:
        if p.name == name:
            return p
    raise KeyError(name)


def development_periods() -> tuple[Period, ...]:
    return tuple(p for p in PERIODS if p.role == DEVELOPMENT)


def evaluation_periods() -> tuple[Period, ...]:
    return tuple(p for p in PERIODS if p.role == EVALUATION)


@dataclass(frozen=True)
class PairKey:
    """What a pair file name says: its period tag and the follower and leader ids."""

    tag: str | None
    follower: int | None
    leader: int | None


def pair_key(name: str | Path) -> PairKey:
    """The period tag and vehicle ids in a pair file name (None for a name without them)."""
    base = Path(name).name
    m = PAIR_RE.search(base)
    t = _TAG_RE.search(base)
    return PairKey(t.group(1) if t else None, int(m["follower"]) if m else None,
                   int(m["leader"]) if m else None)


def role_of_pair_file(name: str | Path) -> str | None:
    """``"development"`` / ``"evaluation"`` for an I-80 pair file by its period tag; None
    when the name names no known period (such a file is never development)."""
    tag = pair_key(name).tag
    for p in PERIODS:
        if p.pair_tag is not None and p.pair_tag == tag:
            return p.role
    return None


def development_pair_files(files: Iterable[str | Path]) -> list[Path]:
    """The development pair files among ``files``, in their order."""
    return [Path(f) for f in files if role_of_pair_file(f) == DEVELOPMENT]


def check_training_inputs(names: Sequence[str | Path]) -> list[str]:
    """Why each of ``names`` (files a fit, training or tuning run used) may not be training
    data: empty when every one is a development pair file."""
    bad = []
    for n in names:
        role = role_of_pair_file(n)
        if role != DEVELOPMENT:
            bad.append(f"{Path(n).name}: {role or 'not a known development'} file")
    return bad


def period_of_source(name: str | Path) -> Period | None:
    """The period a data file belongs to, by its file name (or a scenario folder named by
    its source's stem, as ``sumo-pf bench``'s cache names them); None if none declares it."""
    base = Path(name).name
    for p in PERIODS:
        for pattern in p.files:
            pat = Path(pattern).name
            if fnmatch(base, pat) or fnmatch(base, pat.rsplit(".", 1)[0]):
                return p
    return None


def periods_overlap(a: Period, b: Period) -> bool:
    """Do two periods share a location and clock minutes (unknown clock: same location
    counts as overlapping, so the check errs on the safe side)?"""
    if a.location != b.location:
        return False
    ma, mb = a.minutes(), b.minutes()
    if ma is None or mb is None:
        return True
    return ma[0] < mb[1] and mb[0] < ma[1]


def split_table() -> str:
    """The split as a markdown table (docs/method.md and the benchmark report state it)."""
    rows = ["| role | period | location | clock time | files (under ../shared/data) |",
            "|---|---|---|---|---|"]
    for p in PERIODS:
        clock = f"{p.start}-{p.end}" if p.start else "-"
        rows.append(f"| {p.role} | {p.name} | {p.location} | {clock} | "
                    + ", ".join(f"`{f}`" for f in p.files) + " |")
    return "\n".join(rows)
