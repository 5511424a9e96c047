"""Mission items and the mission executor: pure, on plain numbers (no clock, no I/O).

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

**Executor.** :func:`start_run` plans a run and :func:`mission_step` advances it by one control tick, giving
the reference the tracker follows and the events the shell reports. The motion is split into *segments*:
consecutive NAV_WAYPOINTs form one :func:`~firmware.core.trajectory.waypoint_trajectory` from the robot's pose
when the segment begins, so the reference is continuous through them (corners cut within the tolerance). A
segment ends at a waypoint with a hold time, before a NAV_DELAY, at home for an RTL (then the mission
completes) or at the last item. Holds and delays keep the reference at rest; DO_CHANGE_SPEED caps the cruise
speed of the legs after it; other DO_/CONDITION_ items are skipped with a text.
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from firmware.core.tracking_error import Posture
from firmware.core.trajectory import (
    ReferenceSample,
    Trajectory,
    TrajectoryError,
    TrajectoryLimits,
    waypoint_trajectory,
)
from firmware.vehicle_api import MISSION_STATE_ACTIVE, MISSION_STATE_COMPLETE
from protocol.geo import Origin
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
NAV_FIRST, NAV_LAST = 16, 95  # MAV_CMD_NAV_* range (MAV_CMD_NAV_LAST = 95)
SUPPORTED_NAV = (NAV_WAYPOINT, NAV_DELAY, NAV_RETURN_TO_LAUNCH)

_INT32_MAX = 2**31 - 1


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
    param3/4 ignored), NAV_DELAY (param1 delay [s] >= 0), DO_CHANGE_SPEED (param2 speed [m/s] > 0, -1 or NaN
    no change, -2 back to the default), NAV_RETURN_TO_LAUNCH. Other NAV commands are refused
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
    if not (math.isfinite(speed) and speed > 0.0):
        raise MissionItemError(
            mavlink.MAV_MISSION_INVALID_PARAM2,
            f"{where}: DO_CHANGE_SPEED param2 (speed, m/s) must be > 0, -1 (no change) or -2 (default), not {speed!r}",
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


# ---------------------------------------------------------------------------------------------- events


@dataclass(frozen=True)
class ItemReached:
    """NAV item ``seq`` was reached (MISSION_ITEM_REACHED); once per NAV item of a run."""

    seq: int


@dataclass(frozen=True)
class CurrentChanged:
    """The current item is now ``seq`` (send MISSION_CURRENT now)."""

    seq: int


@dataclass(frozen=True)
class MissionText:
    """A STATUSTEXT: ``severity`` is MAV_SEVERITY (4 warning, 6 info)."""

    severity: int
    text: str


@dataclass(frozen=True)
class MissionComplete:
    """The last item is done; the reference rests at the final posture from now on."""


MissionEvent = ItemReached | CurrentChanged | MissionText | MissionComplete


# ---------------------------------------------------------------------------------------------- plan

MIN_TURN_SPEED_MPS = 0.05  # slowest corner speed the path generator may choose (its default)
_SAME_POINT_M = 1e-3  # consecutive waypoints closer than this are one point


@dataclass(frozen=True)
class _Config:
    origin: Origin
    home_xy_m: tuple[float, float] | None
    limits: TrajectoryLimits
    corner_tolerance_m: float
    default_acceptance_m: float
    dt_s: float


@dataclass(frozen=True)
class _Target:
    """A point a drive segment passes: a NAV_WAYPOINT, or home for an RTL."""

    seq: int
    xy_m: tuple[float, float]
    acceptance_m: float
    cap_mps: float  # cruise cap of the leg arriving here
    after: tuple[MissionEvent, ...] = ()  # emitted right after ItemReached(seq): texts of the DO items that follow


@dataclass(frozen=True)
class _Scan:
    """The items of the next segment, read from ``items[index]`` on (no trajectory yet)."""

    before: tuple[MissionEvent, ...]  # texts of DO items before the first NAV item
    targets: tuple[_Target, ...]
    hold_s: float  # rest this long at the end (a waypoint's hold time)
    delay_seq: int | None  # the segment is this NAV_DELAY
    delay_s: float
    complete: bool  # the mission completes when the segment ends
    next_index: int
    cap_mps: float  # cruise cap after the segment


@dataclass(frozen=True)
class _Drive:
    trajectory: Trajectory
    t0_tick: int
    targets: tuple[_Target, ...]
    pass_times_s: tuple[float, ...]  # when the reference passes each target, from the segment's start
    reached: int  # targets[:reached] are reached
    later: tuple[_Target, ...]  # still to drive to with a new trajectory (corners that could not be cut)
    hold_s: float
    complete: bool


@dataclass(frozen=True)
class _Rest:
    posture: Posture
    until_tick: int | None  # the next segment begins at this tick; None: forever (mission complete)
    reached_seq: int | None = None  # a NAV_DELAY reached when the rest ends


@dataclass(frozen=True)
class MissionRun:
    """A mission being run. Read ``state`` (MISSION_STATE_ACTIVE/COMPLETE), ``current_seq`` and
    ``target_xy_m`` (world ENU [m]; None during a delay and after completion); the rest is the executor's."""

    items: tuple[MissionItem, ...]
    config: _Config
    state: int
    current_seq: int
    target_xy_m: tuple[float, float] | None
    segment: _Drive | _Rest
    next_index: int
    cap_mps: float
    rest_posture: Posture  # where the reference last came to rest
    pending: tuple[MissionEvent, ...] = field(default=())


