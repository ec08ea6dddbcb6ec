"""Nonsense arguments end in one line and exit 2, before any work (issue 12, items 8, 10)."""
from __future__ import annotations

import argparse

import pytest

from sumo_pf.cli import main
from sumo_pf.cli.app import plain
from sumo_pf.cli.args import join_negative, step_length, vehicle_length, vehicle_width
from sumo_pf.data.schema import BOUNDS, DT_RANGE

S = "tests/fixtures/none"  # never reached: the arguments are refused first

BAD = [
    ["run", "--horizon", "nan"], ["run", "--horizon", "inf"], ["run", "--horizon", "0"],
    ["run", "--history", "nan"], ["run", "--history", "-1"], ["run", "--t0", "nan"],
    ["run", "--t0", "inf"], ["run", "--seed", "-1"], ["run", "--seed", "2147483648"],
    ["run", "--hard-brake", "nan"], ["run", "--hard-brake", "1"], ["run", "--target-ids", ""],
    ["run", "--target-ids", "1,x"], ["run", "--offroad-tol", "-1"], ["run", "--particles", "0"],
    ["estimate", "--meas-std", "inf"], ["estimate", "--meas-std", "-1"],
    ["estimate", "--window", "nan:3"], ["estimate", "--window", "0:inf"],
    ["estimate", "--window", "3:1"], ["estimate", "--seed", "-5"], ["estimate", "--particles", "-1"],
    ["estimate", "--final-moves", "-1"], ["estimate", "--v-des-prior", "3:1"],
    ["estimate", "--vehicles", ""], ["estimate", "--final-moves", "2147483648"],
    ["run", "--particles", "9223372036854775808"], ["fit", "--starts", "9223372036854775808"],
    ["fit", "--starts", "0"], ["fit", "--starts", "-1"], ["fit", "--seed", "-1"],
    ["convert", "--time-range", "nan:3"], ["convert", "--time-range", "3:1"],
    ["replay", "--t0", "nan"], ["replay", "--t1", "inf"],
    ["bench", "--history", "nan"], ["bench", "--seed", "-1"], ["bench", "--workers", "0"],
    ["export-vtypes", "--step-length", "nan"], ["export-vtypes", "--width", "-1"],
    # sizes and step outside the data's own plausible ranges (schema.BOUNDS, schema.DT_RANGE)
    ["export-vtypes", "--length", "1e12"], ["export-vtypes", "--length", "0.49"],
    ["export-vtypes", "--length", "30.01"], ["export-vtypes", "--width", "1e302"],
    ["export-vtypes", "--width", "4.01"], ["export-vtypes", "--width", "0.1"],
    ["export-vtypes", "--step-length", "9223372036854775808"], ["export-vtypes", "--step-length", "1e-4"],
    ["export-vtypes", "--step-length", "10.5"], ["export-vtypes", "--step-length", "-0.1"],
    # found by the fuzz corpus (issue 12): absurd values that used to be accepted
    ["run", "--offroad-tol", "1e12"], ["estimate", "--meas-std", "1e12"], ["run", "--hard-brake", "-3022"],
    ["estimate", "--vehicles", "9223372036854775808"], ["run", "--target-ids", "-9223372036854775809"],
]
REQUIRED = {"run": ["--scenario", S, "--out", "x"], "estimate": ["--scenario", S, "--out", "x"],
            "fit": ["--pairs", S, "--out", "x"], "convert": [S], "replay": ["--scenario", S],
            "bench": ["--dataset", f"a={S}"], "export-vtypes": [S, "--out", "x"]}


@pytest.mark.parametrize("argv", BAD, ids=[" ".join(a) for a in BAD])
def test_a_nonsense_value_is_one_line_exit_2(argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc = main([argv[0], *REQUIRED[argv[0]], *argv[1:]])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert len(err.strip().splitlines()) == 1 and argv[1] in err, err
    assert "internal error" not in err and "np.float" not in err
    assert list(tmp_path.iterdir()) == []  # nothing written, no cache


def test_a_range_starting_below_zero_can_be_passed():
    assert join_negative(["estimate", "--window", "-1:2", "--v-des-prior", "-2:8", "--seed", "-1"]) \
        == ["estimate", "--window=-1:2", "--v-des-prior=-2:8", "--seed", "-1"]


def test_messages_show_plain_numbers():
    assert plain("t0 np.float64(1.5) s, id np.int64(3)") == "t0 1.5 s, id 3"


def test_help_and_version_return_their_code(capsys):
    assert main(["--version"]) == 0
    assert main(["run", "--help"]) == 0
    assert main(["nonsense"]) == 2


def test_size_and_step_ranges_are_the_schemas_ends_included():
    """One place: the option ranges are the Tracks schema's, both ends accepted."""
    for check, (lo, hi) in ((vehicle_length, (BOUNDS["length"].lo, BOUNDS["length"].hi)),
                            (vehicle_width, (BOUNDS["width"].lo, BOUNDS["width"].hi)),
                            (step_length, DT_RANGE)):
        assert check(repr(lo)) == lo and check(repr(hi)) == hi
        for bad in (lo * 0.999, hi * 1.001):
            with pytest.raises(argparse.ArgumentTypeError, match=f"from {lo:g} to {hi:g}"):
                check(repr(bad))


def test_building_the_parser_does_not_import_pandas():
    """The ranges come from the schema lazily: ``sumo-pf --help`` stays fast."""
    import subprocess
    import sys
    code = ("import sys; from sumo_pf.cli.app import build_parser; build_parser(); "
            "print('pandas' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_lateral_choices_are_the_lateral_models():
    """--lateral offers exactly "none" and every model models.lateral can make."""
    from sumo_pf.cli.args import LATERAL_CHOICES
    from sumo_pf.models.lateral import LATERAL_MODELS

    assert LATERAL_CHOICES == ("none", *LATERAL_MODELS)
