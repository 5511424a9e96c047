"""Where the stepper firmware believes its links are: the side view's points (protocol.telemetry ``side``).

Pure: the rear axle's odometry, the pitch, the shear and the nominal geometry
(firmware.stepper.core.params.NOMINAL) in, 2-D points out. Frame (protocol/vsbot.dbc, sagittal plane):
x forward, z up, x = 0 where the rear axle's odometry started, z = 0 on the floor. Pitch positive front
up; psi positive with the beam sheared forward over the axles.

In the beam frame (x along the beam, z perpendicular to it) relative to the rear axle, each leg stands
L from its axle to its pivot, leaning forward by psi: the rear pivot at (L sin psi, L cos psi), the front
axle at (B, 0), the front pivot at (B + L sin psi, L cos psi); the lower link joins the legs
``link_below_pivot_m`` below the pivots, parallel to the beam (the same parallelogram as
firmware.stepper.core.params.parts_in_axle_frame). The pitch turns beam-frame (x, z) to the world as
(x cos - z sin, x sin + z cos).

Heights: the encoders and the gyro do not say how high an axle is. While the step height is unknown the
rear axle is taken as on the floor (z = r); once the traverse has detected the height (the front pair's
touch-down on the step) the front axle is taken as on the step (z = r + h) and the rear one follows from
the pitch, B sin(pitch) lower: on the floor astride the edge, on the top once the rear pair has climbed.
How close that is: docs/stepper.md, "The side view's accuracy".
"""

from __future__ import annotations

import math
from typing import NamedTuple

from firmware.stepper.core.params import NOMINAL, StepperParams


class Point(NamedTuple):
    x_m: float
    z_m: float


class SideLinks(NamedTuple):
    """The links' points [m], in the order of protocol.telemetry's ``side`` stream."""

    rear_axle: Point
    front_axle: Point
    rear_pivot: Point
    front_pivot: Point
    rear_link: Point  # the lower link's end on the rear leg
    front_link: Point  # and on the front leg

    def flat(self) -> tuple[float, ...]:
        """x, z of every point in order (the ``side`` stream's first 12 fields)."""
        return tuple(v for point in self for v in point)


def rear_axle_z_m(pitch_rad: float, height_m: float, params: StepperParams = NOMINAL) -> float:
    """The rear axle's height [m] over the floor: r before the step height is known (NaN), else the front
    axle on the step, r + h, less B sin(pitch)."""
    r = params.wheel_radius_m
    if not math.isfinite(height_m):
        return r
    return r + height_m - params.wheelbase_m * math.sin(pitch_rad)


def side_links(
    rear_x_m: float,
    pitch_rad: float,
    psi_rad: float,
    rear_z_m: float | None = None,
    params: StepperParams = NOMINAL,
) -> SideLinks:
    """The links' points for the rear axle at (``rear_x_m``, ``rear_z_m``) [m] (None: on the floor, z = r)."""
    z0 = params.wheel_radius_m if rear_z_m is None else rear_z_m
    c, s = math.cos(pitch_rad), math.sin(pitch_rad)
    B, L = params.wheelbase_m, params.leg_length_m
    up = L - params.link_below_pivot_m  # the link's joints above the axles, along the legs
    sp, cp = math.sin(psi_rad), math.cos(psi_rad)

    def world(x: float, z: float) -> Point:
        return Point(rear_x_m + x * c - z * s, z0 + x * s + z * c)

    return SideLinks(
        world(0.0, 0.0),
        world(B, 0.0),
        world(L * sp, L * cp),
        world(B + L * sp, L * cp),
        world(up * sp, up * cp),
        world(B + up * sp, up * cp),
    )


def believed_side_links(
    rear_x_m: float, pitch_rad: float, psi_rad: float, height_m: float, params: StepperParams = NOMINAL
) -> SideLinks:
    """:func:`side_links` with the rear axle's height from :func:`rear_axle_z_m` (the telemetry's points)."""
    return side_links(rear_x_m, pitch_rad, psi_rad, rear_axle_z_m(pitch_rad, height_m, params), params)
