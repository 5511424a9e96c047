"""Mission items: validation result codes, NaN handling, MAVLink round trips, positions in every frame."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from firmware.common.core.mission import (
    MIN_SPEED_MPS,
    MissionItem,
    MissionItemError,
    MissionPlanError,
    check_item_limits,
    item_position,
    validate_item,
)
from protocol.geo import Origin

NAN = float("nan")
ORIGIN = Origin(47.397742, 8.545594, 488.0)
HOME_XY_M = (1.5, -2.0)
GCS = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)


def wire(msg: mavlink.MAVLink_message) -> mavlink.MAVLink_message:
    """``msg`` as the vehicle receives it: packed by the GCS and parsed back from bytes."""
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(GCS)))


def waypoint(**fields) -> MissionItem:
    base = dict(seq=3, frame=6, command=16, param1=0.0, param2=NAN, param3=NAN, param4=NAN, x=473977420, y=85455940)
    base.update(fields)
    return MissionItem(**base)


def result_of(item: MissionItem, max_items: int = 10) -> int:
    with pytest.raises(MissionItemError) as info:
        validate_item(item, max_items)
    assert f"item {item.seq}" in info.value.reason  # every reason names the item
    assert "\n" not in info.value.reason
    return info.value.result


# ---------------------------------------------------------------------------------------------- accepted


@pytest.mark.parametrize("frame", [0, 3, 5, 6, 10, 11, 1, 7])
def test_a_waypoint_in_every_supported_position_frame_is_accepted(frame: int) -> None:
    validate_item(waypoint(frame=frame), 10)


@pytest.mark.parametrize(
    "item",
    [
        waypoint(param1=NAN, param2=NAN, param3=NAN, param4=NAN),  # everything optional unset
        waypoint(param1=5.0, param2=0.0),
        MissionItem(3, 2, 93, param1=0.0),  # NAV_DELAY 0 s
        MissionItem(3, 2, 93, param1=2.5, param2=NAN, param3=NAN, param4=NAN),
        MissionItem(3, 2, 178, param1=1.0, param2=0.3, param3=-1.0),  # DO_CHANGE_SPEED
        MissionItem(3, 2, 178, param2=-1.0),  # no change
        MissionItem(3, 2, 178, param2=NAN),  # no change
        MissionItem(3, 2, 178, param2=-2.0),  # back to the default
        MissionItem(3, 2, 20, z=NAN),  # RTL
        MissionItem(3, 3, 20),  # RTL in a global frame (MAVProxy's WPL files)
        MissionItem(3, 2, 2000, param1=NAN),  # IMAGE_START_CAPTURE: stored, skipped at run time
        MissionItem(3, 0, 112, param1=3.0),  # CONDITION_DELAY
        MissionItem(3, 2, 183, param1=1.0, param2=1500.0),  # DO_SET_SERVO
    ],
)
def test_supported_and_stored_items_pass(item: MissionItem) -> None:
    validate_item(item, 10)


# ---------------------------------------------------------------------------------------------- refused


@pytest.mark.parametrize("frame", [4, 8, 9, 12, 20, 21])
def test_unsupported_frames_are_named(frame: int) -> None:
    with pytest.raises(MissionItemError) as info:
        validate_item(waypoint(frame=frame), 10)
    assert info.value.result == mavlink.MAV_MISSION_UNSUPPORTED_FRAME
    assert f"frame {frame} (" in info.value.reason


def test_a_waypoint_in_the_mission_frame_has_no_position() -> None:
    assert result_of(waypoint(frame=2)) == mavlink.MAV_MISSION_UNSUPPORTED_FRAME


@pytest.mark.parametrize("command", [17, 19, 21, 22, 82, 95])  # LOITER_UNLIM, LOITER_TIME, LAND, TAKEOFF, ...
def test_other_nav_commands_are_unsupported_and_named(command: int) -> None:
    with pytest.raises(MissionItemError) as info:
        validate_item(MissionItem(3, 3, command), 10)
    assert info.value.result == mavlink.MAV_MISSION_UNSUPPORTED
    assert f"({command})" in info.value.reason


def test_an_unknown_command_is_unsupported() -> None:
    assert result_of(MissionItem(3, 2, 12345)) == mavlink.MAV_MISSION_UNSUPPORTED


@pytest.mark.parametrize(
    ("item", "result"),
    [
        (waypoint(param1=-1.0), mavlink.MAV_MISSION_INVALID_PARAM1),
        (waypoint(param1=math.inf), mavlink.MAV_MISSION_INVALID_PARAM1),
        (waypoint(param2=-0.5), mavlink.MAV_MISSION_INVALID_PARAM2),
        (waypoint(x=int(90.5e7)), mavlink.MAV_MISSION_INVALID_PARAM5_X),
        (waypoint(x=int(-91e7)), mavlink.MAV_MISSION_INVALID_PARAM5_X),
        (waypoint(y=int(180.5e7)), mavlink.MAV_MISSION_INVALID_PARAM6_Y),
        (waypoint(x=NAN), mavlink.MAV_MISSION_INVALID_PARAM5_X),
        (waypoint(y=NAN), mavlink.MAV_MISSION_INVALID_PARAM6_Y),
        (waypoint(z=NAN), mavlink.MAV_MISSION_INVALID_PARAM7),
        (waypoint(z=math.inf), mavlink.MAV_MISSION_INVALID_PARAM7),
        (MissionItem(3, 2, 93, param1=-2.0), mavlink.MAV_MISSION_INVALID_PARAM1),
        (MissionItem(3, 2, 93, param1=NAN), mavlink.MAV_MISSION_INVALID_PARAM1),
        (MissionItem(3, 2, 178, param2=0.0), mavlink.MAV_MISSION_INVALID_PARAM2),
        (MissionItem(3, 2, 178, param2=-3.0), mavlink.MAV_MISSION_INVALID_PARAM2),
        (MissionItem(3, 2, 178, param2=math.inf), mavlink.MAV_MISSION_INVALID_PARAM2),
        (MissionItem(3, 2, 178, param2=0.001), mavlink.MAV_MISSION_INVALID_PARAM2),  # slower than NAV_V_MAX's lowest
        (MissionItem(3, 2, 178, param2=1e-45), mavlink.MAV_MISSION_INVALID_PARAM2),
        (waypoint(seq=10), mavlink.MAV_MISSION_INVALID_SEQUENCE),
        (waypoint(mission_type=1), mavlink.MAV_MISSION_UNSUPPORTED),
    ],
)
def test_out_of_range_values_give_the_specific_result(item: MissionItem, result: int) -> None:
    assert result_of(item) == result


def test_a_time_of_day_delay_is_refused_with_a_reason() -> None:
    item = MissionItem(4, 2, 93, param1=-1.0, param2=12.0, param3=30.0, param4=0.0)
    with pytest.raises(MissionItemError) as info:
        validate_item(item, 10)
    assert info.value.result == mavlink.MAV_MISSION_INVALID_PARAM1
    assert "time-of-day delays are not supported" in info.value.reason


def test_nan_params_of_a_positional_item_are_spec_allowed_but_not_its_position() -> None:
    validate_item(waypoint(param1=NAN, param2=NAN, param3=NAN, param4=NAN), 10)
    assert result_of(waypoint(x=NAN)) == mavlink.MAV_MISSION_INVALID_PARAM5_X


# ---------------------------------------------------------------------------------------------- messages


def test_from_and_to_mavlink_round_trip_exactly_including_nans() -> None:
    item = MissionItem(2, 6, 16, 1, 1, 1.5, NAN, 0.0, NAN, 473977420, 85455940, 12.5, 0)
    msg = wire(item.to_mavlink(GCS, 1, 1))
    assert msg.get_type() == "MISSION_ITEM_INT"
    assert (msg.target_system, msg.target_component) == (1, 1)
    back = MissionItem.from_mavlink(msg)
    assert back == item
    assert math.isnan(back.param2) and math.isnan(back.param4)
    assert hash(back) == hash(item)
    assert back != MissionItem(2, 6, 16, 1, 1, 1.5, 0.0, 0.0, NAN, 473977420, 85455940, 12.5, 0)


def test_a_legacy_mission_item_is_converted_to_the_int_scaling() -> None:
    global_msg = wire(GCS.mission_item_encode(1, 1, 0, 3, 16, 1, 1, 0.0, NAN, 0.0, NAN, 47.3978, 8.5457, 10.0))
    local_msg = wire(GCS.mission_item_encode(1, 1, 1, 1, 16, 0, 1, 0.0, 0.5, 0.0, 0.0, 2.25, -1.5, 0.0))
    delay_msg = wire(GCS.mission_item_encode(1, 1, 2, 2, 93, 0, 1, 3.0, NAN, NAN, NAN, NAN, NAN, NAN))
    g, loc, d = (MissionItem.from_mavlink(m) for m in (global_msg, local_msg, delay_msg))
    # float32 on the wire: lat/lon keep about 7 significant digits.
    assert abs(g.x - 473978000) <= 10 and abs(g.y - 85457000) <= 10
    assert (loc.x, loc.y) == (22500, -15000)
    assert (d.x, d.y, d.param1) == (0, 0, 3.0)  # unused NaN param5/6 of a delay become 0
    for item in (g, loc, d):
        validate_item(item, 10)


def test_a_legacy_waypoint_with_a_nan_position_is_refused() -> None:
    msg = wire(GCS.mission_item_encode(1, 1, 0, 3, 16, 1, 1, 0.0, 0.0, 0.0, 0.0, NAN, 8.5, 10.0))
    with pytest.raises(MissionItemError) as info:
        MissionItem.from_mavlink(msg)
    assert info.value.result == mavlink.MAV_MISSION_INVALID_PARAM5_X


# ---------------------------------------------------------------------------------------------- positions


def equivalent_items(east_m: float, north_m: float) -> dict[int, MissionItem]:
    """The same point in frames 0, 3, 6 (lat/lon * 1e7), 1 (NED from the origin), 7 (NED from home)."""
    lat, lon = ORIGIN.to_global(east_m, north_m)
    ll = {"x": round(lat * 1e7), "y": round(lon * 1e7)}
    off_e, off_n = east_m - HOME_XY_M[0], north_m - HOME_XY_M[1]
    return {
        0: waypoint(frame=0, **ll),
        3: waypoint(frame=3, **ll),
        6: waypoint(frame=6, **ll),
        1: waypoint(frame=1, x=round(north_m * 1e4), y=round(east_m * 1e4)),
        7: waypoint(frame=7, x=round(off_n * 1e4), y=round(off_e * 1e4)),
    }


@pytest.mark.parametrize(("east_m", "north_m"), [(0.0, 0.0), (12.34, -5.67), (-80.0, 150.0)])
def test_frames_0_3_6_1_7_give_the_same_position(east_m: float, north_m: float) -> None:
    for frame, item in equivalent_items(east_m, north_m).items():
        x, y = item_position(item, ORIGIN, HOME_XY_M)
        # 1e-7 deg of latitude is 1.1 cm: the global frames' quantisation.
        tol = 0.012 if frame in (0, 3, 6) else 1e-4
        assert math.hypot(x - east_m, y - north_m) <= tol, frame


def test_local_ned_is_north_x_east_y() -> None:
    assert item_position(waypoint(frame=1, x=30000, y=-10000), ORIGIN, None) == pytest.approx((-1.0, 3.0))


def test_an_offset_item_without_home_cannot_be_placed() -> None:
    with pytest.raises(MissionPlanError, match="item 3: LOCAL_OFFSET_NED"):
        item_position(waypoint(frame=7), ORIGIN, None)


# ---------------------------------------------------------------------------------------------- distance limit

INT32_MAX, INT32_MIN = 2**31 - 1, -(2**31)
LIMIT_M = 1000.0


def limit_result(item: MissionItem, home=HOME_XY_M) -> int | None:
    """The MAV_MISSION_RESULT check_item_limits refuses ``item`` with (1000 m from ``home``), None if it passes."""
    try:
        check_item_limits(item, ORIGIN, home, home if home is not None else (0.0, 0.0), LIMIT_M)
    except MissionItemError as err:
        assert f"item {item.seq}" in err.reason and "NAV_MAX_DIST 1000 m" in err.reason and "\n" not in err.reason
        return err.result
    return None


def local(frame: int, north_m: float, east_m: float) -> MissionItem:
    return MissionItem(3, frame, 16, param2=NAN, x=round(north_m * 1e4), y=round(east_m * 1e4))


@pytest.mark.parametrize(
    ("item", "result"),
    [
        (local(1, 0.0, 900.0), None),  # LOCAL_NED, from the world origin: 900 m east, 900.1 m from home
        (local(1, 0.0, 1200.0), mavlink.MAV_MISSION_INVALID_PARAM6_Y),  # east is y
        (local(1, -1200.0, 0.0), mavlink.MAV_MISSION_INVALID_PARAM5_X),  # north is x
        (local(7, 999.0, 0.0), None),  # LOCAL_OFFSET_NED: from home
        (local(7, 0.0, -1001.0), mavlink.MAV_MISSION_INVALID_PARAM6_Y),
        (MissionItem(3, 1, 16, x=INT32_MAX, y=INT32_MAX), mavlink.MAV_MISSION_INVALID_PARAM5_X),  # 214 km
        (MissionItem(3, 7, 16, x=INT32_MIN, y=0), mavlink.MAV_MISSION_INVALID_PARAM5_X),
        (MissionItem(3, 7, 16, x=0, y=INT32_MIN), mavlink.MAV_MISSION_INVALID_PARAM6_Y),
        (waypoint(x=473977420 + 50_000), None),  # global, 556 m north of the origin
        (waypoint(x=1, y=0), mavlink.MAV_MISSION_INVALID_PARAM5_X),  # the lat 1e-7, lon 0
        (waypoint(x=900_000_000), mavlink.MAV_MISSION_INVALID_PARAM5_X),  # the north pole
        (waypoint(x=473977420, y=-1_800_000_000), mavlink.MAV_MISSION_INVALID_PARAM6_Y),  # the antimeridian
        (MissionItem(3, 2, 178, param2=0.3, x=INT32_MAX, y=INT32_MIN), None),  # no position: x/y unused
        (MissionItem(3, 2, 93, param1=5.0, x=INT32_MAX), None),
    ],
)
def test_a_position_farther_from_home_than_the_limit_is_refused_with_its_coordinate(item, result) -> None:
    assert limit_result(item) == result


def test_an_offset_item_without_a_home_is_left_to_the_run_to_refuse() -> None:
    assert limit_result(local(7, 5000.0, 0.0), home=None) is None


def test_the_slowest_mission_speed_is_nav_v_max_s_lowest() -> None:
    validate_item(MissionItem(3, 2, 178, param2=MIN_SPEED_MPS), 10)
    validate_item(MissionItem(3, 2, 178, param2=1e30), 10)  # faster than NAV_V_MAX: limited when run
