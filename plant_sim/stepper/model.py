"""The stepper (paper 2, "A Four-wheeled Robot to Pass over Steps by Changing Running Control Modes"):
every physical parameter in one place, the geometry the firmware's designers reason with, and the MJCF.

The paper gives the structure only (two wheeled inverted pendulums joined by a pantograph, a motor for each
wheel pair and one that shears the pantograph, an encoder on each motor, a rate gyro on the beam), no
numbers: every value below is a choice for a plausible research robot of that kind, with its reason.
In MuJoCo the beam is the root, the legs hang from it, the parallelogram is two joint equalities, and each
wheel pair is one wheel in the sagittal plane (x forward, z up, y left). The axle line stays parallel to the
beam and B long at every shear, so on two wheels the robot is one rigid inverted pendulum whose centre of
gravity the structure motor moves (:func:`cog_in_axle_frame_m`). The bodies and joints:
docs/stepper.md, "The plant's model".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Literal, NamedTuple

GRAVITY_MPS2 = 9.81

# Physics step: 0.5 ms, two substeps per 1 ms control period. The contact and coupling constraints below
# must span at least two steps (MuJoCo clamps them otherwise).
PHYSICS_DT_S = 0.0005
INTEGRATOR = "Euler"  # semi-implicit; joint damping is integrated implicitly by MuJoCo's Euler
SOLVER_ITERATIONS = 100
SOLVER_TOLERANCE = 1e-8

# Rubber tyres on concrete: sliding friction 0.9 (dry rubber on concrete is 0.6 - 1.0; a hard-ish
# research-robot tyre sits in the middle-to-upper part of that range). condim 3: point contact with a
# friction cone; rolling and torsional friction are not modelled (planar motion, narrow tyres).
TYRE_FRICTION = 0.9
# Contact softness: MuJoCo's contact is a mass-normalised spring-damper, natural frequency
# 1 / (timeconst x dampratio x ~0.99) and damping ratio dampratio. 20 ms and 0.7 give 72 rad/s (11 Hz): for the
# 6.8 kg a wheel pair carries that is a radial stiffness of about 35 kN/m, a 20 cm solid-rubber tyre pair;
# rubber's hysteresis damps it heavily. It matters for the trials' touch-down force: the damping term makes
# the force jump by m b v at first contact, so a stiffer contact turns every landing into a spike no tyre
# sees (10 ms / 1.0: a 5 mm drop gives 6.5 x the static load; 20 ms / 0.7: 3.9 x; 2 mm: 2.8 x), and a softer
# one lets a wheel held against a step creep (34 ms / 0.4: 9 - 11 mm/s at 3 N m; 20 ms / 0.7: 1.6 mm/s).
# The static sink is only about 0.1 mm: MuJoCo's impedance (solimp near 1) holds a resting contact harder
# than its spring; what a tyre's deflection would change at rest (a little pitch) is not modelled.
CONTACT_TIMECONST_S = 0.020
CONTACT_DAMPRATIO = 0.7
# solimp (d0, d_width, width, midpoint, power): a constraint impedance near 1 keeps the soft friction
# constraint's creep small when a wheel is held against a step under torque.
CONTACT_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
# The parallelogram couplings and the structure end stops are steel, far stiffer than tyres: two physics
# steps, the stiffest MuJoCo allows.
COUPLING_TIMECONST_STEPS = 2.0
# The end stops of the structure joint carry rubber bumpers: 5 ms.
END_STOP_TIMECONST_S = 0.005

# Collision bits: the terrain collides with every robot geom, robot geoms never with each other (their
# overlaps at the hinges are by construction).
_TERRAIN_BITS = 'contype="0" conaffinity="1"'
_PART_BITS = 'contype="1" conaffinity="0"'
_NO_COLLISION = 'contype="0" conaffinity="0"'

# Geom names (the wrapper counts contact forces by them).
WHEEL_GEOMS = ("wheel_front", "wheel_rear")
BODY_GEOMS = ("beam", "leg_front", "leg_rear", "link")
TERRAIN_GEOMS = ("floor", "step")
ACTUATORS = ("tau_front", "tau_rear", "tau_struct")


@dataclass(frozen=True)
class MotorLimits:
    """A DC servo motor behind its driver, at the output shaft (after the gearbox).

    The supply voltage bounds the torque by the back-EMF: a DC motor's torque at full voltage falls
    linearly with speed, from ``peak_torque_nm`` at standstill to zero at ``no_load_speed_radps``, and
    beyond that speed full forward voltage brakes (the back-EMF drives the current backwards). The driver's
    current limit caps the torque at ``peak_torque_nm`` either way. So at output speed w the deliverable
    torque is [-peak (1 + w / w0), peak (1 - w / w0)] clipped to [-peak, peak]: full torque against the
    motion, less and less with it.
    """

    peak_torque_nm: float
    no_load_speed_radps: float

    def limit(self, torque_nm: float, speed_radps: float) -> float:
        """The torque [N m] the motor delivers for the command ``torque_nm`` at output speed ``speed_radps``."""
        peak, ratio = self.peak_torque_nm, speed_radps / self.no_load_speed_radps
        high = min(peak, peak * (1.0 - ratio))
        low = max(-peak, -peak * (1.0 + ratio))
        return max(low, min(high, torque_nm))


@dataclass(frozen=True)
class StepperBody:
    """Every physical parameter of the stepper [SI units], each with its source or the reason for it.

    ``mass_scale`` scales every mass and inertia alike (same geometry, same CoG): the trials' +-10 %.
    """

    # -- wheels -----------------------------------------------------------------------------------------
    # 0.1 m: a 20 cm wheel, the size of the paper's photo-era research robots; the step to pass is
    # 1.2 x this (0.12 m, a kerb).
    wheel_radius_m: float = 0.10
    # Two 0.4 kg rubber wheels with hubs per pair.
    wheel_pair_mass_kg: float = 0.8
    # Rolling-motor rotor inertia reflected through the gearbox (rotor 5e-6 kg m2 x 30^2), per wheel pair.
    wheel_armature_kgm2: float = 0.0045
    # Gearbox losses at the wheel: Coulomb and viscous (a spur gearbox of 30:1, roughly 2 % of the peak).
    wheel_coulomb_nm: float = 0.05
    wheel_viscous_nm_per_radps: float = 0.005
    # Wheel motor at the wheel: 15 N m peak, the DBC's command range (TorqueFront/Rear_Nm +-15), e.g. a
    # 150 W DC motor with 30:1 gearing; 30 rad/s no-load (3 m/s at the rim, well above the 1 m/s the
    # robot drives, so balancing keeps torque reserve).
    wheel_motor: MotorLimits = MotorLimits(peak_torque_nm=15.0, no_load_speed_radps=30.0)

    # -- pantograph -------------------------------------------------------------------------------------
    # B, pivot spacing = axle spacing: 0.30 m. Short enough that the CoG can be sheared past an axle,
    # long enough that a 27 deg nose-up on the rear wheels lifts the front wheel 0.14 m (1.2 r + 2 cm).
    wheelbase_m: float = 0.30
    # L, beam pivot to wheel axle: 0.35 m. The CoG shift per shear is about 0.62 L sin(psi).
    leg_length_m: float = 0.35
    # Shear range +-55 deg (mechanical end stops): the CoG passes an axle at about 43 deg and reaches
    # about 3 cm beyond it at the stop, "beyond either axle" as the paper designs it.
    struct_range_rad: float = math.radians(55.0)
    # The limit switches close this far before the end stops (STP_STRUCT_STATUS.StructLimitLow/High).
    struct_limit_switch_rad: float = math.radians(1.0)
    # Each leg: frame, wheel motor and gearbox near the axle: 2 kg, CoG 7 cm above the axle;
    # pitch inertia about its CoG that of a 0.35 m rod of that mass, 0.02 kg m2.
    leg_mass_kg: float = 2.0
    leg_cog_above_axle_m: float = 0.07
    leg_inertia_kgm2: float = 0.02
    leg_radius_m: float = 0.025  # collision capsule
    # The beam with battery (NiCd pack), electronics and the structure motor: 7.5 kg, most of the mass
    # on top where shearing moves it. Box 0.44 m long (7 cm past each pivot), 0.30 m wide, 0.08 m high,
    # its CoG 3 cm above the pivot line.
    beam_mass_kg: float = 7.5
    beam_length_m: float = 0.44
    beam_width_m: float = 0.30
    beam_height_m: float = 0.08
    beam_cog_above_pivots_m: float = 0.03
    # Lower link of the parallelogram: 0.5 kg aluminium bar, 0.20 m below the beam pivots (0.15 m above
    # the axles at psi = 0).
    link_mass_kg: float = 0.5
    link_below_pivot_m: float = 0.20
    link_radius_m: float = 0.015
    # Structure motor at the shear joint: 30 N m peak, the DBC's range (TorqueStruct_Nm +-30); holding the
    # beam at 45 deg takes about 21 N m (gravity), so the stop is reachable quasi-statically. 3 rad/s
    # no-load: the full +-55 deg sweep in well under a second (a 100:1 gearmotor).
    struct_motor: MotorLimits = MotorLimits(peak_torque_nm=30.0, no_load_speed_radps=3.0)
    # Rotor 5e-6 kg m2 x 100^2, and the gear train's losses (a 100:1 planetary, backdrivable but stiff).
    struct_armature_kgm2: float = 0.05
    struct_coulomb_nm: float = 0.5
    struct_viscous_nm_per_radps: float = 0.5

    mass_scale: float = 1.0

    def __post_init__(self) -> None:
        for item in fields(self):
            value = getattr(self, item.name)
            if isinstance(value, float) and not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"StepperBody.{item.name} must be finite and >= 0, not {value!r}")
        if not 0.5 <= self.mass_scale <= 2.0:
            raise ValueError(f"mass_scale {self.mass_scale} outside [0.5, 2]")
        if self.link_below_pivot_m >= self.leg_length_m:
            raise ValueError("the lower link must sit above the axles")
        if self.wheelbase_m <= 2.0 * self.wheel_radius_m:
            raise ValueError("the wheels must not overlap (wheelbase > 2 r)")

    def scaled(self, mass_scale: float) -> StepperBody:
        """The same robot with every mass and inertia times ``mass_scale`` (e.g. 0.9 .. 1.1)."""
        return replace(self, mass_scale=mass_scale)

    # -- masses (scaled) ----------------------------------------------------------------------------------

    @property
    def beam_kg(self) -> float:
        return self.beam_mass_kg * self.mass_scale

    @property
    def leg_kg(self) -> float:
        return self.leg_mass_kg * self.mass_scale

    @property
    def link_kg(self) -> float:
        return self.link_mass_kg * self.mass_scale

    @property
    def wheel_kg(self) -> float:
        return self.wheel_pair_mass_kg * self.mass_scale

    @property
    def total_mass_kg(self) -> float:
        """The whole robot [kg]: beam, two legs, the lower link, two wheel pairs."""
        return self.beam_kg + 2.0 * self.leg_kg + self.link_kg + 2.0 * self.wheel_kg

    @property
    def static_wheel_load_n(self) -> float:
        """Normal force on each wheel pair at rest on four wheels, structure centred [N]: half the weight.

        At psi = 0 the CoG is exactly over the middle of the axles (the mechanism is symmetric), so each
        pair carries M g / 2. The trials compare touch-down forces against this.
        """
        return self.total_mass_kg * GRAVITY_MPS2 / 2.0

    @property
    def cog_shear_gain_m(self) -> float:
        """K [m]: the CoG sits K sin(psi) ahead of the middle of the axles, along the axle line."""
        L = self.leg_length_m
        moment = self.beam_kg * L + 2.0 * self.leg_kg * self.leg_cog_above_axle_m
        moment += self.link_kg * (L - self.link_below_pivot_m)
        return moment / self.total_mass_kg


class Terrain(NamedTuple):
    """Flat ground (z = 0) and a step: a block whose front face is at ``step_x_m`` [m] (world x), of height
    ``step_height_m`` [m] and depth ``step_depth_m`` [m]. Height 0: no step. ``friction`` for every surface."""

    step_height_m: float = 0.12
    step_x_m: float = 1.0
    step_depth_m: float = 2.0
    friction: float = TYRE_FRICTION

    def check(self) -> None:
        if not all(math.isfinite(v) for v in self):
            raise ValueError(f"terrain values must be finite: {self}")
        if self.step_height_m < 0.0 or self.step_depth_m <= 0.0 or self.friction <= 0.0:
            raise ValueError(f"step height >= 0, depth > 0 and friction > 0 required: {self}")


# Module-level defaults (both immutable, so one instance serves every caller): the robot, and a step of
# 1.2 x its wheel radius 1 m ahead of the start.
DEFAULT_BODY = StepperBody()
DEFAULT_TERRAIN = Terrain(step_height_m=1.2 * DEFAULT_BODY.wheel_radius_m)


# -- geometry the firmware's designers reason with ----------------------------------------------------------


def cog_in_axle_frame_m(body: StepperBody, psi_rad: float) -> tuple[float, float]:
    """(x, z) [m] of the whole robot's CoG relative to the middle of the axles, in the beam's frame.

    x along the axle line (forward), z perpendicular to it (up when level). Legs and link tilt by psi,
    the beam translates by L (sin psi, cos psi) over the axles; the wheels sit on the axle line.
    """
    M, L, s, c = body.total_mass_kg, body.leg_length_m, math.sin(psi_rad), math.cos(psi_rad)
    x = body.cog_shear_gain_m * s
    z = body.beam_kg * (L * c + body.beam_cog_above_pivots_m)
    z += 2.0 * body.leg_kg * body.leg_cog_above_axle_m * c
    z += body.link_kg * (L - body.link_below_pivot_m) * c
    return x, z / M


def balance_structure_angle_rad(body: StepperBody, pitch_rad: float, on: Literal["rear", "front"]) -> float:
    """The shear angle psi [rad] that puts the CoG straight above the ``on`` axle at beam pitch ``pitch_rad``
    (positive front up): the equilibrium of 2-wheeled mode. NaN if no psi in the shear range does.

    Solved by bisection on the CoG's horizontal offset from that axle, which rises monotonically with psi
    over the range.
    """
    half = body.wheelbase_m / 2.0
    sign = 1.0 if on == "rear" else -1.0
    c, s = math.cos(pitch_rad), math.sin(pitch_rad)

    def offset(psi: float) -> float:
        x, z = cog_in_axle_frame_m(body, psi)
        return (x + sign * half) * c - z * s  # world-horizontal CoG offset from the axle

    low, high = -body.struct_range_rad, body.struct_range_rad
    if offset(low) > 0.0 or offset(high) < 0.0:
        return math.nan
    for _ in range(60):
        mid = 0.5 * (low + high)
        if offset(mid) > 0.0:
            high = mid
        else:
            low = mid
    return 0.5 * (low + high)


def max_step_height_m(body: StepperBody, clearance_m: float = 0.02) -> float:
    """The highest step [m] the geometry passes with ``clearance_m`` under the lifted wheel.

    Balanced on the rear wheels at pitch theta the front wheel's lowest point is B sin(theta) above the
    ground; the highest theta whose balance angle is still inside the shear range (with the limit-switch
    margin) sets the height. Landing the rear on top needs a small nose-down balance on the front wheels,
    which is checked by :func:`rear_lift_structure_angle_rad`.
    """
    margin = body.struct_range_rad - body.struct_limit_switch_rad
    low, high = 0.0, math.radians(80.0)
    for _ in range(60):
        mid = 0.5 * (low + high)
        psi = balance_structure_angle_rad(body, mid, "rear")
        if math.isfinite(psi) and -margin <= psi <= margin:  # inside the shear range, short of the switches
            low = mid
        else:
            high = mid
    return body.wheelbase_m * math.sin(low) - clearance_m


def front_lift_pitch_rad(body: StepperBody, height_m: float) -> float:
    """Beam pitch [rad] (front up) on the rear wheels at which the front wheel's bottom is ``height_m`` up."""
    return math.asin(height_m / body.wheelbase_m)


