"""What the MAVLink services ask of a vehicle, and what a vehicle reports: the seam between links and robot.

The MAVLink shell (``firmware.common.mavlink``) knows nothing of wheels or pendulums: it asks the vehicle
questions through :class:`VehicleApi` and streams the :class:`VehicleStatus` the vehicle reports. A vehicle
(``firmware.wmr.vehicle`` for the wmr) implements it. Every call happens on the firmware's loop thread at a
tick boundary, so a request is applied between two control steps (docs/architecture.md, "Time") and the vehicle can
record it with that tick.

Frames: world ENU (x east, y north, theta CCW from east), SI units; ``protocol.geo`` converts to NED/WGS84.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

from pymavlink.dialects.v20 import common as mavlink

from protocol.modes import Mode

# MISSION_CURRENT.mission_state (the dialect's MISSION_STATE enum)
MISSION_STATE_UNKNOWN = mavlink.MISSION_STATE_UNKNOWN
MISSION_STATE_NO_MISSION = mavlink.MISSION_STATE_NO_MISSION
MISSION_STATE_NOT_STARTED = mavlink.MISSION_STATE_NOT_STARTED
MISSION_STATE_ACTIVE = mavlink.MISSION_STATE_ACTIVE
MISSION_STATE_PAUSED = mavlink.MISSION_STATE_PAUSED
MISSION_STATE_COMPLETE = mavlink.MISSION_STATE_COMPLETE


class VehicleStatus(NamedTuple):
    """A snapshot at the last tick, world frame ENU, SI units."""

    tick: int
    time_s: float  # tick x period: the vehicle's clock
    mode: Mode
    armed: bool
    failsafe: bool
    sensors_ok: bool  # encoders and gyro fresh and passing their E2E checks
    x_m: float
    y_m: float
    theta_rad: float  # CCW from east
    v_mps: float  # forward speed
    w_radps: float  # yaw rate, CCW positive
    ref_x_m: float  # the reference the tracker follows now
    ref_y_m: float
    ref_theta_rad: float
    x_ec_m: float  # posture error in the robot's frame, paper 1 eq. (3)
    y_ec_m: float
    theta_ec_rad: float
    v_e_mps: float
    w_e_radps: float
    tau_r_nm: float  # wheel torques commanded, positive driving forward
    tau_l_nm: float
    torque_limit_nm: float
    home_x_m: float | None  # None: no home yet
    home_y_m: float | None
    mission_seq: int  # current mission item (0 when none)
    mission_total: int
    mission_state: int  # MISSION_STATE_*
    target_x_m: float | None = None  # the waypoint the robot drives to now, if any
    target_y_m: float | None = None
    calibrating: bool = False  # the gyro's bias is still being learnt (the standstill after boot)


@dataclass(frozen=True)
class VehicleEvent:
    """Something the vehicle wants ground stations to know.

    ``kind``: ``"text"`` (a STATUSTEXT with ``severity``, MAV_SEVERITY), ``"item_reached"`` (``seq``),
    ``"mission_current"`` (``seq``: the current item changed), ``"mode"`` (the mode or the system
    state, e.g. calibrating, changed: send a HEARTBEAT now), ``"params"`` (the vehicle changed parameters
    itself: ``names``).
    """

    kind: str
    text: str = ""
    severity: int = mavlink.MAV_SEVERITY_INFO
    seq: int = 0
    names: tuple[str, ...] = field(default_factory=tuple)


class VehicleApi(Protocol):
    vehicle: str  # "wmr" or "stepper": selects the parameter and mode tables' rows

    def status(self) -> VehicleStatus: ...

    def arm(self, force: bool) -> str | None:
        """Arm; None on success, else the reason ("PreArm: ..."). ``force`` skips the pre-arm checks."""

    def disarm(self, force: bool) -> str | None: ...

    def set_mode(self, mode: Mode) -> str | None:
        """Enter ``mode`` (already decoded from the mode table); None or the reason it was refused."""

    def mission_start(self, first_seq: int, last_seq: int | None) -> str | None:
        """MAV_CMD_MISSION_START: run the stored mission from ``first_seq`` (Mission mode)."""

    def set_mission_current(self, seq: int) -> str | None: ...

    def set_home(self, x_m: float | None, y_m: float | None) -> str | None:
        """Home at (x, y), or at the current position when both are None."""

    def mission_replaced(self, items: Sequence) -> None:
        """A new mission was stored (after a complete, valid upload or a clear: ``items`` may be empty)."""

    def params_changed(self, values: dict[str, float]) -> None:
        """The parameters in force now (all of them, float32 values): apply at this tick boundary."""

    def drain_events(self) -> list[VehicleEvent]: ...

    # Optional: a vehicle with commands of its own lists them in ``commands`` (MAV_CMD numbers) and answers
    # them in ``command(command, params) -> str | None`` (None: accepted; else the reason it refused). The
    # stepper's step traverse (protocol.stepper_commands) is one.
