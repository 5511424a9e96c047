"""How the wheel torques appear in MAVLink's actuator messages: one convention for vehicle and ground station.

- ACTUATOR_OUTPUT_STATUS.actuator[0] is the **left** wheel, [1] the **right** wheel, each the commanded
  torque normalised by the torque limit in force (CTL_TRQ_MAX), in [-1, 1], positive driving forward.
- SERVO_OUTPUT_RAW servo1 (left) and servo2 (right) carry the same as pseudo-PWM for MAVProxy's graphs and
  QGroundControl's inspector: 1500 us at zero torque, 1000 us at -limit, 2000 us at +limit.
"""

from __future__ import annotations

ACTUATOR_LEFT, ACTUATOR_RIGHT = 0, 1
PWM_CENTRE_US, PWM_SPAN_US = 1500, 500


def normalised(torque_nm: float, limit_nm: float) -> float:
    """Torque as a fraction of the limit, clamped to [-1, 1] (0 when there is no limit)."""
    if limit_nm <= 0:
        return 0.0
    return max(-1.0, min(1.0, torque_nm / limit_nm))


def pwm_us(fraction: float) -> int:
    return round(PWM_CENTRE_US + PWM_SPAN_US * fraction)


def fraction_of_pwm(pwm: int) -> float:
    return (pwm - PWM_CENTRE_US) / PWM_SPAN_US
