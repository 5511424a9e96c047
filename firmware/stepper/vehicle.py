"""The stepper as the MAVLink services see it (firmware.common.core.vehicle_api.VehicleApi), and its traverse command.

What a ground station can do with the stepper today: arm and disarm it, see it (HEARTBEAT custom_mode
from protocol.modes: Hold at rest, FourWheel / SwingUp / TwoWheel / Landing while it passes a step: the
mode-transfer supervisor's mode (firmware.stepper.core.modes), Safe once it is in SAFE; position along
its path; STATUSTEXT for every mode transition, refusal and traverse event), abort it at any time with
``MAV_CMD_DO_SET_MODE`` Safe (the supervisor's ABORT: the traverse ends, a robot on two wheels comes down
onto four, then it is held) and leave Safe with DO_SET_MODE Hold (the supervisor's RESET: refused with
the reason unless four wheels are down, at rest, sensors healthy), and
command a step traverse with ``MAV_CMD_USER_1`` (protocol.stepper_commands), directly or as a mission item:
MISSION_START runs the first STEP_TRAVERSE item from the start item on (other items are stored and
skipped: the stepper drives only straight ahead to its step), with MISSION_CURRENT ACTIVE while it runs,
MISSION_ITEM_REACHED and COMPLETE once all four wheels are on top; SAFE during a mission sets it back to
NOT_STARTED. As on the wmr, a home farther than NAV_MAX_DIST from the robot is refused, and so is an upload
with a waypoint that far from home or a STEP_TRAVERSE whose step is beyond the traverse's 20 m.

Disarmed, every motor is off (the pantograph at its centre needs no holding torque on four wheels);
armed, the firmware holds the shear and the wheels coast until a traverse is commanded. Requests are
applied at tick boundaries (the MAVLink services call in between two control steps).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from pymavlink.dialects.v20 import common as mavlink

from firmware.common.core.mission import MissionItem, MissionItemError, check_item_limits, distance_text
from firmware.common.core.vehicle_api import (
    MISSION_STATE_ACTIVE,
    MISSION_STATE_COMPLETE,
    MISSION_STATE_NO_MISSION,
    MISSION_STATE_NOT_STARTED,
    VehicleEvent,
    VehicleStatus,
)
from firmware.common.failsafe_timing import with_failsafe_params
from firmware.stepper.core import controller as ctl
from firmware.stepper.core.modes import StepperMode
from firmware.stepper.core.params import NOMINAL
from firmware.stepper.node import StepperFirmwareNode
from protocol import params
from protocol.geo import Origin
from protocol.modes import HOLD, STEPPER_SAFE, Mode, mode_by_name
from protocol.stepper_commands import MAV_CMD_STEP_TRAVERSE, decode_step_traverse

MAV_SEVERITY_WARNING, MAV_SEVERITY_INFO = mavlink.MAV_SEVERITY_WARNING, mavlink.MAV_SEVERITY_INFO

_RUNNING_MODES = {
    StepperMode.FOUR_WHEEL: mode_by_name("FourWheel"),
    StepperMode.SWING_UP: mode_by_name("SwingUp"),
    StepperMode.TWO_WHEEL: mode_by_name("TwoWheel"),
    StepperMode.LANDING: mode_by_name("Landing"),
}


class StepperVehicle:
    vehicle = "stepper"
    commands = (MAV_CMD_STEP_TRAVERSE,)

    def __init__(self, node: StepperFirmwareNode) -> None:
        self.node = node
        node.armed = False  # a ground station's robot boots disarmed
        self._events: list[VehicleEvent] = []
        self._events_seen = 0
        self._last_mode: Mode = HOLD
        self._bias_ready = False  # as the last HEARTBEAT said it (MAV_STATE_CALIBRATING until learnt)
        self._home = (0.0, 0.0)
        self._last_x: tuple[int, float] | None = None
        self._mission: list = []
        self._mission_seq = 0
        self._mission_state = MISSION_STATE_NO_MISSION
        self._max_dist_m = params.spec("NAV_MAX_DIST").default
        self._origin = Origin(*(params.spec(name).default for name in ("ORIG_LAT", "ORIG_LON", "ORIG_ALT")))

    # -- what the robot is doing ---------------------------------------------------------------------

    @property
    def traversing(self) -> bool:
        """A traverse is running, or SAFE's descent onto four wheels (both balance on two wheels)."""
        state = self.node.state
        traverse = state.traverse
        return (traverse is not None and not traverse.on_top_held) or state.descent is not None

    def mode(self) -> Mode:
        state = self.node.state
        if state.safe:
            return STEPPER_SAFE
        if self.traversing:
            return _RUNNING_MODES.get(state.mode, _RUNNING_MODES[StepperMode.FOUR_WHEEL])
        return HOLD

    def status(self) -> VehicleStatus:
        node = self.node
        t = node.telemetry[-1] if node.telemetry else None
        tick = t.tick if t is not None else 0
        # Distance travelled along the path from the boot position (x east: the robot heads east), from the
        # rear axle's odometry; the stepper moves in its sagittal plane only (y = 0, heading 0).
        x = t.rear_x_m if t is not None else 0.0
        v = 0.0
        if self._last_x is not None and tick > self._last_x[0]:
            v = (x - self._last_x[1]) / ((tick - self._last_x[0]) * node.timing.period_s)
        self._last_x = (tick, x)
        return VehicleStatus(
            tick=tick,
            time_s=tick * node.timing.period_s,
            mode=self.mode(),
            armed=node.armed,
            failsafe=node.state.safe,
            sensors_ok=_sensors_ok(node),
            x_m=x,
            y_m=0.0,
            theta_rad=0.0,
            v_mps=v,
            w_radps=0.0,
            ref_x_m=x,
            ref_y_m=0.0,
            ref_theta_rad=0.0,
            x_ec_m=0.0,
            y_ec_m=0.0,
            theta_ec_rad=0.0,
            v_e_mps=0.0,
            w_e_radps=0.0,
            tau_r_nm=t.front_nm if t is not None else 0.0,  # the services' two wheel outputs: front, rear
            tau_l_nm=t.rear_nm if t is not None else 0.0,
            torque_limit_nm=NOMINAL.wheel_peak_torque_nm,
            home_x_m=self._home[0],
            home_y_m=self._home[1],
            mission_seq=self._mission_seq,
            mission_total=len(self._mission),
            mission_state=self._mission_state,
            calibrating=not ctl.gyro_bias_ready(node.state),
        )

    # -- requests ------------------------------------------------------------------------------------

    def arm(self, force: bool) -> str | None:
        node = self.node
        if node.armed:
            return None
        if node.state.safe and not force:
            return f"PreArm: the robot is in Safe ({node.state.safe_reason}); select Hold to reset it first"
        if not node.telemetry and not force:
            return "PreArm: no sensor frames from the plant yet"
        node.armed = True
        self._record("arm", (force,))
        return None

    def disarm(self, force: bool) -> str | None:
        if self.traversing and not force:
            return "disarm refused while passing a step: it would drop the robot (force to disarm anyway)"
        self.node.armed = False
        self._record("disarm", (force,))
        return None

    def set_mode(self, mode: Mode) -> str | None:
        """Safe: the supervisor's ABORT (always accepted). Hold: at rest, nothing to do; in Safe, the
        supervisor's RESET, refused with its guard's reason; while passing a step, refused."""
        node = self.node
        if mode is STEPPER_SAFE:
            if not node.state.safe:
                node.request_abort()  # the node records it with the tick it applies at
            return None
        if mode is HOLD and node.state.safe:
            refusal = node.request_reset()
            if refusal is not None:
                return f"Hold refused: {refusal}"
            return None
        if mode is HOLD and not self.traversing:
            return None
        if mode is HOLD:
            return "Hold refused while passing a step: the traverse ends in Hold on top (select Safe to abort)"
        return f"mode {mode.name} is not one the stepper can be put in: Hold, or Safe to abort"

    def mission_start(self, first_seq: int, last_seq: int | None) -> str | None:
        last = len(self._mission) - 1 if last_seq is None else min(last_seq, len(self._mission) - 1)
        seq = next((i for i in range(first_seq, last + 1) if self._mission[i].command == MAV_CMD_STEP_TRAVERSE), None)
        if seq is None:
            return f"no STEP_TRAVERSE item ({MAV_CMD_STEP_TRAVERSE}) in the stored mission from item {first_seq} on"
        item = self._mission[seq]
        reason = self.command(MAV_CMD_STEP_TRAVERSE, (item.param1, item.param2))
        if reason is None:
            self._mission_seq, self._mission_state = seq, MISSION_STATE_ACTIVE
            self._events.append(VehicleEvent("mission_current", seq=seq))
        return reason

    def set_mission_current(self, seq: int) -> str | None:
        if self.traversing:
            return "the current item cannot change while passing a step"
        if not 0 <= seq < len(self._mission):
            return f"item {seq} is not in the stored mission of {len(self._mission)} items"
        self._mission_seq = seq
        self._events.append(VehicleEvent("mission_current", seq=seq))
        return None

    def set_home(self, x_m: float | None, y_m: float | None) -> str | None:
        """Home here, or at (x, y) if that is within NAV_MAX_DIST of the robot (as the wmr's)."""
        status = self.status()
        if x_m is None or y_m is None:
            self._home = (status.x_m, 0.0)
            return None
        if not (math.isfinite(x_m) and math.isfinite(y_m)):
            return "DO_SET_HOME: home must be finite"
        distance = math.hypot(x_m - status.x_m, y_m - status.y_m)
        if distance > self._max_dist_m:
            return (
                f"DO_SET_HOME refused: home would be {distance_text(distance)} from the robot, beyond NAV_MAX_DIST "
                f"{self._max_dist_m:g} m"
            )
        self._home = (x_m, y_m)
        return None

    def check_mission_item(self, item: MissionItem) -> None:
        """For the mission upload: raise MissionItemError for a waypoint beyond NAV_MAX_DIST from home, or a
        STEP_TRAVERSE whose step is farther ahead than a traverse may start (the controller's bound)."""
        if item.command == MAV_CMD_STEP_TRAVERSE and item.param1 > ctl.MAX_FACE_AHEAD_M:
            raise MissionItemError(
                mavlink.MAV_MISSION_INVALID_PARAM1,
                f"item {item.seq}: STEP_TRAVERSE step face {item.param1:g} m ahead: at most "
                f"{ctl.MAX_FACE_AHEAD_M:g} m (the step ahead)",
            )
        check_item_limits(item, self._origin, self._home, self._home, self._max_dist_m)

    def mission_replaced(self, items: Sequence) -> None:
        self._mission = list(items)
        self._mission_seq = 0
        self._mission_state = MISSION_STATE_NOT_STARTED if items else MISSION_STATE_NO_MISSION

    def params_changed(self, values: dict[str, float]) -> None:
        """The failsafe timing (FS_*) into the node, NAV_MAX_DIST and the ORIG_* origin for the limits on home
        and mission items. The balancer's and the traverse's constants are the firmware's own (firmware.stepper.core),
        not parameters."""
        self._record("params_changed", (tuple(sorted(values.items())),))  # one argument: the name-value pairs
        self.node.timing_changed(with_failsafe_params(self.node.timing, values))
        self._max_dist_m = values.get("NAV_MAX_DIST", self._max_dist_m)
        if all(name in values for name in ("ORIG_LAT", "ORIG_LON", "ORIG_ALT")):
            self._origin = Origin(values["ORIG_LAT"], values["ORIG_LON"], values["ORIG_ALT"])

    def command(self, command: int, params: Sequence[float]) -> str | None:
        """A vehicle-specific command (one of :attr:`commands`): None when accepted, else the reason."""
        if command != MAV_CMD_STEP_TRAVERSE:
            return f"command {command} is not the stepper's"
        try:
            args = decode_step_traverse(params[0], params[1])
        except ValueError as error:
            return str(error)
        if not self.node.armed:
            return "STEP_TRAVERSE refused: arm the robot first"
        refusal = self.node.request_traverse(ctl.TraverseRequest(args.face_ahead_m, args.height_m))
        if refusal is not None:
            return f"STEP_TRAVERSE refused: {refusal}"
        return None  # the node records the request with the tick it applies at

    def drain_events(self) -> list[VehicleEvent]:
        events = self.node.events
        for text in events[self._events_seen :]:
            severity = MAV_SEVERITY_WARNING if "refused" in text or "SAFE" in text else MAV_SEVERITY_INFO
            self._events.append(VehicleEvent("text", f"stepper: {text}", severity))
        self._events_seen = len(events)
        traverse = self.node.state.traverse
        if self._mission_state == MISSION_STATE_ACTIVE and self.node.state.safe:
            self._mission_state = MISSION_STATE_NOT_STARTED  # aborted: the stored mission may start again
            self._events.append(VehicleEvent("mission_current", seq=self._mission_seq))
        if self._mission_state == MISSION_STATE_ACTIVE and traverse is not None and traverse.on_top_held:
            self._mission_state = MISSION_STATE_COMPLETE
            self._events.append(VehicleEvent("item_reached", seq=self._mission_seq))
            self._events.append(VehicleEvent("mission_current", seq=self._mission_seq))
        mode = self.mode()
        bias_ready = ctl.gyro_bias_ready(self.node.state)
        if bias_ready and not self._bias_ready:
            self._events.append(VehicleEvent("text", "stepper: gyro bias learnt, ready to traverse", MAV_SEVERITY_INFO))
        if mode is not self._last_mode or bias_ready != self._bias_ready:
            self._last_mode, self._bias_ready = mode, bias_ready
            self._events.append(VehicleEvent("mode"))  # a HEARTBEAT now (its mode or MAV_STATE changed)
        out, self._events = self._events, []
        return out

    def _record(self, name: str, args: tuple) -> None:
        self.node.inputs.append((self.node.last_tick, name, args))


def _sensors_ok(node: StepperFirmwareNode) -> bool:
    """The supervisor's last view: the sensor frames fresh and valid (SAFE for another reason keeps them so)."""
    last = node.state.last_mode_inputs
    return node.state.safe_reason != "sensor frames lost" and (last is None or last.sensors_ok)
