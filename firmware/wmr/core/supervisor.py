"""The wmr's supervisor: arming, the vehicle modes of ``protocol.modes`` and the reference each mode tracks.

Pure and tick-driven, like the rest of the core: requests (arm, a mode, a mission start) arrive at a tick
boundary as function calls and return the new state and, when refused, the reason; every tick
:func:`reference_for_tick` gives the tracker its reference. The supervisor asks modes questions
(``allows_arming``, ``requires_mission``) instead of switching on their names where it can.

- **Hold**: a rest reference at the posture the robot had on entering Hold (or on arming).
- **Mission**: the stored mission from its current item (``firmware.common.core.mission_run``: a continuous
  reference through the waypoints); when it completes, or its start check fails after the request was
  accepted (a long mission is checked over several ticks), the vehicle enters Hold where it stopped.
- **Return**: a straight run to home, then Hold.
- **Scenario**: the built-in trajectory given at launch; the tracker's scenario step drives it, the
  supervisor only keeps it armed.
- **Failsafe**: entered by the vehicle on a sensor fault; disarmed, latched.

Disarmed, the tracker still estimates but commands zero torque with the driver disabled.
World frame ENU (x east, y north, theta CCW from east); SI units.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

from pymavlink.dialects.v20 import common as mavlink

from firmware.common.core import mission as missions
from firmware.common.core import mission_run
from firmware.common.core.tracking_error import Posture
from firmware.common.core.trajectory import ReferenceSample, TrajectoryError, TrajectoryLimits
from firmware.common.core.vehicle_api import (
    MISSION_STATE_ACTIVE,
    MISSION_STATE_COMPLETE,
    MISSION_STATE_NO_MISSION,
    MISSION_STATE_NOT_STARTED,
    MISSION_STATE_PAUSED,
)
from protocol import modes
from protocol.geo import Origin
from protocol.modes import Mode

REST_SPEED_MPS = 0.02  # the robot counts as at rest below these (arming, entering a mission)
REST_RATE_RADPS = 0.05
SEVERITY_WARNING, SEVERITY_NOTICE, SEVERITY_INFO = (
    mavlink.MAV_SEVERITY_WARNING,
    mavlink.MAV_SEVERITY_NOTICE,
    mavlink.MAV_SEVERITY_INFO,
)


@dataclass(frozen=True)
class NavSettings:
    """What missions and Return are planned with (parameters NAV_* and ORIG_*).

    ``max_dist_m`` (NAV_MAX_DIST): the farthest a mission item may be from home, and home from the robot.
    """

    limits: TrajectoryLimits = field(default_factory=TrajectoryLimits)
    corner_tolerance_m: float = 0.1
    default_acceptance_m: float = 0.2
    origin: Origin = field(default_factory=lambda: Origin(47.397742, 8.545594, 488.0))
    max_dist_m: float = 1000.0


class TickContext(NamedTuple):
    """What the supervisor may look at, at the tick boundary where a request is applied."""

    tick: int
    pose: Posture  # the estimate
    v_mps: float
    w_radps: float
    sensors_ok: bool
    bias_ready: bool  # the gyro bias has been learnt (the standstill after boot has passed)
    dt_s: float


class Supervisor(NamedTuple):
    mode: Mode
    armed: bool
    hold: Posture  # the rest posture Hold tracks
    home_xy_m: tuple[float, float] | None
    items: tuple = ()  # the stored mission (firmware.common.core.mission.MissionItem)
    current_seq: int = 0
    run: object | None = None  # firmware.common.core.mission_run.MissionRun of Mission or Return
    mission_state: int = MISSION_STATE_NO_MISSION


class Event(NamedTuple):
    """``kind``: "text" (severity, text), "item_reached" / "mission_current" (seq), "mode" (text)."""

    kind: str
    text: str = ""
    severity: int = SEVERITY_INFO
    seq: int = 0


def initial_supervisor(pose: Posture, *, scenario: bool) -> Supervisor:
    """Boot: in Scenario mode armed (the launch asked for it), otherwise disarmed in Hold.

    Home is where the robot boots (its known start pose), so that ground stations have a home from the
    first heartbeat on; DO_SET_HOME moves it.
    """
    mode = modes.SCENARIO if scenario else modes.HOLD
    return Supervisor(mode, scenario, pose, (pose.x_m, pose.y_m))


def _rest(pose: Posture) -> ReferenceSample:
    return ReferenceSample(pose.x_m, pose.y_m, pose.theta_rad, 0.0, 0.0, 0.0, 0.0)


def _at_rest(ctx: TickContext) -> bool:
    return abs(ctx.v_mps) < REST_SPEED_MPS and abs(ctx.w_radps) < REST_RATE_RADPS


def prearm_failure(sup: Supervisor, ctx: TickContext) -> str | None:
    """The first pre-arm check that fails, as ground stations show it ("PreArm: ..."), or None."""
    if sup.mode is modes.FAILSAFE:
        return "PreArm: in Failsafe (sensor frames were lost); restart the firmware"
    if not ctx.sensors_ok:
        return "PreArm: encoder or gyro frames missing or failing their checks"
    if not ctx.bias_ready:
        return "PreArm: gyro bias not learnt yet, wait for the standstill after boot"
    if not sup.mode.allows_arming:
        return f"PreArm: mode {sup.mode.name} does not allow arming; choose Hold or Mission"
    if sup.mode.requires_mission and not _has_nav_item(sup.items):
        return "PreArm: no mission stored; upload one first"
    if not _at_rest(ctx):
        return f"PreArm: robot is moving ({ctx.v_mps:.2f} m/s, {ctx.w_radps:.2f} rad/s)"
    return None


def _has_nav_item(items: Sequence) -> bool:
    return any(_is_nav_command(item.command) for item in items)


def _is_nav_command(command: int) -> bool:
    """MAV_CMD_NAV_* (16..95): the items that move the robot."""
    return 16 <= command <= 95


def _return_item():
    """A one-item mission for Return: MAV_CMD_NAV_RETURN_TO_LAUNCH in MAV_FRAME_MISSION."""
    nan = math.nan
    return missions.MissionItem(
        seq=0, frame=2, command=20, current=1, autocontinue=1,
        param1=nan, param2=nan, param3=nan, param4=nan, x=0, y=0, z=0.0, mission_type=0,
    )  # fmt: skip


def request_arm(sup: Supervisor, ctx: TickContext, nav: NavSettings, *, force: bool) -> tuple[Supervisor, str | None]:
    if sup.armed:
        return sup, None
    failure = None if force else prearm_failure(sup, ctx)
    if failure is not None:
        return sup, failure
    if sup.mode is modes.FAILSAFE:
        return sup, "Arm: in Failsafe; restart the firmware"
    sup = sup._replace(armed=True, hold=ctx.pose)
    if sup.home_xy_m is None:
        sup = sup._replace(home_xy_m=(ctx.pose.x_m, ctx.pose.y_m))
    if sup.mode is modes.MISSION:
        sup, reason, _ = _start_mission(sup, sup.current_seq, ctx, nav)
        if reason is not None:
            return sup._replace(armed=False), reason
    return sup, None


def request_disarm(sup: Supervisor, ctx: TickContext) -> tuple[Supervisor, str | None]:
    run_state = MISSION_STATE_PAUSED if sup.mission_state == MISSION_STATE_ACTIVE else sup.mission_state
    return sup._replace(armed=False, hold=ctx.pose, mission_state=run_state, run=None), None


def request_mode(
    sup: Supervisor, mode: Mode, ctx: TickContext, nav: NavSettings
) -> tuple[Supervisor, str | None, tuple[Event, ...]]:
    """Enter ``mode``; the reason when refused (the state then is unchanged)."""
    if sup.mode is modes.FAILSAFE:
        return sup, "in Failsafe (sensor frames were lost): restart the firmware", ()
    if mode is sup.mode and mode is not modes.HOLD:
        return sup, None, ()
    if mode.requires_mission and not _has_nav_item(sup.items):
        return sup, f"mode {mode.name} needs a mission: upload one first", ()
    if mode.requires_home and sup.home_xy_m is None:
        return sup, f"mode {mode.name} needs a home position: arm once or set home", ()
    if not sup.armed and not mode.allows_arming and mode is not modes.RETURN:
        return sup, f"mode {mode.name} cannot be entered now", ()
    events = (Event("mode", f"mode {sup.mode.name} -> {mode.name}"),)
    if mode is modes.HOLD:
        paused = MISSION_STATE_PAUSED if sup.mission_state == MISSION_STATE_ACTIVE else sup.mission_state
        return sup._replace(mode=mode, hold=ctx.pose, run=None, mission_state=paused), None, events
    if mode is modes.MISSION:
        if not sup.armed:  # selected before arming: the mission starts when armed
            return sup._replace(mode=mode, hold=ctx.pose, run=None), None, events
        new, reason, more = _start_mission(sup._replace(mode=mode), sup.current_seq, ctx, nav)
        return (sup, reason, ()) if reason is not None else (new, None, events + more)
    if mode is modes.RETURN:
        if not sup.armed:
            return sup, "mode Return needs the robot armed", ()
        home = sup.home_xy_m
        assert home is not None
        if math.hypot(home[0] - ctx.pose.x_m, home[1] - ctx.pose.y_m) < nav.default_acceptance_m:
            return sup._replace(mode=modes.HOLD, hold=ctx.pose, run=None), None, (
                Event("mode", "already at home: Hold"),
            )  # fmt: skip
        rtl = (_return_item(),)
        try:
            run = _plan(rtl, 0, ctx, sup.home_xy_m, nav)
        except (missions.MissionPlanError, TrajectoryError) as error:
            return sup, f"Return: {error}", ()
        return sup._replace(mode=mode, run=run), None, events
    return sup, f"mode {mode.name} cannot be selected", ()


def _plan(items: Sequence, first_seq: int, ctx: TickContext, home: tuple[float, float] | None, nav: NavSettings):
    return mission_run.start_run(
        items,
        first_seq,
        ctx.pose,
        home,
        nav.origin,
        nav.limits,
        nav.corner_tolerance_m,
        nav.default_acceptance_m,
        ctx.dt_s,
        ctx.tick,
        nav.max_dist_m,
    )


def _start_mission(
    sup: Supervisor, first_seq: int, ctx: TickContext, nav: NavSettings
) -> tuple[Supervisor, str | None, tuple[Event, ...]]:
    if not _at_rest(ctx):
        return sup, "mission start needs the robot at rest", ()
    if not 0 <= first_seq < len(sup.items):
        first_seq = 0
    try:
        run = _plan(sup.items, first_seq, ctx, sup.home_xy_m, nav)
    except (missions.MissionPlanError, TrajectoryError) as error:
        return sup, f"mission cannot start: {error}", ()
    sup = sup._replace(run=run, current_seq=run.current_seq, mission_state=MISSION_STATE_ACTIVE)
    return sup, None, (Event("mission_current", seq=run.current_seq),)


def request_mission_start(
    sup: Supervisor, first_seq: int, ctx: TickContext, nav: NavSettings
) -> tuple[Supervisor, str | None, tuple[Event, ...]]:
    """MAV_CMD_MISSION_START: Mission mode from ``first_seq`` (armed: now; disarmed: when armed)."""
    if not _has_nav_item(sup.items):
        return sup, "no mission stored: upload one first", ()
    if not 0 <= first_seq < len(sup.items):
        return sup, f"mission has no item {first_seq} (it has {len(sup.items)})", ()
    if sup.mode is modes.FAILSAFE:
        return sup, "in Failsafe (sensor frames were lost): restart the firmware", ()
    events = (Event("mode", f"mode {sup.mode.name} -> Mission"),) if sup.mode is not modes.MISSION else ()
    sup = sup._replace(mode=modes.MISSION, current_seq=first_seq)
    if not sup.armed:
        return sup._replace(mission_state=MISSION_STATE_NOT_STARTED, run=None), None, events
    new, reason, more = _start_mission(sup, first_seq, ctx, nav)
    return (sup, reason, ()) if reason is not None else (new, None, events + more)


def set_current(sup: Supervisor, seq: int, ctx: TickContext, nav: NavSettings) -> tuple[Supervisor, str | None]:
    if not 0 <= seq < max(1, len(sup.items)):
        return sup, f"mission has no item {seq} (it has {len(sup.items)})"
    if sup.run is not None and sup.mode is modes.MISSION:  # restart the run from that item, from here
        new, reason, _ = _start_mission(sup._replace(current_seq=seq), seq, ctx, nav)
        return (sup, reason) if reason is not None else (new, None)
    return sup._replace(current_seq=seq), None


def replace_mission(sup: Supervisor, items: Sequence) -> tuple[Supervisor, tuple[Event, ...]]:
    """A new mission was stored. A running one stops (Hold where it is), as a changed plan must not be
    half-followed; the new mission starts from item 0."""
    state = MISSION_STATE_NOT_STARTED if items else MISSION_STATE_NO_MISSION
    events: tuple[Event, ...] = ()
    if sup.run is not None and sup.mode is modes.MISSION:
        events = (Event("text", "mission replaced while running: Hold", SEVERITY_WARNING),)
        sup = sup._replace(mode=modes.HOLD, run=None)
    return sup._replace(items=tuple(items), current_seq=0, mission_state=state), events


def set_home(
    sup: Supervisor, xy_m: tuple[float, float], ctx: TickContext, nav: NavSettings
) -> tuple[Supervisor, str | None]:
    """Home at ``xy_m`` (world ENU [m]); refused when not finite or farther than NAV_MAX_DIST from the robot
    (as ArduPilot refuses a home far from its origin): missions relative to home and Return stay near."""
    x_m, y_m = xy_m
    if not (math.isfinite(x_m) and math.isfinite(y_m)):
        return sup, "DO_SET_HOME: home must be finite"
    distance = math.hypot(x_m - ctx.pose.x_m, y_m - ctx.pose.y_m)
    if distance > nav.max_dist_m:
        return sup, (
            f"DO_SET_HOME refused: home would be {missions.distance_text(distance)} from the robot, beyond "
            f"NAV_MAX_DIST {nav.max_dist_m:g} m"
        )
    return sup._replace(home_xy_m=(x_m, y_m)), None


def enter_failsafe(sup: Supervisor) -> Supervisor:
    paused = MISSION_STATE_PAUSED if sup.mission_state == MISSION_STATE_ACTIVE else sup.mission_state
    return sup._replace(mode=modes.FAILSAFE, armed=False, run=None, mission_state=paused)


def reference_for_tick(
    sup: Supervisor, tick: int, pose: Posture
) -> tuple[Supervisor, ReferenceSample, tuple[Event, ...]]:
    """The reference of this tick (Hold, Mission, Return; Scenario is driven by the scenario step)."""
    if sup.run is None or not sup.armed:
        return sup, _rest(sup.hold), ()
    run, reference, run_events = mission_run.mission_step(sup.run, tick, pose)
    events: list[Event] = []
    is_return = sup.mode is modes.RETURN
    for event in run_events:
        if isinstance(event, mission_run.ItemReached) and not is_return:
            events.append(Event("item_reached", seq=event.seq))
        elif isinstance(event, mission_run.CurrentChanged) and not is_return:
            events.append(Event("mission_current", seq=event.seq))
        elif isinstance(event, mission_run.MissionText):
            events.append(Event("text", event.text, event.severity))
        elif isinstance(event, mission_run.MissionFailed):
            return _failed(sup, reference, event.reason, tuple(events), is_return)
    sup = sup._replace(run=run, current_seq=sup.current_seq if is_return else run.current_seq)
    if run.state == MISSION_STATE_COMPLETE:
        stop = reference.posture
        if is_return:
            events.append(Event("text", "Return: at home", SEVERITY_NOTICE))
        else:
            events.append(Event("text", "mission complete", SEVERITY_NOTICE))
            sup = sup._replace(mission_state=MISSION_STATE_COMPLETE)
        events.append(Event("mode", f"mode {sup.mode.name} -> Hold"))
        sup = sup._replace(mode=modes.HOLD, hold=stop, run=None)
    return sup, reference, tuple(events)


def _failed(
    sup: Supervisor, reference: ReferenceSample, reason: str, events: tuple[Event, ...], is_return: bool
) -> tuple[Supervisor, ReferenceSample, tuple[Event, ...]]:
    """The run ended without completing (its check failed): Hold where the reference rests."""
    text = f"Return: {reason}" if is_return else f"mission cannot start: {reason}"
    state = sup.mission_state if is_return else MISSION_STATE_NOT_STARTED
    failed = sup._replace(mode=modes.HOLD, hold=reference.posture, run=None, mission_state=state)
    more = (Event("text", text, SEVERITY_WARNING), Event("mode", f"mode {sup.mode.name} -> Hold"))
    return failed, reference, events + more