def _ticks(duration_s: float, dt_s: float) -> int:
    """Whole ticks covering ``duration_s`` (the tiny slack absorbs float error in e.g. 0.3 / 0.1)."""
    return max(math.ceil(duration_s / dt_s - 1e-9), 0)


def _speed_change(item: MissionItem, cap_mps: float, limits: TrajectoryLimits) -> tuple[float, list[MissionEvent]]:
    speed = item.param2
    if _unset(speed) or speed == -1.0:
        return cap_mps, []
    if speed == -2.0:
        text = f"item {item.seq}: speed back to the default {limits.v_max_mps:g} m/s"
        return limits.v_max_mps, [MissionText(mavlink.MAV_SEVERITY_INFO, text)]
    if speed > limits.v_max_mps:
        text = f"item {item.seq}: speed {speed:g} m/s is above NAV_V_MAX: limited to {limits.v_max_mps:g} m/s"
        return limits.v_max_mps, [MissionText(mavlink.MAV_SEVERITY_WARNING, text)]
    return speed, [MissionText(mavlink.MAV_SEVERITY_INFO, f"item {item.seq}: speed {speed:g} m/s")]


def _acceptance_m(item: MissionItem, cfg: _Config) -> float:
    radius = item.param2
    # NaN and 0 mean "the vehicle's default" (a zero radius could only be met at the segment's end).
    return cfg.default_acceptance_m if _unset(radius) or radius <= 0.0 else radius


def _hold_s(item: MissionItem) -> float:
    return 0.0 if _unset(item.param1) else item.param1


def _home(item: MissionItem, cfg: _Config) -> tuple[float, float]:
    if cfg.home_xy_m is None:
        raise MissionPlanError(f"item {item.seq}: RETURN_TO_LAUNCH needs a home position, and there is none: set home")
    return cfg.home_xy_m


def _scan(items: Sequence[MissionItem], index: int, cap_mps: float, cfg: _Config) -> _Scan:
    """Read the items of the segment that begins at ``items[index]``."""
    before: list[MissionEvent] = []
    sink = before  # where DO items' texts go: before the first target, else after the last one
    targets: list[tuple[_Target, list[MissionEvent]]] = []

    def done(i: int, hold_s: float = 0.0, complete: bool = False) -> _Scan:
        frozen = tuple(replace(t, after=tuple(after)) for t, after in targets)
        return _Scan(tuple(before), frozen, hold_s, None, 0.0, complete, i, cap_mps)

    i = index
    while i < len(items):
        item = items[i]
        if item.command == DO_CHANGE_SPEED:
            cap_mps, texts = _speed_change(item, cap_mps, cfg.limits)
            sink.extend(texts)
        elif item.command == NAV_WAYPOINT:
            xy = item_position(item, cfg.origin, cfg.home_xy_m)
            sink = []
            targets.append((_Target(item.seq, xy, _acceptance_m(item, cfg), cap_mps), sink))
            if _hold_s(item) > 0.0:
                return done(i + 1, hold_s=_hold_s(item))
        elif item.command == NAV_DELAY:
            if targets:
                return done(i)  # stop at the last waypoint; the delay is the next segment
            return _Scan(tuple(before), (), 0.0, item.seq, item.param1, False, i + 1, cap_mps)
        elif item.command == NAV_RETURN_TO_LAUNCH:
            home = _home(item, cfg)
            if targets and math.dist(targets[-1][0].xy_m, home) < _SAME_POINT_M:
                sink.append(ItemReached(item.seq))  # the last waypoint is home: reached with it
            else:
                targets.append((_Target(item.seq, home, cfg.default_acceptance_m, cap_mps), []))
            return done(i + 1, complete=True)
        else:
            text = f"item {item.seq}: {command_name(item.command)} is not supported by this vehicle: skipped"
            sink.append(MissionText(mavlink.MAV_SEVERITY_WARNING, text))
        i += 1
    return done(i, complete=True)


