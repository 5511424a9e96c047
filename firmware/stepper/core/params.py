"""The stepper firmware's nominal model of its robot (paper 2): masses, lengths, inertias, sensors, limits.

This is the firmware's own belief about the robot, written down the way a firmware team writes down the
mechanical drawing and the data sheets. The values equal the plant's nominal ones
(plant_sim.stepper.model.StepperBody and the encoders of plant_sim.stepper.plant) on purpose, but they
are NOT imported from there: the firmware never imports the plant (tests/contract), and a real robot's
firmware only has the drawing. tests/unit/test_stepper_params.py compares both to catch drift.

Conventions (protocol/vsbot.dbc, sagittal plane): x forward, z up; pitch positive when the front rises;
psi, the pantograph shear, positive when it moves the beam (and the CoG) forward over the axles; wheel
angles and torques positive rolling forward, measured against their leg (motor encoders).

Geometry (beam frame: origin in the middle of the beam's two pivots, x along the pivot line): each leg
hangs L from its pivot at x = -+B/2 and turns by psi about +y, so its axle sits at
(-+B/2 - L sin psi, -L cos psi); the lower link hangs from the rear leg and stays parallel to the beam.
The axle line is parallel to the beam and B long at every shear.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, NamedTuple

GRAVITY_MPS2 = 9.81
ENCODER_MODULO = 1 << 16  # the STP_MOTOR_ENC counters are 16 bit and wrap

WheelPair = Literal["rear", "front"]


@dataclass(frozen=True)
class StepperParams:
    """The robot as the firmware believes it is [SI units]. Equal to the plant's nominal values."""

    # -- wheels (one entry per wheel pair: the two wheels of an axle act as one in the plane) -------------
    wheel_radius_m: float = 0.10
    wheel_pair_mass_kg: float = 0.8
    wheel_armature_kgm2: float = 0.0045  # rotor inertia through the 30:1 gearbox, per pair
    wheel_viscous_nm_per_radps: float = 0.005
    wheel_peak_torque_nm: float = 15.0  # driver current limit at the wheel (DBC range +-15)
    wheel_no_load_speed_radps: float = 30.0  # back-EMF: no torque left with the motion at this speed
    # -- pantograph -------------------------------------------------------------------------------------
    wheelbase_m: float = 0.30  # B: pivot spacing = axle spacing
    leg_length_m: float = 0.35  # L: beam pivot to axle
    struct_range_rad: float = math.radians(55.0)  # mechanical end stops at +-this
    struct_limit_switch_rad: float = math.radians(1.0)  # limit switches close this far before the stops
    leg_mass_kg: float = 2.0
    leg_cog_above_axle_m: float = 0.07
    leg_inertia_kgm2: float = 0.02  # pitch inertia of one leg about its CoG
    beam_mass_kg: float = 7.5
    beam_length_m: float = 0.44
    beam_height_m: float = 0.08
    beam_cog_above_pivots_m: float = 0.03
    link_mass_kg: float = 0.5
    link_below_pivot_m: float = 0.20
    struct_armature_kgm2: float = 0.05
    struct_viscous_nm_per_radps: float = 0.5
    struct_peak_torque_nm: float = 30.0  # DBC range +-30
    struct_no_load_speed_radps: float = 3.0
    # -- sensors ----------------------------------------------------------------------------------------
    wheel_counts_per_rev: int = 61440  # 512 lines x 4 (quadrature) x 30:1, per wheel revolution
    struct_counts_per_rev: int = 204800  # the same encoder behind 100:1, per revolution of the shear joint

    @property
    def total_mass_kg(self) -> float:
        return self.beam_mass_kg + 2.0 * self.leg_mass_kg + self.link_mass_kg + 2.0 * self.wheel_pair_mass_kg

    @property
    def static_wheel_load_n(self) -> float:
        """Normal force per wheel pair at rest on four wheels with psi = 0 [N]: half the weight."""
        return self.total_mass_kg * GRAVITY_MPS2 / 2.0

    @property
    def wheel_rad_per_count(self) -> float:
        return math.tau / self.wheel_counts_per_rev

    @property
    def struct_rad_per_count(self) -> float:
        return math.tau / self.struct_counts_per_rev


NOMINAL = StepperParams()


class Part(NamedTuple):
    """One rigid part in the beam frame relative to the middle of the axles: mass [kg], CoG (x, z) [m],
    pitch inertia about its own CoG [kg m2]."""

    mass_kg: float
    x_m: float
    z_m: float
    inertia_kgm2: float


