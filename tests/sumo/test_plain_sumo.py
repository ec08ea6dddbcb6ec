"""Plain ``sumo -c scenario.sumocfg`` (fcd-replay) reports the collisions ``sumo-pf replay``
reports, and ends cleanly when stopped early (``--end T``)."""
from __future__ import annotations

import re
import subprocess

import numpy as np

import pytest

from sumo_pf.scenario.folder import convert
from sumo_pf.sumo.network import sumo_binary
from sumo_pf.sumo.replay import replay

pytestmark = [pytest.mark.usefixtures("sumo"), pytest.mark.slow]  # runs the sumo binary per scene


def _sumo_collisions(sc, tmp_path, *extra, log=None):
    out = tmp_path / "collisions.xml"
    res = subprocess.run([sumo_binary("sumo"), "-c", str(sc.cfg_file), "--collision-output",
                          str(out), *extra], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[-2000:]
    if log is not None:
        log.append(res.stderr)
    pairs = set(re.findall(r'<collision [^>]*collider="([^"]+)" victim="([^"]+)"', out.read_text()))
    return {frozenset(p) for p in pairs}


def _fcd(path):
    """(time, id) -> (x, y) of an FCD file, on the road only (not the leave entries)."""
    out, t = {}, None
    for line in path.read_text().splitlines():
        if (m := re.search(r'<timestep time="([\d.]+)"', line)):
            t = round(float(m.group(1)), 2)
        elif (m := re.search(r'id="([^"]+)" x="([-\d.]+)" y="([-\d.]+)"', line)):
            out.setdefault((t, m.group(1)), (float(m.group(2)), float(m.group(3))))
    return out


def _check(sc, tmp_path):
    """Same collisions and the same "emergency braking" warnings as ``sumo-pf replay`` (the
    recording's own decelerations beyond 9 m/s^2: none from the insertion, see
    :func:`sumo_pf.sumo.files.sumocfg_xml`); every vehicle where the recording has it from
    its second frame on (its first is SUMO's insertion, on its insertion lane's centre)."""
    rep = replay(sc)
    log: list[str] = []
    pairs = _sumo_collisions(sc, tmp_path, "--fcd-output", str(tmp_path / "fcd.xml"), log=log)
    assert len(pairs) == rep.attrs["collisions"]
    assert log[0].count("performs emergency braking") == rep.attrs["emergency_braking"], log[0][-2000:]
    got = _fcd(tmp_path / "fcd.xml")
    df = sc.tracks.df.sort_values(["vehicle_id", "frame"])
    later = df[df.duplicated("vehicle_id")]  # every row but each vehicle's first
    f0, dt = sc.tracks.frames[0], sc.tracks.dt
    keys = [(round((f - f0) * dt, 2), str(v)) for f, v in zip(later["frame"], later["vehicle_id"])]
    assert all(k in got for k in keys)
    xy = np.array([got[k] for k in keys])
    err = np.abs(xy - later[["s", "d"]].to_numpy()).max()
    assert err < 0.01, err  # fcd-output has 2 decimals
    end = round(sc.manifest["duration"] / 2, 1)  # stopped before the configured end
    _sumo_collisions(sc, tmp_path, "--end", str(end))


@pytest.mark.parametrize("name", ["i80_18col_40-46s.txt", "i80_coifman-li_frames1000-1299.csv"])
def test_plain_sumo_ngsim(fixtures, tmp_path, name):
    # the Coifman-Li file is the bundled sample's: 39 warnings at t = 0.1 s before the fix
    _check(convert([fixtures / "ngsim" / name], tmp_path / "sc"), tmp_path)


def test_plain_sumo_highd(tmp_path):
    from tests.helpers import write_highd_recording
    _check(convert([write_highd_recording(tmp_path / "raw")], tmp_path / "sc", direction=1), tmp_path)


@pytest.mark.shared
def test_plain_sumo_commonroad_recorded_overlap(shared_data, tmp_path):
    """The recorded overlap of 513 and 504 (frames 0-2, 0.06-0.2 m sideways; 504 reaches
    0.65 m over its lane's border from its first frame) is one collision in plain SUMO too:
    504 is inserted on the lane it reaches into, so its first move re-inserts it at its
    offset with its shadow lane (:func:`sumo_pf.sumo.files.insertion_lanes`); inserted on its
    own lane's centre, SUMO never registered its partial occupation of lane 2 (0 pairs)."""
    sc = convert([shared_data / "commonroad" / "us101" / "USA_US101-10_1_T-1.xml"], tmp_path / "sc")
    first = re.search(r'<vehicle id="504" [^>]*lane="road_(\d)"', sc.fcd_file.read_text())
    assert first and first.group(1) == "2"  # recorded on lane 3
    _check(sc, tmp_path)
    assert len(_sumo_collisions(sc, tmp_path)) == 1


@pytest.mark.shared
def test_plain_sumo_commonroad(shared_data, tmp_path):
    """Vehicles that last straddled a lane border used to stay behind as invisible
    obstacles (4 pairs; :func:`sumo_pf.sumo.files.leave_rows`)."""
    _check(convert([shared_data / "commonroad" / "us101" / "USA_US101-22_1_T-1.xml"],
                   tmp_path / "sc"), tmp_path)