def rear_lift_structure_angle_rad(body: StepperBody, clearance_m: float = 0.02) -> float:
    """psi [rad] balancing on the front wheels (on top of a step) with the rear wheel ``clearance_m`` above
    the step's top: pitch -asin(clearance / B), front down."""
    return balance_structure_angle_rad(body, -math.asin(clearance_m / body.wheelbase_m), "front")


# -- MJCF ----------------------------------------------------------------------------------------------------


def _f(value: float) -> str:
    return repr(float(value))


def _v(*values: float) -> str:
    return " ".join(_f(v) for v in values)


def _box_inertia(mass_kg: float, lx: float, ly: float, lz: float) -> tuple[float, float, float]:
    return (mass_kg * (ly**2 + lz**2) / 12.0, mass_kg * (lx**2 + lz**2) / 12.0, mass_kg * (lx**2 + ly**2) / 12.0)


def stepper_mjcf(
    body: StepperBody = DEFAULT_BODY,
    terrain: Terrain = DEFAULT_TERRAIN,
    *,
    timestep_s: float = PHYSICS_DT_S,
    lossless: bool = False,
) -> str:
    """The stepper on its terrain as an MJCF document.

    The model stands on four wheels at x = 0 (middle of the axles) with psi = 0 when qpos = 0. Actuators
    (in this order) ``tau_front``, ``tau_rear`` (wheel torques [N m], positive drives forward) and
    ``tau_struct`` (structure torque [N m], positive shears the CoG forward), all gear 1, unlimited: the
    motor limits are applied by the wrapper (plant_sim.stepper.mujoco_sim) like a driver would.
    ``lossless`` removes the gearbox friction and damping (the energy test); contacts still dissipate.
    Equality ``struct_lock`` (inactive) holds psi at its qpos0 value; the wrapper uses it while settling.
    """
    terrain.check()
    r, B, L = body.wheel_radius_m, body.wheelbase_m, body.leg_length_m
    contact = (
        f'condim="3" friction="{_v(terrain.friction, 0.005, 0.0001)}" '
        f'solref="{_v(CONTACT_TIMECONST_S, CONTACT_DAMPRATIO)}" solimp="{_v(*CONTACT_SOLIMP)}"'
    )
    coupling = f'solref="{_v(COUPLING_TIMECONST_STEPS * timestep_s, 1.0)}" solimp="0.99 0.999 0.001 0.5 2"'
    beam_inertia = _box_inertia(body.beam_kg, body.beam_length_m, body.beam_width_m, body.beam_height_m)
    beam_half = (body.beam_length_m / 2.0, body.beam_width_m / 2.0, body.beam_height_m / 2.0)
    # The beam box's bottom sits on the pivot line; its mass is not uniform (the battery lies low), so the
    # inertial carries the stated CoG height and the box is geometry only.
    beam_box_z = body.beam_height_m / 2.0
    link = _stepper_link(body, contact)
    step = _stepper_step(terrain, contact)
    return f"""<mujoco model="stepper">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="{_f(timestep_s)}" integrator="{INTEGRATOR}" cone="elliptic" iterations="{SOLVER_ITERATIONS}"
          tolerance="{_f(SOLVER_TOLERANCE)}" gravity="0 0 {_f(-GRAVITY_MPS2)}">
    <flag energy="enable"/>
  </option>
  <worldbody>
    <light pos="0 -2 3" dir="0 0.6 -0.8"/>
    <geom name="floor" type="plane" size="0 0 0.05" {_TERRAIN_BITS} {contact} rgba="0.8 0.8 0.8 1"/>
    {step}
    <body name="beam" pos="{_v(0.0, 0.0, r + L)}">
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="z" type="slide" axis="0 0 1"/>
      <joint name="pitch" type="hinge" axis="0 -1 0"/>
      <inertial pos="{_v(0.0, 0.0, body.beam_cog_above_pivots_m)}" mass="{_f(body.beam_kg)}"
                diaginertia="{_v(*beam_inertia)}"/>
      <geom name="beam" type="box" pos="{_v(0.0, 0.0, beam_box_z)}" size="{_v(*beam_half)}" {_PART_BITS} {contact}
            rgba="0.2 0.4 0.8 0.8"/>
      {_stepper_leg(body, "rear", -B / 2.0, contact, lossless, link)}
      {_stepper_leg(body, "front", B / 2.0, contact, lossless)}
    </body>
  </worldbody>
  <equality>
    <joint name="parallel_legs" joint1="leg_front" joint2="leg_rear" polycoef="0 1 0 0 0" {coupling}/>
    <joint name="parallel_link" joint1="link" joint2="leg_rear" polycoef="0 -1 0 0 0" {coupling}/>
    <joint name="struct_lock" joint1="leg_rear" active="false" {coupling}/>
  </equality>
  <actuator>
    <motor name="tau_front" joint="wheel_front" gear="1"/>
    <motor name="tau_rear" joint="wheel_rear" gear="1"/>
    <motor name="tau_struct" joint="leg_rear" gear="1"/>
  </actuator>
</mujoco>
"""