def _trajectory(start: Posture, targets: Sequence[_Target], cfg: _Config) -> Trajectory:
    caps = [t.cap_mps for t in targets]
    return waypoint_trajectory(
        [(start.x_m, start.y_m), *(t.xy_m for t in targets)],
        cfg.limits,
        start_heading_rad=start.theta_rad,
        leg_speeds_mps=caps,
        corner_tolerance_m=cfg.corner_tolerance_m,
        min_turn_speed_mps=min(MIN_TURN_SPEED_MPS, *caps),
        dt_s=cfg.dt_s,
    )


def _pass_times_s(traj: Trajectory, start: Posture, targets: Sequence[_Target]) -> tuple[float, ...]:
    """When the reference passes each target: crosses the corner's bisector line (last target: the end).

    The cut turn is symmetric about the bisector, so this is the moment of closest approach.
    """
    pts = [np.array([start.x_m, start.y_m]), *(np.array(t.xy_m) for t in targets)]
    xy = traj.table[:, :2]
    times, k = [], 0
    for i in range(1, len(pts)):
        if i == len(pts) - 1:
            times.append(traj.duration_s)
            break
        u_in = (pts[i] - pts[i - 1]) / np.linalg.norm(pts[i] - pts[i - 1])
        u_out = (pts[i + 1] - pts[i]) / np.linalg.norm(pts[i + 1] - pts[i])
        ahead = np.nonzero((xy[k:] - pts[i]) @ (u_in + u_out) >= 0.0)[0]
        k = k + int(ahead[0]) if ahead.size else len(xy) - 1
        times.append(min(float(traj.times_s[k]), traj.duration_s))
    return tuple(times)


def _skip_coincident(targets: Sequence[_Target], xy_m: tuple[float, float]) -> int:
    """How many leading targets are already reached from ``xy_m`` (within their acceptance radius)."""
    n = 0
    while n < len(targets) and math.dist(targets[n].xy_m, xy_m) <= max(targets[n].acceptance_m, _SAME_POINT_M):
        n += 1
    return n


def _plan_error(err: TrajectoryError, start: Posture, targets: Sequence[_Target]) -> MissionPlanError:
    """The path generator's message with its waypoint numbers turned into item numbers."""
    labels = ["the start", *(f"item {t.seq}" for t in targets)]
    text = re.sub(r"\bwaypoint (\d+)", lambda m: labels[int(m.group(1))], str(err))
    return MissionPlanError(f"segment from ({start.x_m:.2f}, {start.y_m:.2f}): {text}")


def _check_plan(items: Sequence[MissionItem], index: int, pose: Posture, cfg: _Config) -> None:
    """Plan every segment from where the previous one ends, so that a bad mission fails before it moves."""
    cap, posture = cfg.limits.v_max_mps, pose
    while index < len(items):
        scan = _scan(items, index, cap, cfg)
        targets = scan.targets[_skip_coincident(scan.targets, (posture.x_m, posture.y_m)) :]
        for a, b in itertools.pairwise(targets):
            if math.dist(a.xy_m, b.xy_m) < _SAME_POINT_M:
                raise MissionPlanError(
                    f"items {a.seq} and {b.seq} are the same point ({a.xy_m[0]:.3f}, {a.xy_m[1]:.3f}) m: remove one "
                    "or give the first a hold time"
                )
        if targets:
            try:
                posture = _trajectory(posture, targets, cfg).end.posture
            except TrajectoryError as err:
                raise _plan_error(err, posture, targets) from None
        if scan.complete:
            return
        index, cap = scan.next_index, scan.cap_mps


