"""``sumo-pf fit``'s inputs: ``--role`` keeps only the declared split's files, and a pair
file named twice (overlapping globs) is refused instead of counting its driver twice."""
from __future__ import annotations

import json

from sumo_pf.cli import main
from sumo_pf.data.pairs import pair_files
from sumo_pf.data.split import DEVELOPMENT, role_of_pair_file

I80 = ("cf_pairs", "i80_teryzh", "train")


def _one_of_each(shared_data):
    files = pair_files(shared_data.joinpath(*I80))
    dev = next(f for f in files if role_of_pair_file(f) == DEVELOPMENT)
    ev = next(f for f in files if role_of_pair_file(f) != DEVELOPMENT)
    return dev, ev


def test_role_selects_the_split(shared_data, tmp_path):
    dev, ev = _one_of_each(shared_data)
    out = tmp_path / "p.json"
    assert main(["fit", "--pairs", str(dev), str(ev), "--role", "development", "--starts", "1",
                 "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["inputs"] == [dev.name]
    assert "--role development" in doc["source"]


def test_role_with_no_file_of_it_is_refused(shared_data, tmp_path, capsys):
    _, ev = _one_of_each(shared_data)
    assert main(["fit", "--pairs", str(ev), "--role", "development",
                 "--out", str(tmp_path / "p.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--role development" in err[0]
    assert not (tmp_path / "p.json").exists()


def test_file_given_twice_is_refused(shared_data, tmp_path, capsys):
    dev, _ = _one_of_each(shared_data)
    assert main(["fit", "--pairs", str(dev), str(dev), "--out", str(tmp_path / "p.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "given twice" in err[0] and dev.name in err[0]