def _stepper_leg(body: StepperBody, name: str, x: float, contact: str, lossless: bool, extra: str = "") -> str:
    """A leg and its wheel pair as MJCF; the rear leg carries the structure motor's joint (range, losses)."""
    r, L = body.wheel_radius_m, body.leg_length_m
    wheel_damping = 0.0 if lossless else body.wheel_viscous_nm_per_radps
    wheel_friction = 0.0 if lossless else body.wheel_coulomb_nm
    struct_damping = 0.0 if lossless else body.struct_viscous_nm_per_radps
    struct_friction = 0.0 if lossless else body.struct_coulomb_nm
    # A wheel pair: two solid discs, m r^2 / 2 about the axle.
    wheel_iyy = body.wheel_kg * r**2 / 2.0
    wheel_inertia = (wheel_iyy / 2.0, wheel_iyy, wheel_iyy / 2.0)
    leg_iyy = body.leg_inertia_kgm2 * body.mass_scale
    leg_inertia = (leg_iyy, leg_iyy, leg_iyy / 10.0)
    leg_cog_z = -(L - body.leg_cog_above_axle_m)
    psi_max = body.struct_range_rad
    joint_extra = (
        f'range="{_v(-psi_max, psi_max)}" solreflimit="{_v(END_STOP_TIMECONST_S, 1.0)}" '
        f'damping="{_f(struct_damping)}" frictionloss="{_f(struct_friction)}" '
        f'armature="{_f(body.struct_armature_kgm2)}"'
        if name == "rear"
        else ""  # the front leg follows the rear one through the coupling; the motor sits at the rear
    )
    return f"""
      <body name="leg_{name}" pos="{_v(x, 0.0, 0.0)}">
        <joint name="leg_{name}" type="hinge" axis="0 1 0" {joint_extra}/>
        <inertial pos="{_v(0.0, 0.0, leg_cog_z)}" mass="{_f(body.leg_kg)}" diaginertia="{_v(*leg_inertia)}"/>
        <geom name="leg_{name}" type="capsule" fromto="{_v(0.0, 0.0, 0.0, 0.0, 0.0, -L)}"
              size="{_f(body.leg_radius_m)}" {_PART_BITS} {contact} rgba="0.5 0.5 0.55 1"/>
        <body name="wheel_{name}" pos="{_v(0.0, 0.0, -L)}">
          <joint name="wheel_{name}" type="hinge" axis="0 1 0" damping="{_f(wheel_damping)}"
                 frictionloss="{_f(wheel_friction)}" armature="{_f(body.wheel_armature_kgm2)}"/>
          <inertial pos="0 0 0" mass="{_f(body.wheel_kg)}" diaginertia="{_v(*wheel_inertia)}"/>
          <geom name="wheel_{name}" type="sphere" size="{_f(r)}" {_PART_BITS} {contact} group="3"
                rgba="0.15 0.15 0.15 1"/>
          <geom name="wheel_{name}_shape" type="cylinder" size="{_v(r, 0.02)}" zaxis="0 1 0" {_NO_COLLISION}
                rgba="0.15 0.15 0.15 1"/>
        </body>{extra}
      </body>"""