def start_run(
    items: Sequence[MissionItem],
    first_seq: int,
    pose: Posture,
    home_xy_m: tuple[float, float] | None,
    origin: Origin,
    limits: TrajectoryLimits,
    corner_tolerance_m: float,
    default_acceptance_m: float,
    dt_s: float,
    tick: int,
) -> MissionRun:
    """Plan a run of ``items`` from the item with seq ``first_seq``, the robot at ``pose`` (world ENU) at ``tick``.

    Every segment is planned up front (from the end of the previous one) so that a mission that cannot be
    driven raises :class:`MissionPlanError` here, naming the item; each segment's trajectory is built again
    from the robot's actual pose when it begins. Missions start at the cruise cap ``limits.v_max_mps``.
    ``corner_tolerance_m`` and ``default_acceptance_m`` [m]: NAV_CORNER_TOL and NAV_ACC_RAD; ``dt_s`` the
    control period [s]. The first :func:`mission_step` reports ``CurrentChanged`` for the first item.
    """
    items = tuple(items)
    if not items:
        raise MissionPlanError("the mission is empty: upload one first")
    seqs = [item.seq for item in items]
    if first_seq not in seqs:
        raise MissionPlanError(f"no item {first_seq} in the mission (items {seqs[0]}..{seqs[-1]}): start from one")
    for item in items:
        try:
            validate_item(item, max(seqs) + 1)
        except MissionItemError as err:
            raise MissionPlanError(err.reason) from None
    cfg = _Config(origin, home_xy_m, limits, corner_tolerance_m, default_acceptance_m, dt_s)
    index = seqs.index(first_seq)
    _check_plan(items, index, pose, cfg)
    return MissionRun(
        items=items,
        config=cfg,
        state=MISSION_STATE_ACTIVE,
        current_seq=first_seq,
        target_xy_m=None,
        segment=_Rest(pose, tick),  # the first segment begins at the first step
        next_index=index,
        cap_mps=limits.v_max_mps,
        rest_posture=pose,
        pending=(CurrentChanged(first_seq),),
    )


# ---------------------------------------------------------------------------------------------- step


def mission_step(run: MissionRun, tick: int, pose: Posture) -> tuple[MissionRun, ReferenceSample, tuple]:
    """Advance ``run`` to ``tick`` with the robot's estimated ``pose`` (world ENU).

    Returns the new run, the reference for this tick and the events (:data:`MissionEvent`, in order).
    """
    events: list[MissionEvent] = list(run.pending)
    run = replace(run, pending=())
    # Each transition consumes an item or ends a segment, so this terminates; the bound is a guard.
    for _ in range(4 * len(run.items) + 8):
        run, changed = _advance(run, tick, pose, events)
        if not changed:
            break
    return run, _reference(run, tick), tuple(events)


def _reference(run: MissionRun, tick: int) -> ReferenceSample:
    seg = run.segment
    if isinstance(seg, _Drive):
        return seg.trajectory.sample((tick - seg.t0_tick) * run.config.dt_s)
    p = seg.posture
    return ReferenceSample(p.x_m, p.y_m, p.theta_rad, 0.0, 0.0, 0.0, 0.0)


