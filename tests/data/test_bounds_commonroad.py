"""CommonRoad reader on scenes built here: bounds, time order, ids, bad bytes (issue 12)."""
from __future__ import annotations

from pathlib import Path

import pytest

from sumo_pf.data.readers import read
from sumo_pf.errors import InputError


def _state(tag: str, t: int | str, x: float, y: float = -1.75, v: float = 10.0) -> str:
    return (f"<{tag}><position><point><x>{x}</x><y>{y}</y></point></position>"
            f"<orientation><exact>0.0</exact></orientation><time><exact>{t}</exact></time>"
            f"<velocity><exact>{v}</exact></velocity>"
            f"<acceleration><exact>0.0</exact></acceleration></{tag}>")


def _bound(name: str, y: float, x_nan: bool = False) -> str:
    pts = "".join(f"<point><x>{'nan' if x_nan and x == 100 else x}</x><y>{y}</y></point>"
                  for x in (0, 100, 200))
    return f"<{name}>{pts}</{name}>"


def scene(times: list[int | str] | None = None, oid: str = "10", dt: str = "0.1",
          width: str = "1.8", x_nan: bool = False, x0: float = 20.0) -> str:
    """Two straight lanelets (3.5 m) along +x and one car driving at 10 m/s."""
    times = list(range(6)) if times is None else times
    states = "".join(_state("state", t, x0 + 1.0 * k) for k, t in enumerate(times[1:], start=1))
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<commonRoad timeStepSize="{dt}" benchmarkID="TEST-1" commonRoadVersion="2020a">
<lanelet id="1">{_bound("leftBound", 0.0, x_nan)}{_bound("rightBound", -3.5)}
<adjacentRight ref="2" drivingDir="same"/></lanelet>
<lanelet id="2">{_bound("leftBound", -3.5)}{_bound("rightBound", -7.0)}
<adjacentLeft ref="1" drivingDir="same"/></lanelet>
<dynamicObstacle id="{oid}"><type>car</type>
<shape><rectangle><length>4.5</length><width>{width}</width></rectangle></shape>
{_state("initialState", times[0], x0)}<trajectory>{states}</trajectory></dynamicObstacle>
<dynamicObstacle id="11"><type>car</type>
<shape><rectangle><length>4.5</length><width>1.8</width></rectangle></shape>
{_state("initialState", 0, 60.0, -5.25)}<trajectory>{"".join(_state("state", k, 60.0 + k, -5.25) for k in range(1, 6))}</trajectory></dynamicObstacle>
</commonRoad>
"""


def _write(tmp_path: Path, text: str | bytes) -> Path:
    p = tmp_path / "scene.xml"
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return p


def _refused(p: Path, match: str, column: str | None = None) -> InputError:
    with pytest.raises(InputError) as info:
        read(p)
    assert match in info.value.message, info.value.one_line()
    assert info.value.file == str(p)
    if column is not None:
        assert column in str(info.value.column)
    return info.value


def test_sane_scene_reads(tmp_path):
    t = read(_write(tmp_path, scene()))
    assert t.n_vehicles == 2 and len(t.df) == 12 and t.dt == pytest.approx(0.1)


def test_time_step_1e12_is_refused_before_any_allocation(tmp_path):
    e = _refused(_write(tmp_path, scene(times=[0, 1, 2, 3, 4, 1000000000000])), "beyond", "time")
    assert e.row is not None


def test_reversed_time_is_refused(tmp_path):
    e = _refused(_write(tmp_path, scene(times=[5, 4, 3, 2, 1, 0])), "does not follow", "time")
    assert e.row is not None


def test_id_above_2_63_is_refused_in_one_line(tmp_path):
    _refused(_write(tmp_path, scene(oid=str(2 ** 63 + 5))), "64 bits", "id")


def test_nan_lanelet_point_is_refused(tmp_path):
    _refused(_write(tmp_path, scene(x_nan=True)), "not a finite number", "leftBound/point/x")


def test_invalid_utf8_is_refused(tmp_path):
    text = scene().encode().replace(b"<type>car</type>", b"<type>c\xff\xfer</type>", 1)
    with pytest.raises(InputError) as info:
        read(_write(tmp_path, text), format="commonroad")
    assert info.value.file is not None and "\n" not in info.value.one_line()


@pytest.mark.parametrize("dt", ["1e12", "1e-9", "nan", "inf"])
def test_absurd_time_step_size_is_refused(tmp_path, dt):
    _refused(_write(tmp_path, scene(dt=dt)), "time", "timeStepSize")


def test_negative_width_refused_or_kept_with_a_note(tmp_path):
    p = _write(tmp_path, scene(width="-1.0"))
    _refused(p, "vehicle width", "width")
    t = read(p, allow_implausible=True)
    assert any("6 implausible row(s)" in n for n in t.meta.notes)


def test_state_at_1e12_metres_is_refused(tmp_path):
    _refused(_write(tmp_path, scene(x0=1e12)), "not a position on a road", "position")
