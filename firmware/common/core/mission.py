"""Mission items as this vehicle stores and checks them: pure, on plain numbers (no clock, no I/O).

**Items.** :class:`MissionItem` mirrors MAVLink's MISSION_ITEM_INT field for field and is stored 1:1, so a
download returns exactly what was uploaded. :func:`validate_item` checks one item and raises
:class:`MissionItemError` carrying the specific ``MAV_MISSION_RESULT`` for the MISSION_ACK.

Frames and scaling (MAVLink ``services/mission.md``):

- global frames 0/3/5/6/10/11: x = latitude [deg] * 1e7, y = longitude [deg] * 1e7 (QGC and MAVProxy send the
  non-INT numbers 0/3 inside MISSION_ITEM_INT, still scaled by 1e7); the altitude z is ignored (ground robot);
- local frame 1 (LOCAL_NED): x = north [m] * 1e4, y = east [m] * 1e4 from the world origin;
- local frame 7 (LOCAL_OFFSET_NED): the same, relative to home (this vehicle's convention for missions);
- frame 2 (MISSION): commands without a position (DO_CHANGE_SPEED, NAV_DELAY, RTL, ...).

World frame: ENU (x east, y north, theta CCW from east), see ``protocol.geo``.

**Limits.** :func:`check_item_limits` refuses a position farther than NAV_MAX_DIST from home (MAVLink
``MAV_MISSION_INVALID_PARAM5_X`` / ``6_Y``), so that no stored mission can ask for a drive the vehicle was not
meant to make. The executor (``firmware.common.core.mission_run``) checks every item again
when a run starts, against the home and limit in force then.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from pymavlink.dialects.v20 import common as mavlink

from protocol.geo import Origin
from protocol.params import spec
from protocol.stepper_commands import MAV_CMD_STEP_TRAVERSE, decode_step_traverse

# ---------------------------------------------------------------------------------------------- items

GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})  # x, y = lat, lon [deg] * 1e7
LOCAL_FRAMES = frozenset({mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_OFFSET_NED})  # x, y = N, E [m] * 1e4
SUPPORTED_FRAMES = GLOBAL_FRAMES | LOCAL_FRAMES | {mavlink.MAV_FRAME_MISSION}
GLOBAL_SCALE = 1e7  # MISSION_ITEM_INT x/y per degree in global frames
LOCAL_SCALE = 1e4  # MISSION_ITEM_INT x/y per metre in local frames

NAV_WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT  # 16
NAV_RETURN_TO_LAUNCH = mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH  # 20
NAV_DELAY = mavlink.MAV_CMD_NAV_DELAY  # 93
DO_CHANGE_SPEED = mavlink.MAV_CMD_DO_CHANGE_SPEED  # 178
NAV_FIRST, NAV_LAST = mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LAST  # the MAV_CMD_NAV_* range
SUPPORTED_NAV = (NAV_WAYPOINT, NAV_DELAY, NAV_RETURN_TO_LAUNCH)

_INT32_MAX = 2**31 - 1
MIN_SPEED_MPS = spec("NAV_V_MAX").minimum  # the slowest cruise a mission may ask for (slower never arrives)


def frame_name(frame: int) -> str:
    entry = mavlink.enums["MAV_FRAME"].get(frame)
    return entry.name.removeprefix("MAV_FRAME_") if entry is not None else "unknown"


def command_name(command: int) -> str:
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else f"command {command}"


class MissionItemError(ValueError):
    """An item this vehicle refuses: ``result`` is the MAV_MISSION_RESULT for the ACK, ``reason`` one line."""

    def __init__(self, result: int, reason: str) -> None:
        super().__init__(reason)
        self.result = result
        self.reason = reason


class MissionPlanError(ValueError):
    """A stored mission that cannot be run from here (names the item; one line, says what to change)."""


@dataclass(frozen=True, eq=False)
class MissionItem:
    """One MISSION_ITEM_INT as stored: the fields of the message, nothing converted.

    ``param1..param4`` and ``z`` are floats and may be NaN (MAVLink's "unset"); ``x``/``y`` are int32 (see the
    module docstring for their scaling per frame). Equality treats NaN as equal to NaN, so a stored item
    equals the item it was built from and the item downloaded back.
    """

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = 0

    def _key(self) -> tuple:
        # NaN != NaN, and hash(nan) depends on the object: compare and hash NaNs as one token.
        return tuple(
            "nan" if isinstance(v, float) and math.isnan(v) else v
            for v in (getattr(self, f.name) for f in fields(self))
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MissionItem):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    @classmethod
    def from_mavlink(cls, msg: mavlink.MAVLink_message) -> MissionItem:
        """From a MISSION_ITEM_INT, or a legacy MISSION_ITEM (float x/y, converted to the INT scaling).

        Raises :class:`MissionItemError` (INVALID_PARAM5_X/6_Y) when a legacy item's x/y cannot be an int32.
        """
        legacy = msg.get_type() == "MISSION_ITEM"
        x = _int_coordinate(msg, "x", legacy, mavlink.MAV_MISSION_INVALID_PARAM5_X)
        y = _int_coordinate(msg, "y", legacy, mavlink.MAV_MISSION_INVALID_PARAM6_Y)
        return cls(
            seq=int(msg.seq),
            frame=int(msg.frame),
            command=int(msg.command),
            current=int(msg.current),
            autocontinue=int(msg.autocontinue),
            param1=float(msg.param1),
            param2=float(msg.param2),
            param3=float(msg.param3),
            param4=float(msg.param4),
            x=x,
            y=y,
            z=float(msg.z),
            mission_type=int(getattr(msg, "mission_type", 0)),
        )

    def to_mavlink(
        self, mav: mavlink.MAVLink, target_system: int, target_component: int
    ) -> mavlink.MAVLink_mission_item_int_message:
        """The MISSION_ITEM_INT carrying this item, addressed to (target_system, target_component)."""
        return mav.mission_item_int_encode(
            target_system,
            target_component,
            self.seq,
            self.frame,
            self.command,
            self.current,
            self.autocontinue,
            self.param1,
            self.param2,
            self.param3,
            self.param4,
            self.x,
            self.y,
            self.z,
            self.mission_type,
        )


def _int_coordinate(msg: mavlink.MAVLink_message, name: str, legacy: bool, result: int) -> int:
    """x or y of ``msg`` as MISSION_ITEM_INT stores it (legacy MISSION_ITEM: degrees or metres, scaled)."""
    value = getattr(msg, name)
    if not legacy and isinstance(value, int):
        return value
    value = float(value)
    positional = int(msg.command) == NAV_WAYPOINT
    if not math.isfinite(value):
        if positional:
            raise MissionItemError(result, f"item {msg.seq}: {name} is {value}: a waypoint needs a position")
        return 0  # an unused param5/6 of a command without a position
    if legacy and int(msg.frame) in GLOBAL_FRAMES:
        value *= GLOBAL_SCALE
    elif legacy and int(msg.frame) in LOCAL_FRAMES:
        value *= LOCAL_SCALE
    scaled = round(value)
    if abs(scaled) > _INT32_MAX:
        raise MissionItemError(result, f"item {msg.seq}: {name}={value:g} does not fit MISSION_ITEM_INT's int32")
    return scaled


def _unset(value: float) -> bool:
    return isinstance(value, float) and math.isnan(value)


def validate_item(item: MissionItem, max_items: int) -> None:
    """Raise :class:`MissionItemError` if this vehicle cannot store and run ``item``; return None if it can.

    Supported: NAV_WAYPOINT (param1 hold [s] >= 0, param2 acceptance radius [m] >= 0; NaN = 0 / default;
    param3/4 ignored), NAV_DELAY (param1 delay [s] >= 0), DO_CHANGE_SPEED (param2 speed [m/s] >= 0.01, -1 or
    NaN no change, -2 back to the default), NAV_RETURN_TO_LAUNCH. Other NAV commands are refused
    (MAV_MISSION_UNSUPPORTED); other known commands (DO_, CONDITION_, camera...) are stored and skipped at run
    time. Fence and rally items (mission_type 1, 2) are refused.
    """
    where = f"item {item.seq}"
    if item.mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
        raise MissionItemError(
            mavlink.MAV_MISSION_UNSUPPORTED, f"{where}: mission_type {item.mission_type} is not supported: only 0"
        )
    if not 0 <= item.seq < max_items:
        raise MissionItemError(
            mavlink.MAV_MISSION_INVALID_SEQUENCE, f"{where}: seq must be in 0..{max_items - 1} (this vehicle's size)"
        )
    if item.frame not in SUPPORTED_FRAMES:
        raise MissionItemError(
            mavlink.MAV_MISSION_UNSUPPORTED_FRAME,
            f"{where}: frame {item.frame} ({frame_name(item.frame)}) is not supported: use 0/3/5/6/10/11 "
            "(lat/lon * 1e7), 1/7 (local NED, m * 1e4) or 2 (no position)",
        )
    command = item.command
    if command == NAV_WAYPOINT:
        _check_waypoint(item, where)
    elif command == NAV_DELAY:
        _check_delay(item, where)
    elif command == DO_CHANGE_SPEED:
        _check_speed(item, where)
    elif command == NAV_RETURN_TO_LAUNCH:
        return
    elif command == MAV_CMD_STEP_TRAVERSE:  # the stepper's (protocol.stepper_commands); a wmr skips it
        try:
            decode_step_traverse(item.param1, item.param2)
        except ValueError as error:
            param = mavlink.MAV_MISSION_INVALID_PARAM1 if "param1" in str(error) else mavlink.MAV_MISSION_INVALID_PARAM2
            raise MissionItemError(param, f"{where}: {error}") from None
    elif NAV_FIRST <= command <= NAV_LAST or command not in mavlink.enums["MAV_CMD"]:
        raise MissionItemError(
            mavlink.MAV_MISSION_UNSUPPORTED,
            f"{where}: {command_name(command)} ({command}) is not supported: use NAV_WAYPOINT, NAV_DELAY, "
            "NAV_RETURN_TO_LAUNCH, DO_CHANGE_SPEED",
        )


def _check_non_negative(value: float, result: int, what: str) -> None:
    if _unset(value):
        return
    if not (math.isfinite(value) and value >= 0.0):
        raise MissionItemError(result, f"{what} must be >= 0 (or NaN for unset), not {value!r}")


def _check_waypoint(item: MissionItem, where: str) -> None:
    if item.frame not in GLOBAL_FRAMES | LOCAL_FRAMES:
        raise MissionItemError(
            mavlink.MAV_MISSION_UNSUPPORTED_FRAME,
            f"{where}: NAV_WAYPOINT in frame {item.frame} ({frame_name(item.frame)}) has no position: use "
            "0/3/5/6/10/11 or 1/7",
        )
    _check_non_negative(item.param1, mavlink.MAV_MISSION_INVALID_PARAM1, f"{where}: hold time (param1, s)")
    _check_non_negative(item.param2, mavlink.MAV_MISSION_INVALID_PARAM2, f"{where}: acceptance radius (param2, m)")
    for name, result in (("x", mavlink.MAV_MISSION_INVALID_PARAM5_X), ("y", mavlink.MAV_MISSION_INVALID_PARAM6_Y)):
        value = getattr(item, name)
        if not isinstance(value, int) or isinstance(value, bool):
            raise MissionItemError(result, f"{where}: {name}={value!r} must be an integer (MISSION_ITEM_INT scaling)")
    if item.frame in GLOBAL_FRAMES:
        lat_deg, lon_deg = item.x / GLOBAL_SCALE, item.y / GLOBAL_SCALE
        if not -90.0 <= lat_deg <= 90.0:
            raise MissionItemError(
                mavlink.MAV_MISSION_INVALID_PARAM5_X, f"{where}: latitude {lat_deg:g} deg is outside -90..90"
            )
        if not -180.0 <= lon_deg <= 180.0:
            raise MissionItemError(
                mavlink.MAV_MISSION_INVALID_PARAM6_Y, f"{where}: longitude {lon_deg:g} deg is outside -180..180"
            )
    if not math.isfinite(item.z):
        # Ignored by a ground robot, but a waypoint without an altitude means a broken planner.
        raise MissionItemError(mavlink.MAV_MISSION_INVALID_PARAM7, f"{where}: altitude z={item.z!r} must be finite")


def _check_delay(item: MissionItem, where: str) -> None:
    if item.param1 == -1.0:
        raise MissionItemError(
            mavlink.MAV_MISSION_INVALID_PARAM1,
            f"{where}: NAV_DELAY param1=-1 asks for a time of day: time-of-day delays are not supported; give "
            "the delay in seconds",
        )
    if not (math.isfinite(item.param1) and item.param1 >= 0.0):
        raise MissionItemError(
            mavlink.MAV_MISSION_INVALID_PARAM1,
            f"{where}: NAV_DELAY param1 (delay, s) must be >= 0, not {item.param1!r}",
        )


def _check_speed(item: MissionItem, where: str) -> None:
    speed = item.param2
    if _unset(speed) or speed in (-1.0, -2.0):
        return
    if not (math.isfinite(speed) and speed >= MIN_SPEED_MPS):
        raise MissionItemError(
            mavlink.MAV_MISSION_INVALID_PARAM2,
            f"{where}: DO_CHANGE_SPEED param2 (speed, m/s) must be at least {MIN_SPEED_MPS:g} (NAV_V_MAX's lowest), "
            f"-1 (no change) or -2 (default), not {speed!r}",
        )


def item_position(item: MissionItem, origin: Origin, home_xy_m: tuple[float, float] | None) -> tuple[float, float]:
    """World position (x_east_m, y_north_m) of a positional item; z (altitude) is ignored.

    LOCAL_NED: north = x / 1e4, east = y / 1e4 from the world origin; LOCAL_OFFSET_NED: the same from home
    ``home_xy_m`` (x_east_m, y_north_m); global frames: lat/lon = x/y / 1e7 on ``origin``'s tangent plane.
    Raises :class:`MissionPlanError` for a frame without a position or an offset item without a home.
    """
    if item.frame in GLOBAL_FRAMES:
        return origin.to_local(item.x / GLOBAL_SCALE, item.y / GLOBAL_SCALE)
    if item.frame not in LOCAL_FRAMES:
        raise MissionPlanError(f"item {item.seq}: frame {item.frame} ({frame_name(item.frame)}) has no position")
    east_m, north_m = item.y / LOCAL_SCALE, item.x / LOCAL_SCALE
    if item.frame == mavlink.MAV_FRAME_LOCAL_NED:
        return east_m, north_m
    if home_xy_m is None:
        raise MissionPlanError(f"item {item.seq}: LOCAL_OFFSET_NED is relative to home, and there is none: set home")
    return home_xy_m[0] + east_m, home_xy_m[1] + north_m


def check_item_limits(
    item: MissionItem,
    origin: Origin,
    home_xy_m: tuple[float, float] | None,
    centre_xy_m: tuple[float, float],
    max_dist_m: float,
) -> None:
    """Raise :class:`MissionItemError` if ``item``'s position is farther than ``max_dist_m`` [m] from
    ``centre_xy_m`` (home, world ENU; without a home the vehicle's position); items without one pass.

    The result names the coordinate that is off most: INVALID_PARAM5_X (latitude, north) or
    INVALID_PARAM6_Y (longitude, east). An offset item without a home passes here (running it says why not).
    """
    if item.command != NAV_WAYPOINT or item.frame not in GLOBAL_FRAMES | LOCAL_FRAMES:
        return
    if item.frame == mavlink.MAV_FRAME_LOCAL_OFFSET_NED and home_xy_m is None:
        return
    east_m, north_m = item_position(item, origin, home_xy_m)
    d_east, d_north = east_m - centre_xy_m[0], north_m - centre_xy_m[1]
    distance = math.hypot(d_east, d_north)
    if distance <= max_dist_m:
        return
    north_is_off = abs(d_north) >= abs(d_east)
    result = mavlink.MAV_MISSION_INVALID_PARAM5_X if north_is_off else mavlink.MAV_MISSION_INVALID_PARAM6_Y
    raise MissionItemError(
        result,
        f"item {item.seq}: {distance_text(distance)} from home, beyond NAV_MAX_DIST {max_dist_m:g} m: move the "
        "waypoint closer or raise NAV_MAX_DIST",
    )


def distance_text(distance_m: float) -> str:
    """A distance as a text shows it: metres, or kilometres from 10 km."""
    return f"{distance_m / 1000.0:,.1f} km" if distance_m >= 10_000.0 else f"{distance_m:,.0f} m"