def parts_in_axle_frame(params: StepperParams, psi_rad: float) -> tuple[Part, ...]:
    """Beam, rear leg, front leg, link, rear wheel pair, front wheel pair (in that order) at shear ``psi_rad``.

    Relative to the middle of the axles, x along the axle line (parallel to the beam), z perpendicular.
    Wheel inertias are left out (0): a wheel's spin is its own degree of freedom, not the body's.
    """
    p = params
    L, half, s, c = p.leg_length_m, p.wheelbase_m / 2.0, math.sin(psi_rad), math.cos(psi_rad)
    # Axle middle in the beam frame: (-L s, -L c); everything below is shifted by +(L s, L c).
    beam_inertia = p.beam_mass_kg * (p.beam_length_m**2 + p.beam_height_m**2) / 12.0
    beam = Part(p.beam_mass_kg, L * s, L * c + p.beam_cog_above_pivots_m, beam_inertia)
    leg_up = p.leg_cog_above_axle_m  # along the leg, from its axle towards its pivot
    rear_leg = Part(p.leg_mass_kg, -half + leg_up * s, leg_up * c, p.leg_inertia_kgm2)
    front_leg = Part(p.leg_mass_kg, half + leg_up * s, leg_up * c, p.leg_inertia_kgm2)
    link_up = L - p.link_below_pivot_m
    link = Part(p.link_mass_kg, link_up * s, link_up * c, p.link_mass_kg * p.wheelbase_m**2 / 12.0)
    rear_wheel = Part(p.wheel_pair_mass_kg, -half, 0.0, 0.0)
    front_wheel = Part(p.wheel_pair_mass_kg, half, 0.0, 0.0)
    return beam, rear_leg, front_leg, link, rear_wheel, front_wheel


def cog_in_axle_frame_m(params: StepperParams, psi_rad: float) -> tuple[float, float]:
    """(x, z) [m] of the whole robot's CoG relative to the middle of the axles, in the beam's frame."""
    parts = parts_in_axle_frame(params, psi_rad)
    mass = sum(part.mass_kg for part in parts)
    return (
        sum(part.mass_kg * part.x_m for part in parts) / mass,
        sum(part.mass_kg * part.z_m for part in parts) / mass,
    )


def axle_x_m(params: StepperParams, on: WheelPair) -> float:
    """x [m] of the ``on`` axle relative to the middle of the axles (along the axle line)."""
    return -params.wheelbase_m / 2.0 if on == "rear" else params.wheelbase_m / 2.0


def balance_pitch_rad(params: StepperParams, psi_rad: float, on: WheelPair) -> float:
    """The beam pitch [rad] (front up) that puts the CoG straight above the ``on`` axle at shear ``psi_rad``:
    the equilibrium of 2-wheeled mode. The CoG relative to that axle is (cx, cz) in the beam frame; the
    pitch theta turns it to the world as (cx cos - cz sin, cx sin + cz cos), zero horizontal at atan2(cx, cz).
    """
    x, z = cog_in_axle_frame_m(params, psi_rad)
    return math.atan2(x - axle_x_m(params, on), z)


def balance_psi_rad(params: StepperParams, pitch_rad: float, on: WheelPair) -> float:
    """The shear [rad] whose 2-wheeled equilibrium on ``on`` is ``pitch_rad``; NaN outside the shear range.

    Bisection: on either wheel pair the equilibrium pitch rises monotonically with psi over the range
    (a forward shear moves the CoG ahead of the axle; the body tips nose up to bring it over it again).
    On the rear wheels psi = 0 balances at about 32 deg nose up, psi = -43 deg level.
    """
    return root_of_increasing(
        lambda psi: balance_pitch_rad(params, psi, on) - pitch_rad, -params.struct_range_rad, params.struct_range_rad
    )


def root_of_increasing(excess: Callable[[float], float], low: float, high: float) -> float:
    """Where the increasing ``excess`` crosses zero in [low, high], by bisection (60 halvings: below 1e-15 of
    the interval); NaN when it does not cross there."""
    if excess(low) > 0.0 or excess(high) < 0.0:
        return math.nan
    for _ in range(60):
        mid = 0.5 * (low + high)
        if excess(mid) > 0.0:
            high = mid
        else:
            low = mid
    return 0.5 * (low + high)


def struct_gravity_torque_nm(params: StepperParams, psi_rad: float, pitch_rad: float, on: WheelPair) -> float:
    """Structure torque [N m] that holds the shear against gravity with the ``on`` axle (or both axles, on
    four wheels: same value) fixed and the beam at ``pitch_rad``: M g d(z_cog)/d(psi).

    Why: the weight of the beam pulls the parallelogram over (21 N m at 45 deg on four wheels); a PD alone
    would sag by that over its stiffness.
    """
    x_axle = axle_x_m(params, on)

    def height(psi: float) -> float:
        x, z = cog_in_axle_frame_m(params, psi)
        return (x - x_axle) * math.sin(pitch_rad) + z * math.cos(pitch_rad)

    eps = 1e-5
    mass = params.total_mass_kg
    return mass * GRAVITY_MPS2 * (height(psi_rad + eps) - height(psi_rad - eps)) / (2.0 * eps)


def unwrap_delta(counts: int, last_counts: int) -> int:
    """Signed increment [counts] between two readings of a 16-bit wrapping encoder counter."""
    return (counts - last_counts + ENCODER_MODULO // 2) % ENCODER_MODULO - ENCODER_MODULO // 2
