"""The stepper's MAVLink command in the user range: pass the step ahead (paper 2 and its sequel).

``MAV_CMD_USER_1`` (31010) is MAVLink's first command reserved for vehicle-specific use; vsbot's stepper
gives it this meaning, as COMMAND_LONG or COMMAND_INT (x and y unused):

=====  ===========================================================================================
param  meaning
=====  ===========================================================================================
1      distance [m] from the front tyre to the step's face, straight ahead (the robot at rest)
2      the step's height [m]; ``-1`` (MAVLink's usual "not given") leaves it to the robot, which
       detects it from its encoders while landing the front wheels. 0, NaN, other negative values
       and heights above what the geometry passes are refused.
3..7   unused (ignored)
=====  ===========================================================================================

The robot must be armed, at rest on four wheels (Hold) with its gyro bias learnt; otherwise, and for any
bad parameter, the command is refused (COMMAND_ACK DENIED, and a STATUSTEXT with the reason). Accepted,
the robot runs the traverse by itself, reporting its running mode in HEARTBEAT.custom_mode
(protocol.modes: FourWheel, SwingUp, TwoWheel, Landing: the mode-transfer supervisor's modes), and is
back in Hold on top of the step.

Aborting: ``MAV_CMD_DO_SET_MODE`` to Safe (protocol.modes.STEPPER_SAFE; ``vsbot gcs mode Safe``) at any
time, armed or not: the traverse ends, a robot on two wheels comes down onto four (the traverse's own
landing), then its wheels and shear are held where they are. The supervisor enters the same Safe mode by
itself when one of its guards fails (STATUSTEXT gives the reason). DO_SET_MODE Hold leaves Safe once four
wheels are down on the floor, at rest, with the sensors healthy; otherwise it is refused with the reason.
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
