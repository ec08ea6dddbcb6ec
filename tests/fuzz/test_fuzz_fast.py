"""The fast part of the fuzz corpus (issue 12): a fixed few cases of every class, each run
crash-isolated and judged; any traceback, crash, "internal error", destroyed input, partial
output, leftover or silent wrong acceptance fails its class.

Classes that fail on today's code are listed in XFAIL (strict): when the fix for a class
lands, its test starts passing, the strict xfail turns that into a failure, and whoever
merges the fix deletes the entry. The long run is ``python tools/fuzz.py``.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from tests.fuzz import corpus
from tests.fuzz.oracle import GOOD, run_case

pytestmark = pytest.mark.slow  # ~25 s of forked cases: the full suite runs it, the quick loop does not

#: class -> why it fails today and what will fix it (strict: remove the entry when it passes);
#: empty since every part of issue 12 landed
XFAIL: dict[str, str] = {}

_SEM = ["pos_1e12", "speed_1e12", "time_backwards_290s"]
#: class -> the fixed cases run here (names as in the corpus)
FAST: dict[str, list[str]] = {
    "ngsim-raw:syntax": ["pristine", "truncated_mid_row", "bad_number_pos", "invalid_utf8"],
    "ngsim-raw:semantic": _SEM + ["lat_1e9_all_rows", "ids_above_2p53", "id_reused_overlapping"],
    "ngsim-dot:syntax": ["pristine", "missing_speed_column", "nul_bytes"],
    "ngsim-dot:semantic": _SEM + ["width_negative"],
    "coifman-li:syntax": ["crlf", "truncated_last_row", "text_in_speed"],
    "coifman-li:semantic": _SEM + ["ids_above_2p63", "lane_99"],
    "highd:syntax": ["pristine", "empty_time_cell", "nul_bytes"],
    "highd:semantic": _SEM + ["width_negative"],
    "cf-pairs:syntax": ["pristine", "header_only", "truncated_last_row"],
    "cf-pairs:semantic": _SEM + ["one_row"],
    "openacc:syntax": ["pristine", "truncated_mid_row", "nul_bytes"],
    "openacc:semantic": ["speed_inf", "time_backwards_290s", "pos_1e300"],
    "commonroad:syntax": ["pristine", "billion_laughs", "external_entity", "nan_lanelet_point",
                          "xinclude"],
    "commonroad:semantic": ["position_1e12", "time_reversed", "time_step_1e12", "length_negative",
                            "ids_above_2p53"],
    "scenario": ["pristine_replay", "under_seed=1_replay", "flipped_byte_parquet_replay",
                 "manifest_missing_rows_replay", "d_1e9_run"],
    "args-convert": ["--time-range=nan:5"],
    "args-replay": ["valid", "--t0=nan"],
    "args-estimate": ["--particles=0", "--seed=-1", "--vehicles=9223372036854775808", "--vehicles=-1",
                      "--meas-std=1e12", "--window=0:1e12"],
    "args-fit": ["--starts=0", "--seed=-1"],
    "args-export-vtypes": ["valid", "--width=1e12", "--length=1e12"],
    "args-run": ["valid", "--horizon=nan", "--hard-brake=nan", "--target-ids=",
                 "--horizon=9223372036854775808"],
    "args-bench": ["--scenarios=0", "--history=nan", "--history=9223372036854775808"],
    "outputs": ["estimate_out_is_manifest", "convert_out_is_input_folder", "fit_existing_no_force",
                "convert_out_under_file", "convert_out_unwritable"],
    "plugin": ["RaisesPrepare", "ExitsPrepare", "Missing", "NanAccel"],
    "concurrency": ["two_converts_same_out_0"],
    "interrupt": ["convert_SIGINT_at_0.3s", "convert_SIGTERM_while_writing"],
}


def _param(cls: str):
    reason = corpus.skipped().get(cls)
    marks = [pytest.mark.skip(reason=reason)] if reason else []
    if cls in XFAIL:
        marks.append(pytest.mark.xfail(strict=True, reason=XFAIL[cls]))
    return pytest.param(cls, marks=marks, id=cls)


@pytest.fixture(scope="module")
def cases() -> dict[str, list]:
    chosen = corpus.pick(corpus.generate(seed=0, per_class=0, only=[c for c in FAST if c not in corpus.skipped()]),
                         {c: n for c, n in FAST.items() if c not in corpus.skipped()})
    out: dict[str, list] = {}
    for c in chosen:
        out.setdefault(c.cls, []).append(c)
    return out


def test_every_class_is_covered() -> None:
    assert set(FAST) == set(corpus.classes())
    assert set(XFAIL) <= set(FAST)


@pytest.mark.parametrize("cls", [_param(c) for c in FAST])
def test_fuzz_class(cls: str, cases: dict[str, list], tmp_path: Path) -> None:
    outcomes = [run_case(c, tmp_path) for c in cases[cls]]
    bad = [f"{o.case}: {o.kind} ({o.detail})" for o in outcomes if o.kind not in GOOD]
    assert not bad, "\n".join(bad)
