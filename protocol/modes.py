"""The vehicle modes: one table for both robots, the single source of HEARTBEAT.custom_mode.

Numbers use PX4's custom_mode layout, ``custom_mode = main_mode << 16 | sub_mode << 24``, because MAVSDK
decodes every GENERIC autopilot's custom_mode that way and cannot be configured otherwise (docs/mavlink.md,
"Modes"): MAVSDK then shows Hold, Mission and Return by
their own names. MAVProxy learns the names from the pymavlink custom mode map that
``vsbot gcs mode-map --install`` writes (:func:`pymavlink_mode_map`); QGroundControl from AVAILABLE_MODES.

Numbers and names are never reused: a retired mode stays in :data:`MODES` with ``retired=True``.

A mode is asked questions (``allows_arming``, ``requires_mission``) instead of being switched on, as
ArduPilot's Rover modes are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

PX4_MAIN_MANUAL, PX4_MAIN_AUTO = 1, 4
PX4_SUB_AUTO_LOITER, PX4_SUB_AUTO_MISSION, PX4_SUB_AUTO_RTL = 3, 4, 5
# vsbot's own main modes start at 8, above every PX4 main mode (PX4 uses 1..7), so no tool mistakes them.
VSBOT_MAIN_SCENARIO, VSBOT_MAIN_FAILSAFE = 8, 9
# The stepper's running control modes during a step traverse (paper 2): main mode 10, the sub mode the
# mode-transfer state machine's state (firmware.stepper.core.modes.StepperMode's numbers; a test keeps them
# equal). Entered by the traverse command (protocol.stepper_commands), never selected directly. Its SAFE
# state (sub mode 4) is the stepper's Safe mode: the operator's abort (DO_SET_MODE Safe), also entered by
# the machine's guards; Hold leaves it when the machine's reset guard allows (four wheels down, at rest).
VSBOT_MAIN_STEPPER_TRAVERSE = 10
STEPPER_SUB_FOUR_WHEEL, STEPPER_SUB_SWING_UP, STEPPER_SUB_TWO_WHEEL, STEPPER_SUB_LANDING = 0, 1, 2, 3
STEPPER_SUB_SAFE = 4

# MAV_STANDARD_MODE (devguide services/standard_modes.md), for AVAILABLE_MODES and DO_SET_STANDARD_MODE.
STANDARD_MODE_NON_STANDARD = mavlink.MAV_STANDARD_MODE_NON_STANDARD
STANDARD_MODE_POSITION_HOLD = mavlink.MAV_STANDARD_MODE_POSITION_HOLD
STANDARD_MODE_SAFE_RECOVERY = mavlink.MAV_STANDARD_MODE_SAFE_RECOVERY
STANDARD_MODE_MISSION = mavlink.MAV_STANDARD_MODE_MISSION

VEHICLES = ("wmr", "stepper")


def custom_mode_of(main_mode: int, sub_mode: int = 0) -> int:
    """PX4's layout: main mode in bits 16..23, sub mode in bits 24..31."""
    return (main_mode & 0xFF) << 16 | (sub_mode & 0xFF) << 24


@dataclass(frozen=True)
class Mode:
    """One vehicle mode. ``name`` is what users type (case-insensitive) and ground stations show."""

    name: str
    main_mode: int
    sub_mode: int
    description: str
    allows_arming: bool  # may the vehicle be armed in this mode
    requires_mission: bool  # entering it needs a stored mission
    requires_home: bool  # entering it needs a home position
    user_selectable: bool  # False: the vehicle enters it by itself (failsafe) or by a launch option
    standard_mode: int = STANDARD_MODE_NON_STANDARD
    vehicles: tuple[str, ...] = VEHICLES
    retired: bool = False

    @property
    def custom_mode(self) -> int:
        return custom_mode_of(self.main_mode, self.sub_mode)


MODES: tuple[Mode, ...] = (
    Mode(
        "Hold",
        PX4_MAIN_AUTO,
        PX4_SUB_AUTO_LOITER,
        "stay at the posture the robot had on entering (drives back to it when pushed)",
        allows_arming=True,
        requires_mission=False,
        requires_home=False,
        user_selectable=True,
        standard_mode=STANDARD_MODE_POSITION_HOLD,
    ),
    Mode(
        "Mission",
        PX4_MAIN_AUTO,
        PX4_SUB_AUTO_MISSION,
        "follow the stored mission from its current item; Hold when it completes",
        allows_arming=True,
        requires_mission=True,
        requires_home=False,
        user_selectable=True,
        standard_mode=STANDARD_MODE_MISSION,
        vehicles=("wmr",),
    ),
    Mode(
        "Return",
        PX4_MAIN_AUTO,
        PX4_SUB_AUTO_RTL,
        "drive back to home on a straight path and stop there (Hold)",
        allows_arming=False,
        requires_mission=False,
        requires_home=True,
        user_selectable=True,
        standard_mode=STANDARD_MODE_SAFE_RECOVERY,
        vehicles=("wmr",),
    ),
    Mode(
        "Scenario",
        VSBOT_MAIN_SCENARIO,
        0,
        "follow the built-in scenario given at launch (vsbot up --scenario); armed at launch",
        allows_arming=True,
        requires_mission=False,
        requires_home=False,
        user_selectable=False,
        vehicles=("wmr",),
    ),
    Mode(
        "Failsafe",
        VSBOT_MAIN_FAILSAFE,
        0,
        "sensor frames lost or failing their checks: zero torque, driver disabled; latched until restart",
        allows_arming=False,
        requires_mission=False,
        requires_home=False,
        user_selectable=False,
    ),
    *(
        Mode(
            name,
            VSBOT_MAIN_STEPPER_TRAVERSE,
            sub,
            description,
            allows_arming=True,
            requires_mission=False,
            requires_home=False,
            user_selectable=False,
            vehicles=("stepper",),
        )
        for name, sub, description in (
            ("FourWheel", STEPPER_SUB_FOUR_WHEEL, "step traverse, on four wheels: approaching, or astride the edge"),
            ("SwingUp", STEPPER_SUB_SWING_UP, "step traverse, 4 -> 2: the structure motor lifts the front wheels"),
            ("TwoWheel", STEPPER_SUB_TWO_WHEEL, "step traverse, balancing on the rear wheels (gyro balancer)"),
            ("Landing", STEPPER_SUB_LANDING, "step traverse, 2 -> 4: the front wheels lowered onto the step"),
        )
    ),
    Mode(
        "Safe",
        VSBOT_MAIN_STEPPER_TRAVERSE,
        STEPPER_SUB_SAFE,
        "abort: the traverse ends, a robot on two wheels comes down onto four, then wheels and shear are held "
        "where they are; select Hold to leave it (four wheels down, at rest, sensors healthy)",
        allows_arming=False,
        requires_mission=False,
        requires_home=False,
        user_selectable=True,
        vehicles=("stepper",),
    ),
)

