"""Posture error of paper 1: eq. (3) and its rate, eq. (4) (Lemma 1). Shared by every tracking law.

p_ec = Rot(theta_c)^T (p_r - p_c): the reference posture seen from the robot, heading error wrapped to
(-pi, pi]. Its rate is f(p_ec, q_r, q_c) = (y_ec w_c - v_c + v_r cos(theta_ec),
-x_ec w_c + v_r sin(theta_ec), w_r - w_c).
"""

from __future__ import annotations

import math
from typing import NamedTuple


class Posture(NamedTuple):
    x_m: float
    y_m: float
    theta_rad: float


def wrap_angle_rad(angle_rad: float) -> float:
    """``angle_rad`` wrapped into (-pi, pi]."""
    wrapped = math.remainder(angle_rad, math.tau)
    return math.pi if wrapped == -math.pi else wrapped


def posture_error(reference: Posture, current: Posture) -> Posture:
    """p_ec, eq. (3): the reference relative to the robot, in the robot's frame."""
    dx, dy = reference.x_m - current.x_m, reference.y_m - current.y_m
    c, s = math.cos(current.theta_rad), math.sin(current.theta_rad)
    return Posture(c * dx + s * dy, -s * dx + c * dy, wrap_angle_rad(reference.theta_rad - current.theta_rad))


def posture_error_rate(
    p_ec: Posture, v_r_mps: float, w_r_radps: float, v_c_mps: float, w_c_radps: float
) -> tuple[float, float, float]:
    """d(p_ec)/dt, eq. (4)."""
    x_ec, y_ec, theta_ec = p_ec
    return (
        y_ec * w_c_radps - v_c_mps + v_r_mps * math.cos(theta_ec),
        -x_ec * w_c_radps + v_r_mps * math.sin(theta_ec),
        w_r_radps - w_c_radps,
    )
