"""The stepper's step traverse (paper 2 and its sequel), front half: up to the front wheels landed on top.

One pure step function (:func:`traverse_step`), its phases in the state, ticks counted (no clock, no I/O):

- **APPROACH** (four wheels): both wheel motors share one torque from a speed PI on the rear axle's speed
  (odometry x = r (phi + psi - pitch) from the rear encoder); the speed command comes from the distance to
  the stand-off (rear axle with the front tyre ``standoff_gap_m`` short of the face; the face's distance
  comes from the mission), ramped at ``approach_accel_mps2``. The structure motor holds psi with the gravity
  feedforward (struct_gravity_torque_nm), the wheel motors' reaction (their torque acts on the legs) and a
  PD. The stand-off is 0.25 m: the swing-up's RISE creeps ~0.19 m forward (its balancer), and with 0.05 m
  the front tyre struck the step's edge at 13 deg of pitch.
- **SWING_UP** (4 -> 2 onto the rear wheels): firmware.core.stepper_swing_up unchanged; its SHEAR -> RISE
  hand-over is the "first lift" (``lift_tick``). Four wheels are down during SHEAR, so the output lets the
  attitude use the ground's pitch until then. Left when it reports BALANCED.
- **DRIVE**: the swing-up's own balancer state goes on, the shear held at the swing-up's target, with a
  speed command from the distance to ``drive_x_m`` (rear tyre ``drive_gap_m`` short of the face, the
  front axle then ~0.1 m over the top). Left once within ``arrive_tolerance_m`` and nearly still.
- **LAND** (2 -> 4, soft): the balancer's shear reference is lowered at ``land_psi_rate_radps`` (with the
  swing-up's lead term), so its equilibrium pitch and the robot with it come down slowly (about
  0.09 rad/s: the front tyre descends at ~25 mm/s), creeping forward at ``land_speed_mps``. Touch-down,
  from the gyro only: armed once the pitch has been falling for ``arm_ticks`` (not the balancer's
  overshoot at the start), then the pitch rate above ``touch_rate_radps`` for ``touch_ticks`` ticks while
  the reference still goes down. The step height: h = B sin(pitch) (the axle line is parallel to the beam
  and B long at every shear; both tyres touch at radius r, so the axles are h apart), with the pitch
  taken as the balance pitch of the measured shear (structure encoder: the balancer holds the robot at
  its equilibrium while it descends) and averaged over the detection window; the gyro's integrated pitch
  gives ``gyro_height_m`` for comparison (it drifts with the gyro's bias walk over the ~6 s on two wheels).
- **TOUCHED_DOWN**: the balancer stays on the rear wheels, the shear held where the front touched.

Measured in closed loop (tests/integration/test_stepper_traverse.py, default step 0.12 m, seeds 0-5):
first lift to touch-down 6.28-6.51 s (the swing-up's RISE alone is 3 s, DRIVE ~2.4 s, LAND ~1 s); front
touch-down force before the detection 0.50-0.60 x the static wheel load; height +1.4..+2.4 mm from the
structure encoder (gyro: -5.8..+2.7 mm); no body contact; the front tyre untouched before LAND.

Not solved: the 2 -> 4 hand-over after the touch-down, and with it the rear's lift and landing. At the
touch-down the CoG sits over the rear axle (the balancer held it there), and statics say no wheel torque
can then load the front pair (moments about the rear contact: B cos(pitch) N = h f, and friction needs
mu h / (B cos(pitch)) >= 1: 0.39 here); only the shear can move the CoG forward, and shearing against
held wheels accelerates the beam forward by a ground force below the CoG, which lifts the nose. Tried:
holding the wheels (PD) with the shear at 0.1-0.2 rad/s (front lifts 1-4 deg and re-lands at up to
2.1 x the static load, or the robot tips back, depending on the touch-down's details), wheels free while
shearing, the balancer with its equilibrium frozen. TOUCHED_DOWN therefore keeps balancing: safe, but the
front pair then drifts off the step backwards (~0.4 m in 5 s) with the robot still balanced at ~24 deg;
the test stops 0.2 s after the detection (front force there up to 1.53 x the static load).

Units: rad, rad/s, m, m/s, N m. Signs as in protocol/vsbot.dbc (pitch positive front up).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import NamedTuple

from firmware.core import stepper_balancer as bal
from firmware.core import stepper_swing_up as su
from firmware.core.stepper_params import NOMINAL, StepperParams, balance_pitch_rad, struct_gravity_torque_nm


class TraversePhase(enum.Enum):
    APPROACH = 0
    SWING_UP = 1
    DRIVE = 2
    LAND = 3
    TOUCHED_DOWN = 4


@dataclass(frozen=True)
class TraverseParams:
    """``step_face_x_m``: the step's face ahead of the rear axle's start position [m] (from the mission)."""

    step_face_x_m: float
    swing_up: su.SwingUpParams
    model: StepperParams = NOMINAL
    standoff_gap_m: float = 0.25  # front tyre to the step face at the stand-off
    drive_gap_m: float = 0.06  # rear tyre to the step face when the front is landed
    # APPROACH: speed command from the distance, a speed PI on the rear axle, torque shared by both pairs.
    approach_speed_mps: float = 0.4
    approach_accel_mps2: float = 0.5
    approach_position_gain_per_s: float = 1.5
    speed_kp_nm_per_mps: float = 8.0  # 14 kg at 0.1 m: ~5 rad/s of speed bandwidth
    speed_ki_nm_per_m: float = 15.0
    # DRIVE: the balancer's speed command from the distance.
    drive_speed_mps: float = 0.3
    drive_position_gain_per_s: float = 1.2
    arrive_tolerance_m: float = 0.02
    arrive_speed_mps: float = 0.05
    # LAND.
    land_psi_rate_radps: float = -0.1
    land_speed_mps: float = 0.08  # creep forward while landing (lowering the shear alone moves the axle back)
    touch_rate_radps: float = -0.03
    touch_ticks: int = 10
    arm_ticks: int = 100
    psi_kp_nm_per_rad: float = 400.0
    psi_kd_nm_per_radps: float = 40.0
    speed_filter_s: float = 0.005
    balancer: bal.BalancerParams = field(init=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.step_face_x_m) and self.step_face_x_m > 0.0):
            raise ValueError(f"the step face must be a finite distance ahead, not {self.step_face_x_m} m")
        object.__setattr__(self, "balancer", self.swing_up.balancer)

    @property
    def standoff_x_m(self) -> float:
        """Rear axle at the stand-off: the front tyre ``standoff_gap_m`` short of the face."""
        m = self.model
        return self.step_face_x_m - m.wheelbase_m - m.wheel_radius_m - self.standoff_gap_m

    @property
    def drive_x_m(self) -> float:
        """Rear axle when the front lands: its tyre ``drive_gap_m`` short of the face."""
        return self.step_face_x_m - self.model.wheel_radius_m - self.drive_gap_m


class TraverseInputs(NamedTuple):
    pitch_rad: float  # attitude estimate
    pitch_rate_radps: float  # gyro minus its bias estimate
    wheel_rear_rad: float  # unwrapped encoder angles against the legs
    wheel_front_rad: float
    psi_rad: float  # the shear, absolute


class TraverseState(NamedTuple):
    phase: TraversePhase = TraversePhase.APPROACH
    tick: int = 0
    phase_ticks: int = 0
    initialized: bool = False
    x0_m: float = 0.0  # rear axle odometry at the start
    last_wheel_rad: float = 0.0
    last_psi_rad: float = 0.0
    wheel_rate_radps: float = 0.0
    psi_rate_radps: float = 0.0
    speed_ref_mps: float = 0.0
    speed_integral_m: float = 0.0
    psi_hold_rad: float = 0.0  # the shear held on four wheels / the start of a shear ramp
    swing_up: su.SwingUpState = su.SwingUpState()
    lift_tick: int = -1  # the swing-up's hand-over (first lift); -1 before
    touch_tick: int = -1
    touch_count: int = 0
    falling_ticks: int = 0  # LAND: ticks the pitch has been falling; the detector arms after arm_ticks
    touch_pitch_sum_rad: float = 0.0  # gyro pitch, summed over the detection window
    touch_balance_sum_rad: float = 0.0  # the balance pitch of the measured shear, summed likewise
    psi_ref_rad: float = 0.0
    height_m: float = math.nan  # the detected step height, from the structure encoder (balance pitch)
    gyro_height_m: float = math.nan  # the same from the gyro's integrated pitch (drifts: for comparison)


class TraverseOutput(NamedTuple):
    front_nm: float
    rear_nm: float
    struct_nm: float
    phase: TraversePhase
    four_wheels_expected: bool  # four wheels on flat ground (APPROACH, SHEAR): the attitude may use pitch 0


def initial_traverse() -> TraverseState:
    return TraverseState()


def _clip(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))


def _four_wheel_struct(
    params: TraverseParams, state: TraverseState, inputs: TraverseInputs, wheels_nm: float, psi_ref: float, rate: float
) -> float:
    model = params.model
    struct = struct_gravity_torque_nm(model, inputs.psi_rad, inputs.pitch_rad, "rear")
    struct += wheels_nm  # both wheel motors' reaction on the legs
    struct += params.psi_kp_nm_per_rad * (psi_ref - inputs.psi_rad)
    struct += params.psi_kd_nm_per_radps * (rate - state.psi_rate_radps)
    low, high = bal.struct_torque_bounds_nm(model, state.psi_rate_radps)
    return max(low, min(high, struct))


def _share(model: StepperParams, total_nm: float, wheel_rate_radps: float) -> float:
    low, high = bal.wheel_torque_bounds_nm(model, wheel_rate_radps)
    return max(low, min(high, total_nm / 2.0))


def traverse_step(
    state: TraverseState, inputs: TraverseInputs, params: TraverseParams, dt_s: float
) -> tuple[TraverseState, TraverseOutput]:
    """One tick: the new state and the three motor torques [N m]."""
    model = params.model
    r = model.wheel_radius_m
    x_abs = r * (inputs.wheel_rear_rad + inputs.psi_rad - inputs.pitch_rad)
    if not state.initialized:
        state = state._replace(
            initialized=True,
            x0_m=x_abs,
            last_wheel_rad=inputs.wheel_rear_rad,
            last_psi_rad=inputs.psi_rad,
            psi_hold_rad=inputs.psi_rad,
        )
    alpha = dt_s / (params.speed_filter_s + dt_s)
    wheel_rate = state.wheel_rate_radps + alpha * (
        (inputs.wheel_rear_rad - state.last_wheel_rad) / dt_s - state.wheel_rate_radps
    )
    psi_rate = state.psi_rate_radps + alpha * ((inputs.psi_rad - state.last_psi_rad) / dt_s - state.psi_rate_radps)
    state = state._replace(
        tick=state.tick + 1,
        phase_ticks=state.phase_ticks + 1,
        last_wheel_rad=inputs.wheel_rear_rad,
        last_psi_rad=inputs.psi_rad,
        wheel_rate_radps=wheel_rate,
        psi_rate_radps=psi_rate,
    )
    x = x_abs - state.x0_m
    speed = r * (wheel_rate + psi_rate - inputs.pitch_rate_radps)

    if state.phase is TraversePhase.APPROACH:
        wanted = _clip(params.approach_position_gain_per_s * (params.standoff_x_m - x), params.approach_speed_mps)
        step = params.approach_accel_mps2 * dt_s
        speed_ref = state.speed_ref_mps + _clip(wanted - state.speed_ref_mps, step)
        error = speed_ref - speed
        integral = state.speed_integral_m + error * dt_s
        total = params.speed_kp_nm_per_mps * error + params.speed_ki_nm_per_m * integral
        wheel = _share(model, total, wheel_rate)
        struct = _four_wheel_struct(params, state, inputs, 2.0 * wheel, state.psi_hold_rad, 0.0)
        state = state._replace(speed_ref_mps=speed_ref, speed_integral_m=integral)
        if abs(params.standoff_x_m - x) < params.arrive_tolerance_m and abs(speed) < params.arrive_speed_mps:
            state = state._replace(phase=TraversePhase.SWING_UP, phase_ticks=0)
        return state, TraverseOutput(wheel, wheel, struct, TraversePhase.APPROACH, True)

    if state.phase is TraversePhase.SWING_UP:
        su_inputs = su.SwingUpInputs(inputs.pitch_rad, inputs.pitch_rate_radps, inputs.wheel_rear_rad, inputs.psi_rad)
        sw, out = su.swing_up_step(state.swing_up, su_inputs, params.swing_up, dt_s)
        state = state._replace(swing_up=sw)
        if state.lift_tick < 0 and sw.phase is not su.SwingUpPhase.SHEAR:
            state = state._replace(lift_tick=state.tick)
        if sw.phase is su.SwingUpPhase.BALANCED:
            state = state._replace(phase=TraversePhase.DRIVE, phase_ticks=0, psi_ref_rad=params.swing_up.psi_target_rad)
        shear = sw.phase is su.SwingUpPhase.SHEAR  # four wheels still down: the attitude may use the ground
        return state, TraverseOutput(out.front_nm, out.rear_nm, out.struct_nm, TraversePhase.SWING_UP, shear)

    b = params.balancer
    if state.phase is TraversePhase.DRIVE:
        command = _clip(params.drive_position_gain_per_s * (params.drive_x_m - x), params.drive_speed_mps)
        bal_inputs = bal.BalancerInputs(
            inputs.pitch_rad, inputs.pitch_rate_radps, inputs.wheel_rear_rad, inputs.psi_rad, state.psi_ref_rad, command
        )
        balancer, out = bal.balancer_step(state.swing_up.balancer, bal_inputs, b, dt_s)
        state = state._replace(swing_up=state.swing_up._replace(balancer=balancer))
        if abs(params.drive_x_m - x) < params.arrive_tolerance_m and abs(speed) < params.arrive_speed_mps:
            state = state._replace(phase=TraversePhase.LAND, phase_ticks=0)
        return state, TraverseOutput(out.front_nm, out.rear_nm, out.struct_nm, TraversePhase.DRIVE, False)

    if state.phase is TraversePhase.LAND:
        rate = params.land_psi_rate_radps
        psi_ref = max(state.psi_ref_rad + rate * dt_s, -model.struct_range_rad + model.struct_limit_switch_rad)
        lead = b.psi_kd_nm_per_radps / b.psi_kp_nm_per_rad * rate
        bal_inputs = bal.BalancerInputs(
            inputs.pitch_rad,
            inputs.pitch_rate_radps,
            inputs.wheel_rear_rad,
            inputs.psi_rad,
            psi_ref + lead,
            params.land_speed_mps,
        )
        balancer, out = bal.balancer_step(state.swing_up.balancer, bal_inputs, b, dt_s)
        state = state._replace(swing_up=state.swing_up._replace(balancer=balancer), psi_ref_rad=psi_ref)
        falling = state.falling_ticks + (inputs.pitch_rate_radps < params.touch_rate_radps)
        state = state._replace(falling_ticks=falling)
        armed = falling >= params.arm_ticks  # the pitch must have come down first: not the balancer's overshoot
        if armed and inputs.pitch_rate_radps > params.touch_rate_radps:
            state = state._replace(
                touch_count=state.touch_count + 1,
                touch_pitch_sum_rad=state.touch_pitch_sum_rad + inputs.pitch_rad,
                touch_balance_sum_rad=state.touch_balance_sum_rad + balance_pitch_rad(model, inputs.psi_rad, "rear"),
            )
        else:
            state = state._replace(touch_count=0, touch_pitch_sum_rad=0.0, touch_balance_sum_rad=0.0)
        if state.touch_count >= params.touch_ticks:
            pitch = state.touch_balance_sum_rad / state.touch_count
            state = state._replace(
                phase=TraversePhase.TOUCHED_DOWN,
                phase_ticks=0,
                touch_tick=state.tick,
                height_m=model.wheelbase_m * math.sin(pitch),
                gyro_height_m=model.wheelbase_m * math.sin(state.touch_pitch_sum_rad / state.touch_count),
                psi_hold_rad=inputs.psi_rad,
                psi_ref_rad=inputs.psi_rad,
            )
        return state, TraverseOutput(out.front_nm, out.rear_nm, out.struct_nm, TraversePhase.LAND, False)

    # TOUCHED_DOWN: the balancer stays on the rear wheels with the shear held where the front pair touched
    # (its equilibrium is the landed pitch, the front pair resting on the step with a few newtons). Moving
    # the CoG forward onto the front pair from here is not solved yet (see the module docstring).
    bal_inputs = bal.BalancerInputs(
        inputs.pitch_rad, inputs.pitch_rate_radps, inputs.wheel_rear_rad, inputs.psi_rad, state.psi_hold_rad, 0.0
    )
    balancer, out = bal.balancer_step(state.swing_up.balancer, bal_inputs, b, dt_s)
    state = state._replace(swing_up=state.swing_up._replace(balancer=balancer))
    return state, TraverseOutput(out.front_nm, out.rear_nm, out.struct_nm, TraversePhase.TOUCHED_DOWN, False)