_BY_NAME = {mode.name.lower(): mode for mode in MODES}
_BY_CUSTOM = {mode.custom_mode: mode for mode in MODES}
HOLD, MISSION, RETURN, SCENARIO, FAILSAFE = (_BY_NAME[n] for n in ("hold", "mission", "return", "scenario", "failsafe"))
STEPPER_SAFE = _BY_NAME["safe"]


class ModeError(ValueError):
    """A mode request that names no mode, or one that cannot be selected; the message says which are."""


def selectable_names(vehicle: str | None = None) -> list[str]:
    return [m.name for m in MODES if m.user_selectable and not m.retired and (vehicle is None or vehicle in m.vehicles)]


def mode_by_name(name: str) -> Mode:
    """The mode called ``name`` (case-insensitive); ModeError lists the selectable ones otherwise."""
    mode = _BY_NAME.get(name.strip().lower())
    if mode is None or mode.retired:
        raise ModeError(f"no mode {name!r}: choose one of {', '.join(selectable_names())}")
    return mode


def mode_by_custom_mode(custom_mode: int) -> Mode | None:
    """The mode a HEARTBEAT's custom_mode names, or None."""
    return _BY_CUSTOM.get(int(custom_mode))


def mode_by_standard_mode(standard_mode: int) -> Mode:
    for mode in MODES:
        if mode.standard_mode == standard_mode and standard_mode != STANDARD_MODE_NON_STANDARD:
            return mode
    raise ModeError(f"standard mode {standard_mode} is not supported: Hold (1), Return (5) and Mission (6) are")


def decode_set_mode(param1: float, param2: float, param3: float) -> Mode:
    """The mode a MAV_CMD_DO_SET_MODE asks for, decoded for each ground station that sends it.

    - ``param1`` must have MAV_MODE_FLAG_CUSTOM_MODE_ENABLED (bit 0) set.
    - ``param2 >= 65536``: a whole custom_mode (MAVProxy with vsbot's mode map, the vsbot ground station).
    - ``1 <= param2 <= 8``: a PX4 main mode with ``param3`` its sub mode (NaN = 0): MAVSDK. AUTO needs a
      sub mode.
    - anything else is refused. MAVProxy *without* the map sends ArduRover's numbers (HOLD 4, AUTO 10, ...),
      which collide with PX4's main modes; they are refused with a hint to install the map.
    """
    for value, name in ((param1, "param1"), (param2, "param2")):
        if not math.isfinite(value):
            raise ModeError(f"DO_SET_MODE {name} is not a number")
    if not int(param1) & 1:
        raise ModeError("DO_SET_MODE needs param1 bit 0 (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)")
    main = int(param2)
    if param2 >= 65536:
        mode = mode_by_custom_mode(main)
        if mode is None:
            raise ModeError(f"custom_mode 0x{main:08x} names no vsbot mode")
    elif 1 <= main <= 8 and main == param2:
        sub = 0 if not math.isfinite(param3) else int(param3)
        mode = mode_by_custom_mode(custom_mode_of(main, sub))
        if mode is None:
            if main == PX4_MAIN_AUTO and sub == 0:
                raise ModeError("DO_SET_MODE AUTO needs a sub mode (3 Hold, 4 Mission, 5 Return)")
            raise ModeError(
                f"PX4 mode {main}/{sub} has no vsbot counterpart; modes: {', '.join(selectable_names())} "
                "(MAVProxy users: run 'vsbot gcs mode-map --install')"
            )
    else:
        raise ModeError(
            f"DO_SET_MODE param2={param2:g} is neither a custom_mode nor a PX4 main mode "
            "(MAVProxy users: run 'vsbot gcs mode-map --install')"
        )
    if not mode.user_selectable:
        raise ModeError(f"mode {mode.name} cannot be selected: choose one of {', '.join(selectable_names())}")
    return mode


def pymavlink_mode_map() -> dict[str, dict[str, str]]:
    """pymavlink's custom mode map (``~/.pymavlink/custom_mode_map.json``): MAV_TYPE -> custom_mode -> NAME.

    Keyed by MAV_TYPE_GROUND_ROVER (10), the type both robots report. Names are upper case because
    MAVProxy's ``mode`` command upper-cases what the user types before looking it up.
    """
    return {"10": {str(mode.custom_mode): mode.name.upper() for mode in MODES if not mode.retired}}
