"""A scenario's SUMO files have one fixed name (scenario.sumocfg ...); old folders still load."""
from __future__ import annotations

import json
import shutil

from sumo_pf.scenario.folder import MANIFEST, Scenario, convert
from sumo_pf.scenario.manifest import checksums


def test_files_are_named_scenario_whatever_the_input_or_folder(fixtures, tmp_path):
    sc = convert([fixtures / "ngsim" / "i80_18col_40-46s.txt"], tmp_path / "i80-cl")
    names = sorted(p.name for p in (tmp_path / "i80-cl").iterdir())
    assert names == ["scenario.fcd.xml", "scenario.json", "scenario.net.xml", "scenario.rou.xml",
                     "scenario.sumocfg", "scenario.vtypes.xml", "tracks.parquet"]
    assert sc.cfg_file == tmp_path / "i80-cl" / "scenario.sumocfg"
    assert sc.name == "i80_18col_40-46s"  # the scenario's name stays in the manifest
    cfg = sc.cfg_file.read_text()
    assert '"scenario.net.xml"' in cfg and '"scenario.fcd.xml"' in cfg


def test_a_folder_with_old_names_still_loads(fixtures, tmp_path):
    """Folders written before the fixed names used <name>.* : load reads the manifest's names."""
    src = tmp_path / "new"
    convert([fixtures / "ngsim" / "i80_18col_40-46s.txt"], src)
    old = tmp_path / "old"
    shutil.copytree(src, old)
    m = json.loads((old / MANIFEST).read_text())
    for role, name in list(m["files"].items()):
        if name.startswith("scenario."):
            new_name = "i80." + name.split(".", 1)[1]
            (old / name).rename(old / new_name)
            m["files"][role] = new_name
    cfg = (old / m["files"]["cfg"]).read_text().replace('"scenario.', '"i80.')
    (old / m["files"]["cfg"]).write_text(cfg)
    m["checksums"] = checksums(old, m["files"])
    (old / MANIFEST).write_text(json.dumps(m, indent=1) + "\n")
    sc = Scenario.load(old)
    assert sc.cfg_file.name == "i80.sumocfg" and sc.net_file.name == "i80.net.xml"
    assert sc.fcd_file.exists() and sc.rou_file.exists() and sc.vtypes_file.exists()
