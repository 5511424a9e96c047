"""The stepper's MAVLink command in the user range: pass the step ahead (paper 2 and its sequel).

``MAV_CMD_USER_1`` (31010), MAVLink's first command reserved for vehicle-specific use, as COMMAND_LONG or
COMMAND_INT: param1 the distance [m] from the front tyre to the step's face, param2 the step's height [m]
or ``-1`` to have the robot detect it while landing its front wheels. It is accepted only from an armed
robot at rest on four wheels (Hold) with its gyro bias learnt, and refused otherwise or for a bad value
(COMMAND_ACK DENIED and a STATUSTEXT with the reason). ``MAV_CMD_DO_SET_MODE`` Safe aborts at any time;
Hold leaves Safe once four wheels are down, at rest, with the sensors healthy.
The parameters and the abort in full: docs/stepper.md, "The traverse command".
"""

from __future__ import annotations

import math
from typing import NamedTuple

from pymavlink.dialects.v20 import common as mavlink

MAV_CMD_STEP_TRAVERSE = mavlink.MAV_CMD_USER_1
HEIGHT_DETECT = -1.0


class StepTraverseArgs(NamedTuple):
    face_ahead_m: float
    height_m: float | None  # None: detect


def decode_step_traverse(param1: float, param2: float) -> StepTraverseArgs:
    """The command's arguments; ValueError naming the parameter for NaN, infinities and bad heights."""
    if not math.isfinite(param1) or param1 <= 0.0:
        raise ValueError(f"STEP_TRAVERSE param1 (distance to the step face) must be a distance > 0 m, not {param1:g}")
    if param2 == HEIGHT_DETECT:
        return StepTraverseArgs(float(param1), None)
    if not math.isfinite(param2) or param2 <= 0.0:
        raise ValueError(
            f"STEP_TRAVERSE param2 (step height) must be a height > 0 m, or -1 to detect it, not {param2:g}"
        )
    return StepTraverseArgs(float(param1), float(param2))