def _advance(run: MissionRun, tick: int, pose: Posture, events: list) -> tuple[MissionRun, bool]:
    """One transition, if one is due at ``tick``: (run, whether something changed)."""
    seg = run.segment
    if isinstance(seg, _Rest):
        if seg.until_tick is None or tick < seg.until_tick:
            return run, False
        if seg.reached_seq is not None:
            events.append(ItemReached(seg.reached_seq))
        return _begin(run, tick, pose, events), True
    t_s = (tick - seg.t0_tick) * run.config.dt_s
    ended = t_s >= seg.trajectory.duration_s
    reached = seg.reached
    for j in range(len(seg.targets) - 1, seg.reached - 1, -1):
        # In order: a target qualifying means the robot is past the ones before it too.
        target = seg.targets[j]
        if ended or (t_s >= seg.pass_times_s[j] and math.dist(target.xy_m, pose[:2]) <= target.acceptance_m):
            reached = j + 1
            break
    for j in range(seg.reached, reached):
        run = _reach(run, seg.targets, j, events)
    run = replace(run, segment=replace(seg, reached=reached))
    if not ended:
        return run, reached != seg.reached
    run = replace(run, rest_posture=seg.trajectory.end.posture)
    if seg.later:
        return _start_drive(run, seg.later, seg.hold_s, seg.complete, tick, pose, events), True
    return _end_segment(run, seg.hold_s, seg.complete, tick, events), True


def _reach(run: MissionRun, targets: Sequence[_Target], j: int, events: list) -> MissionRun:
    events.append(ItemReached(targets[j].seq))
    events.extend(targets[j].after)
    if j + 1 < len(targets):
        return _set_current(run, targets[j + 1].seq, targets[j + 1].xy_m, events)
    return run


def _set_current(run: MissionRun, seq: int, target_xy_m: tuple[float, float] | None, events: list) -> MissionRun:
    if seq != run.current_seq:
        events.append(CurrentChanged(seq))
    return replace(run, current_seq=seq, target_xy_m=target_xy_m)


def _end_segment(run: MissionRun, hold_s: float, complete: bool, tick: int, events: list) -> MissionRun:
    if hold_s > 0.0:
        return replace(run, segment=_Rest(run.rest_posture, tick + _ticks(hold_s, run.config.dt_s)))
    if complete:
        events.append(MissionComplete())
        return replace(run, state=MISSION_STATE_COMPLETE, target_xy_m=None, segment=_Rest(run.rest_posture, None))
    return replace(run, segment=_Rest(run.rest_posture, tick))  # the next segment begins this tick


def _begin(run: MissionRun, tick: int, pose: Posture, events: list) -> MissionRun:
    """Begin the segment at ``run.next_index``, from ``pose``."""
    if run.next_index >= len(run.items):
        return _end_segment(run, 0.0, True, tick, events)
    scan = _scan(run.items, run.next_index, run.cap_mps, run.config)
    events.extend(scan.before)
    run = replace(run, next_index=scan.next_index, cap_mps=scan.cap_mps)
    if scan.delay_seq is not None:
        run = _set_current(run, scan.delay_seq, None, events)
        until = tick + _ticks(scan.delay_s, run.config.dt_s)
        return replace(run, segment=_Rest(run.rest_posture, until, scan.delay_seq))
    n_skip = _skip_coincident(scan.targets, (pose.x_m, pose.y_m))
    for j in range(n_skip):
        run = _set_current(run, scan.targets[j].seq, scan.targets[j].xy_m, events)
        run = _reach(run, scan.targets, j, events)
    if n_skip < len(scan.targets):
        return _start_drive(run, scan.targets[n_skip:], scan.hold_s, scan.complete, tick, pose, events)
    return _end_segment(run, scan.hold_s, scan.complete, tick, events)


def _start_drive(
    run: MissionRun,
    targets: tuple[_Target, ...],
    hold_s: float,
    complete: bool,
    tick: int,
    pose: Posture,
    events: list,
) -> MissionRun:
    """A drive through ``targets`` from ``pose``; if the corners cannot be cut from here (the robot is not
    where the plan expected), stop at the first target and go on from there."""
    cfg, later = run.config, ()
    try:
        traj = _trajectory(pose, targets, cfg)
    except TrajectoryError as err:
        text = f"{_plan_error(err, pose, targets)}: stopping at item {targets[0].seq} first"
        events.append(MissionText(mavlink.MAV_SEVERITY_WARNING, text))
        later, targets = targets[1:], targets[:1]
        # One leg from rest to rest always fits (the target is farther than _SAME_POINT_M: not skipped).
        traj = _trajectory(pose, targets, cfg)
    run = _set_current(run, targets[0].seq, targets[0].xy_m, events)
    drive = _Drive(traj, tick, targets, _pass_times_s(traj, pose, targets), 0, later, hold_s, complete)
    return replace(run, segment=drive)