def _stepper_link(body: StepperBody, contact: str) -> str:
    """The link that keeps the legs parallel, hung below the rear pivot, as MJCF."""
    B = body.wheelbase_m
    link_iyy = body.link_kg * B**2 / 12.0
    link_inertia = (link_iyy / 20.0, link_iyy, link_iyy)
    link_z = -body.link_below_pivot_m
    return f"""
        <body name="link" pos="{_v(0.0, 0.0, link_z)}">
          <joint name="link" type="hinge" axis="0 1 0"/>
          <inertial pos="{_v(B / 2.0, 0.0, 0.0)}" mass="{_f(body.link_kg)}" diaginertia="{_v(*link_inertia)}"/>
          <geom name="link" type="capsule" fromto="{_v(0.0, 0.0, 0.0, B, 0.0, 0.0)}" size="{_f(body.link_radius_m)}"
                {_PART_BITS} {contact} rgba="0.6 0.6 0.65 1"/>
        </body>"""


def _stepper_step(terrain: Terrain, contact: str) -> str:
    """The step's box geom ("" without a step)."""
    h = terrain.step_height_m
    if not h > 0.0:  # height 0: no step
        return ""
    return (
        f'<geom name="step" type="box" pos="{_v(terrain.step_x_m + terrain.step_depth_m / 2.0, 0.0, h / 2.0)}" '
        f'size="{_v(terrain.step_depth_m / 2.0, 1.0, h / 2.0)}" {_TERRAIN_BITS} {contact} rgba="0.6 0.55 0.5 1"/>'
    )
