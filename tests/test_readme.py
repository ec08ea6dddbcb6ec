"""The README runs as written: its Python example, every ``sumo-pf`` command line (each
parses with the real parser, names only files the user has, and converts outside the
repository), and the block on the repository's own data end to end."""
from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from tests.helpers import ROOT

README = (ROOT / "README.md").read_text(encoding="utf-8")
SHARED = "../shared/data"
OUT_DIR = "/tmp/sumo-pf"  # where the README's examples write: outside the repository


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README, re.S)


def _commands(slower: bool = True) -> list[tuple[list[str], bool]]:
    """(argv after ``sumo-pf``, needs ../shared) of every sumo-pf line of the sh blocks
    (without the block marked ``# slower`` when ``slower`` is false)."""
    out = []
    for block in _blocks("sh"):
        shared = block.lstrip().startswith(f"# needs {SHARED}")
        if not slower and block.lstrip().startswith("# slower"):
            continue
        for line in block.replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            if words and words[0] == "sumo-pf":
                out.append((words[1:], shared))
    return out


def test_python_example_runs_as_written(run_process, sumo) -> None:
    block = re.search(r"```python\n(.*?)```", README, re.S)
    assert block, "the README has no Python example"
    res = run_process("-c", block.group(1))
    assert res.returncode == 0, res.stderr


def test_named_project_files_exist() -> None:
    named = set(re.findall(r"`((?:tools|tests|docs|scenarios|networks|sumo_pf)/[\w./-]+)`", README))
    named |= set(re.findall(r"\b(tools/[\w-]+\.py)\b", README))
    missing = sorted(p for p in named if not (ROOT / p).exists())
    assert named and not missing, f"README names missing files: {missing}"


def test_every_command_parses_and_names_files_the_user_has() -> None:
    from sumo_pf.cli.app import build_parser
    from tests.conftest import SHARED_DATA

    commands = _commands()
    assert len(commands) >= 8 and any(s for _, s in commands) and any(not s for _, s in commands)
    parser = build_parser()
    for argv, shared in commands:
        args = parser.parse_args(argv)  # a command or option that does not exist: SystemExit
        written = {str(getattr(args, "out", None))}
        for word in argv:
            name = word.split("=", 1)[-1]  # --dataset NAME=PATH
            if name.startswith(SHARED):
                assert shared, f"{argv}: names {SHARED} in a block not marked '# needs {SHARED}'"
                if (SHARED_DATA / "SOURCES.md").exists():
                    assert (SHARED_DATA / name[len(SHARED) + 1:]).exists(), f"{word} is not in {SHARED}"
            elif re.match(r"^(tests|scenarios|networks)/", word):
                assert (ROOT / word).exists(), f"{argv}: {word} is not in the repository"
        if argv[0] == "convert":  # converted scenes go outside the repository
            assert all(w.startswith(OUT_DIR) for w in written), argv
        if argv[0] in ("run", "estimate", "replay", "compare", "export-vtypes", "fit", "validate",
                       "live", "synth"):
            assert all(w == "None" or w.startswith(OUT_DIR) for w in written), argv


@pytest.mark.slow
def test_the_block_on_the_repositorys_data_runs_end_to_end(sumo, tmp_path, monkeypatch, capsys) -> None:
    from sumo_pf.cli import main

    monkeypatch.chdir(ROOT)
    ran = 0
    for argv, shared in _commands(slower=False):  # the "# slower" block: checked by hand
        if shared:
            continue
        argv = [w.replace(OUT_DIR, str(tmp_path)) for w in argv]
        if argv[0] == "estimate":
            argv += ["--particles", "100", "--final-moves", "0"]  # the same command, quicker
        assert main(argv) == 0, (argv, capsys.readouterr().err)
        ran += 1
    assert ran >= 7
    cfg = re.search(rf"sumo-gui -c {OUT_DIR}(\S+)", README)
    assert cfg and Path(str(tmp_path) + cfg.group(1)).is_file()  # the sumo-gui line's file
    assert (tmp_path / "runs" / "compare" / "compare.png").is_file()
