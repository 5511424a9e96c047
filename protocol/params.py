"""The firmware's parameters: one table, the single source of the MAVLink parameter service.

Every parameter is MAV_PARAM_TYPE_REAL32 on the wire, whatever it means: with a GENERIC autopilot MAVSDK and
QGroundControl decode integer parameters byte-wise and MAVProxy by C cast, and float is the one encoding all
three agree on (docs/mavlink.md). Integers (a choice, a count) are exact in a float up to 2**24. Values are
range-checked against this table; the value in force is always the float32 the wire carries.

Names are at most 16 characters (MAVLink's limit) with a subsystem prefix: ``VSC_`` the sliding-mode
tracker, ``KAN_`` the Kanayama baseline, ``CTL_`` the choice of tracker and torque limit, ``NAV_`` the path
generator and missions, ``FS_`` failsafes, ``ORIG_`` the local tangent plane's origin. Names are never
reused: a retired parameter stays listed with ``retired=True`` and is neither sent nor accepted.

Each vehicle lists only the parameters it uses: the stepper its failsafe timing (``FS_``: the silence or the
stale ticks before SAFE), the map origin (``ORIG_``) and the distance limit ``NAV_MAX_DIST``; its balancer
and traverse constants are the firmware's own (firmware/stepper/core/params.py and the traverse), not
tunable over the link.

The origin's latitude and longitude are float32 too, which rounds them to about half a metre; that rounded
origin is the one in force on both sides of the link (the vehicle converts with the value it echoes), so
positions stay consistent, only the absolute geodetic placement carries the rounding.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

BOTH = ("wmr", "stepper")  # the rows both vehicles use: failsafe timing and the origin
VSC_C_DEFAULT = ((-100.0, -100.0, -100.0), (-100.0, 100.0, 100.0))  # paper 1, section 5


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: float
    minimum: float
    maximum: float
    unit: str
    description: str
    integer: bool = False  # only whole numbers are valid (a choice or a count), still REAL32 on the wire
    vehicles: tuple[str, ...] = ("wmr",)  # the stepper uses only the rows that say so (BOTH)
    retired: bool = False

    def __post_init__(self) -> None:
        if len(self.name) > 16:
            raise ValueError(f"parameter name {self.name!r} is longer than MAVLink's 16 characters")
        if not self.minimum <= self.default <= self.maximum:
            raise ValueError(f"parameter {self.name}: default {self.default} outside [{self.minimum}, {self.maximum}]")


def _c(row: int, col: int) -> ParamSpec:
    return ParamSpec(
        f"VSC_C{row + 1}{col + 1}",
        VSC_C_DEFAULT[row][col],
        -1000.0,
        1000.0,
        "1/s" if col != 1 or row == 0 else "1/(m s)",
        f"sliding surface gain C[{row + 1}][{col + 1}] (s = q_e + C p_ec; paper 1 eq. 6)",
    )


PARAMS: tuple[ParamSpec, ...] = (
    *(_c(row, col) for row in range(2) for col in range(3)),
    ParamSpec("VSC_K", 0.0, 0.0, 1000.0, "1/s", "VSC proportional reaching gain k (eq. 8)"),
    ParamSpec("VSC_K1", 1.0, 0.0, 100.0, "m/s^2", "VSC switching gain k1 (eq. 8)"),
    ParamSpec("VSC_PHI", 0.0, 0.0, 10.0, "", "VSC boundary layer width phi; 0 is the paper's sign function"),
    ParamSpec(
        "CTL_TRACKER",
        0.0,
        0.0,
        1.0,
        "",
        "tracker: 0 VSC (paper 1), 1 Kanayama baseline",
        integer=True,
    ),
    ParamSpec("CTL_TRQ_MAX", 10.0, 0.1, 10.0, "N m", "wheel torque limit the firmware commands"),
    ParamSpec("KAN_KX", 10.0, 0.0, 1000.0, "1/s", "Kanayama K_x (longitudinal)"),
    ParamSpec("KAN_KY", 64.0, 0.0, 10000.0, "1/m^2", "Kanayama K_y (lateral)"),
    ParamSpec("KAN_KTH", 16.0, 0.0, 1000.0, "1/m", "Kanayama K_theta (heading)"),
    ParamSpec("KAN_KV", 50.0, 0.1, 1000.0, "1/s", "Kanayama velocity loop bandwidth K_v"),
    ParamSpec("NAV_V_MAX", 0.5, 0.01, 1.0, "m/s", "path generator: speed limit (missions start at this speed)"),
    ParamSpec("NAV_A_MAX", 0.5, 0.01, 2.0, "m/s^2", "path generator: acceleration limit"),
    ParamSpec("NAV_W_MAX", 1.0, 0.01, 3.0, "rad/s", "path generator: turn rate limit"),
    ParamSpec("NAV_DW_MAX", 2.0, 0.01, 10.0, "rad/s^2", "path generator: turn rate change limit"),
    ParamSpec("NAV_JERK_MAX", 1.0, 0.01, 10.0, "m/s^3", "path generator: jerk limit"),
    ParamSpec("NAV_DDW_MAX", 4.0, 0.01, 40.0, "rad/s^3", "path generator: angular jerk limit"),
    ParamSpec("NAV_CORNER_TOL", 0.1, 0.005, 5.0, "m", "path generator: how far a cut corner may pass a waypoint"),
    ParamSpec("NAV_ACC_RAD", 0.2, 0.01, 100.0, "m", "waypoint acceptance radius when the item gives none"),
    ParamSpec(
        "NAV_MAX_DIST",
        1000.0,
        1.0,
        10000.0,
        "m",
        "farthest a mission item may be from home, home from the robot, a step traverse ahead",
        vehicles=BOTH,
    ),
    ParamSpec(
        "FS_SENSOR_TO",
        0.25,
        0.01,
        5.0,
        "s",
        "real time: silence of the sensor frames before FAILSAFE/SAFE",
        vehicles=BOTH,
    ),
    ParamSpec(
        "FS_LOCK_TO", 0.5, 0.05, 10.0, "s", "lockstep: silence of the sensor frames before FAILSAFE/SAFE", vehicles=BOTH
    ),
    ParamSpec(
        "FS_SENSOR_TICKS",
        20.0,
        1.0,
        1000.0,
        "ticks",
        "ticks with stale sensor frames before FAILSAFE/SAFE",
        integer=True,
        vehicles=BOTH,
    ),
    ParamSpec(
        "FS_LAG_TICKS",
        200.0,
        1.0,
        1000.0,
        "ticks",
        "plant ticks left unanswered (the firmware fell behind) within 1 s before FAILSAFE/SAFE",
        integer=True,
        vehicles=BOTH,
    ),
    ParamSpec("ORIG_LAT", 47.397742, -90.0, 90.0, "deg", "origin of the local frame: latitude (WGS84)", vehicles=BOTH),
    ParamSpec(
        "ORIG_LON", 8.545594, -180.0, 180.0, "deg", "origin of the local frame: longitude (WGS84)", vehicles=BOTH
    ),
    ParamSpec("ORIG_ALT", 488.0, -1000.0, 9000.0, "m", "origin of the local frame: altitude (AMSL)", vehicles=BOTH),
)

_BY_NAME = {spec.name: spec for spec in PARAMS}


class ParamError(ValueError):
    """An unknown name or a value out of range; the message names the parameter and its valid range."""


def float32(value: float) -> float:
    """The value as the wire's REAL32 carries it."""
    return struct.unpack("<f", struct.pack("<f", value))[0]


def params_for(vehicle: str) -> tuple[ParamSpec, ...]:
    """The vehicle's parameters in table order; their position is the MAVLink param_index."""
    return tuple(spec for spec in PARAMS if vehicle in spec.vehicles and not spec.retired)


def spec(name: str) -> ParamSpec:
    found = _BY_NAME.get(name)
    if found is None or found.retired:
        raise ParamError(f"no parameter {name!r}")
    return found


def check_value(spec_: ParamSpec, value: float) -> float:
    """``value`` as it would be in force (float32), or ParamError naming the valid range."""
    if not math.isfinite(value):
        raise ParamError(f"{spec_.name} must be a finite number, not {value!r}")
    value32 = float32(value)
    lo, hi = float32(spec_.minimum), float32(spec_.maximum)
    if not lo <= value32 <= hi:
        raise ParamError(f"{spec_.name}={value:g} is out of range [{spec_.minimum:g}, {spec_.maximum:g}] {spec_.unit}")
    if spec_.integer and value32 != round(value32):
        raise ParamError(f"{spec_.name} takes whole numbers, not {value:g}")
    return value32


def defaults(vehicle: str) -> dict[str, float]:
    return {spec_.name: float32(spec_.default) for spec_ in params_for(vehicle)}
