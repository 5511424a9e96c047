"""groundstation.mission_files: .plan and .waypoints round trips, wire quantization, one-line errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from groundstation.mission_files import (
    Home,
    Mission,
    MissionFileError,
    MissionItem,
    checked_item,
    mission_text,
    parse_plan,
    parse_waypoints,
    plan_text,
    read_mission,
    waypoints_text,
    write_mission,
)
from tests.conftest import REPO_ROOT

MISSIONS = sorted((REPO_ROOT / "missions").glob("*.plan")) + sorted((REPO_ROOT / "missions").glob("*.waypoints"))


def _sample() -> Mission:
    items = (
        checked_item("speed", 178, 2, [1, 0.4, -1, 0, 0, 0, 0], True),
        checked_item("wp", 16, 3, [0, 0.2, 0, None, 47.3977432, 8.5456207, 0], True),
        checked_item("wp", 16, 0, [1.5, 0.3, 0.1, 90, -35.3632621, 149.1652374, 12.25], False),
        checked_item("local", 16, 7, [0, 0, 0, None, 1.2345, -2.5, 0], True),
        checked_item("delay", 93, 2, [3, -1, -1, -1, 0, 0, 0], True),
    )
    return Mission(items, Home(47.3977432, 8.5455942, 488.0))


def test_examples_exist() -> None:
    names = {p.name for p in MISSIONS}
    for shape in ("paper", "square", "figure_eight"):
        assert {f"{shape}.plan", f"{shape}.waypoints"} <= names


@pytest.mark.parametrize("path", MISSIONS, ids=lambda p: p.name)
def test_example_reads_and_writes_back_identically(path: Path) -> None:
    mission = read_mission(path)
    # A path needs a speed and at least three corners; the stepper's is its one traverse item.
    assert mission.home is not None and len(mission.items) >= (1 if path.stem.startswith("stepper") else 4)
    assert mission_text(mission, path) == path.read_text(encoding="utf-8")


@pytest.mark.parametrize("shape", ["paper", "square", "figure_eight", "stepper_step"])
def test_plan_and_waypoints_of_an_example_hold_the_same_mission(shape: str) -> None:
    plan = read_mission(REPO_ROOT / "missions" / f"{shape}.plan")
    wpl = read_mission(REPO_ROOT / "missions" / f"{shape}.waypoints")
    assert plan == wpl


def test_examples_are_what_the_generator_writes() -> None:
    import subprocess
    import sys

    result = subprocess.run(
        [sys.executable, "tools/make_example_missions.py", "--check"], cwd=REPO_ROOT, capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr


@pytest.mark.parametrize("suffix", [".plan", ".waypoints"])
def test_write_read_write_is_identity(tmp_path: Path, suffix: str) -> None:
    mission = _sample()
    path = tmp_path / f"m{suffix}"
    write_mission(mission, path)
    again = read_mission(path)
    assert again == mission  # NaN params compare equal (one canonical NaN)
    assert math.isnan(again.items[1].param4)
    second = tmp_path / f"n{suffix}"
    write_mission(again, second)
    assert second.read_text() == path.read_text()


def test_plan_and_waypoints_agree(tmp_path: Path) -> None:
    mission = _sample()
    assert parse_plan(plan_text(mission)) == parse_waypoints(waypoints_text(mission)) == mission


def test_wire_round_trip_is_identity() -> None:
    """Values survive MISSION_ITEM_INT: x/y as int32 (1e7 global, 1e4 local), params and z as float32."""
    for item in _sample().items:
        x_int, y_int = item.wire_xy()
        assert all(isinstance(v, int) for v in (x_int, y_int))
        back = MissionItem.from_wire(
            item.command, item.frame, item.params7[:4], x_int, y_int, item.z, item.autocontinue
        )
        assert back == item


def test_reading_quantizes_like_the_wire() -> None:
    item = checked_item("x", 16, 3, [0, 0.2, 0, 0, 47.123456789, 8.987654321, 1.1], True)
    assert item.wire_xy() == (471234568, 89876543)
    assert item.x == 47.1234568
    assert item.param2 == pytest.approx(0.2, abs=1e-8) and item.param2 != 0.2  # float32
    local = checked_item("x", 16, 1, [0, 0, 0, 0, 1.23456, -0.00004, 0], True)
    assert local.wire_xy() == (12346, 0)


def test_waypoints_line_zero_is_home_not_an_item() -> None:
    text = "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.1\t8.2\t400.5\t1\n1\t0\t3\t16\t0\t0\t0\t0\t47.2\t8.3\t0\t1\n"
    mission = parse_waypoints(text)
    assert mission.home == Home(47.1, 8.2, 400.5)
    assert len(mission.items) == 1 and mission.items[0].x == 47.2
    # Written back with home on line 0; coordinates with all 7 decimals (1e-7 degrees, the wire's resolution).
    assert waypoints_text(mission) == (
        "QGC WPL 110\n"
        "0\t1\t0\t16\t0\t0\t0\t0\t47.1000000\t8.2000000\t400.5\t1\n"
        "1\t0\t3\t16\t0\t0\t0\t0\t47.2000000\t8.3000000\t0\t1\n"
    )


def test_plan_without_home_gets_the_first_global_item() -> None:
    mission = Mission((checked_item("wp", 16, 3, [0, 0, 0, 0, 47.5, 8.5, 0], True),), None)
    doc = json.loads(plan_text(mission))
    assert doc["mission"]["plannedHomePosition"] == [47.5, 8.5, 0]


def _plan_doc() -> dict:
    return json.loads(plan_text(_sample()))


def _error(tmp_path: Path, name: str, text: str) -> str:
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(MissionFileError) as info:
        read_mission(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(str(path))
    return message


def test_truncated_json(tmp_path: Path) -> None:
    text = plan_text(_sample())
    message = _error(tmp_path, "cut.plan", text[: len(text) // 2])
    assert "not valid JSON" in message and "line" in message


def test_wrong_file_type(tmp_path: Path) -> None:
    doc = _plan_doc()
    doc["fileType"] = "GeoFence"
    assert "fileType is 'GeoFence'" in _error(tmp_path, "fence.plan", json.dumps(doc))


def test_complex_item_is_refused(tmp_path: Path) -> None:
    doc = _plan_doc()
    doc["mission"]["items"][2]["type"] = "ComplexItem"
    assert "item 2: type 'ComplexItem'" in _error(tmp_path, "survey.plan", json.dumps(doc))


@pytest.mark.parametrize(
    ("index", "expected"),
    [(4, "item 1: latitude (param5) is NaN/null"), (5, "item 1: longitude (param6) is NaN/null")],
)
def test_null_coordinate_in_plan(tmp_path: Path, index: int, expected: str) -> None:
    doc = _plan_doc()
    doc["mission"]["items"][1]["params"][index] = None
    assert expected in _error(tmp_path, "nan.plan", json.dumps(doc))


def test_nan_literal_in_plan(tmp_path: Path) -> None:
    doc = _plan_doc()
    text = json.dumps(doc).replace('"params": [0, 0.2, 0, null', '"params": [0, 0.2, 0, NaN', 1)
    assert "NaN is not JSON" in _error(tmp_path, "nanlit.plan", text)


def test_unsupported_frame_and_bad_latitude(tmp_path: Path) -> None:
    doc = _plan_doc()
    doc["mission"]["items"][1]["frame"] = 8
    assert "item 1: frame 8 is not supported" in _error(tmp_path, "frame.plan", json.dumps(doc))
    doc = _plan_doc()
    doc["mission"]["items"][1]["params"][4] = 123.0
    assert "item 1: latitude 123 is outside" in _error(tmp_path, "lat.plan", json.dumps(doc))


def test_bad_wpl_lines(tmp_path: Path) -> None:
    good = waypoints_text(_sample()).splitlines()
    bad_number = [*good[:3], good[3].replace("47.3977432", "47.39x", 1), *good[4:]]
    assert "line 4: param5 '47.39x' is not a number" in _error(tmp_path, "a.waypoints", "\n".join(bad_number))
    short = [*good[:2], "1\t0\t3\t16\t0", *good[3:]]
    assert "line 3: 5 columns, expected 12" in _error(tmp_path, "b.waypoints", "\n".join(short))
    wrong_seq = [*good[:2], good[2].replace("1", "7", 1), *good[3:]]
    assert "line 3: seq 7, expected 1" in _error(tmp_path, "c.waypoints", "\n".join(wrong_seq))
    nan_lat = [*good[:3], good[3].replace("47.3977432", "nan", 1), *good[4:]]
    assert "line 4: latitude (param5) is NaN" in _error(tmp_path, "d.waypoints", "\n".join(nan_lat))
    assert "expected the header 'QGC WPL 110'" in _error(tmp_path, "e.waypoints", "QGC WPL 100\n")
    assert "no home line" in _error(tmp_path, "f.waypoints", "QGC WPL 110\n")


def test_unknown_extension_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(MissionFileError, match=r"unknown mission file type '\.txt'"):
        read_mission(tmp_path / "m.txt")
    with pytest.raises(MissionFileError, match="cannot read"):
        read_mission(tmp_path / "missing.plan")
