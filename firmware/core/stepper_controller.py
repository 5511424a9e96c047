"""The stepper's control step: what the firmware runs each tick between the CAN frames in and out.

Pure and tick-driven (DESIGN.md): raw encoder counters and the gyro sample in, three motor torques and
the enable bits out, with the tick's telemetry. It owns the shell-free parts the CAN node must not hold:

- **odometry**: the three 16-bit counters unwrapped into angles (wheel angles against their legs; the
  shear absolute: the structure encoder is homed at psi = 0 and its counter wraps every 115 deg, beyond
  the +-55 deg range, so the first reading is absolute);
- **attitude** (firmware.core.stepper_attitude): pitch from the gyro with its bias learnt at standstill on
  four wheels;
- **what drives the motors**: standing on four wheels, the wheels coast and the shear is held where it
  was (gravity feedforward and a PD); a traverse request runs firmware.core.stepper_traverse from there;
  lost sensors or a fault latch SAFE (firmware.core.stepper_modes.safe_output).

The reported mode follows the traverse's phase (the mode table's FOUR_WHEEL, SWING_UP, TWO_WHEEL, LANDING,
SAFE). Units: rad, rad/s, m, N m; pitch positive front up (protocol/vsbot.dbc).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from firmware.core import stepper_attitude as att
from firmware.core import stepper_balancer as bal
from firmware.core import stepper_swing_up as su
from firmware.core import stepper_traverse as tr
from firmware.core.stepper_modes import StepperMode, safe_output
from firmware.core.stepper_params import (
    NOMINAL,
    StepperParams,
    balance_pitch_rad,
    struct_gravity_torque_nm,
    unwrap_delta,
)

COUNTER_SPAN = 65536  # the DBC's 16-bit encoder counters

# The front tyre's clearance over the step top at the end of the swing-up (the paper's robot lifts the
# front "a little higher than the step"); 2 cm keeps the tyre clear of the edge through DRIVE.
LIFT_CLEARANCE_M = 0.02
# With the height left to be detected, lift for the tallest step the traverse has been validated on.
UNKNOWN_HEIGHT_LIFT_M = 0.12

ATTITUDE = att.AttitudeParams()
# The abort path: a pitch beyond this is no manoeuvre any more (the traverse peaks at ~31 deg nose up on the
# rear wheels, the swing-up's limit is its target + 10 deg): SAFE, every wheel coasting, as a crash check.
TIP_PITCH_RAD = math.radians(42.0)
HOLD_KP_NM_PER_RAD = 400.0  # the shear held on four wheels at rest (the traverse's own gains)
HOLD_KD_NM_PER_RADPS = 40.0

_PHASE_MODE = {
    tr.TraversePhase.APPROACH: StepperMode.FOUR_WHEEL,
    tr.TraversePhase.SWING_UP: StepperMode.SWING_UP,
    tr.TraversePhase.DRIVE: StepperMode.TWO_WHEEL,
    tr.TraversePhase.LAND: StepperMode.LANDING,
}


SHEAR_MARGIN_RAD = math.radians(5.0)  # room the balancer needs between a balance shear and the limit switch
MIN_FACE_AHEAD_M = tr.STANDOFF_GAP_M  # the approach's stand-off (front tyre to face) must lie ahead of the start
MAX_FACE_AHEAD_M = 20.0  # a step further away than this is not "the step ahead"


class TraverseRequest(NamedTuple):
    """Pass the step ahead: its face ``face_ahead_m`` in front of the front tyre [m]; ``height_m`` None:
    detect it from the encoders."""

    face_ahead_m: float
    height_m: float | None = None


def max_step_height_m(model: StepperParams = NOMINAL) -> float:
    """The highest step the geometry passes: balanced on the rear wheels at the largest shear short of the
    limit switch (less the balancer's margin), the front tyre's bottom B sin(pitch) up, less the clearance."""
    psi = model.struct_range_rad - model.struct_limit_switch_rad - SHEAR_MARGIN_RAD
    return model.wheelbase_m * math.sin(balance_pitch_rad(model, psi, "rear")) - LIFT_CLEARANCE_M


def traverse_refusal(
    state: StepperControllerState,
    request: TraverseRequest,
    model: StepperParams = NOMINAL,
    attitude_params: att.AttitudeParams = ATTITUDE,
) -> str | None:
    """Why ``request`` cannot start now (None: it can). The robot stays as it is when refused."""
    face, height = request.face_ahead_m, request.height_m
    if state.safe:
        return f"the robot is in SAFE ({state.safe_reason}); reset it first"
    if state.traverse is not None:
        return "a traverse is already running"
    if not (math.isfinite(face) and MIN_FACE_AHEAD_M <= face <= MAX_FACE_AHEAD_M):
        span = f"{MIN_FACE_AHEAD_M:g} to {MAX_FACE_AHEAD_M:g} m"
        return f"step face distance {face:g} m: give {span} ahead of the front tyre"
    if height is not None:
        limit = max_step_height_m(model)
        if not (math.isfinite(height) and 0.0 < height <= limit):
            return f"step height {height:g} m: the geometry passes steps above 0 up to {limit:.3f} m"
    if not state.started or not att.bias_learnt(state.attitude, attitude_params):
        seconds = attitude_params.bias_window_ticks / 1000.0
        return f"gyro bias not learnt yet: let the robot stand still on four wheels for {seconds:g} s"
    return None


class StepperInputs(NamedTuple):
    tick: int
    enc_front_counts: int  # STP_MOTOR_ENC, raw 16-bit counters
    enc_rear_counts: int
    enc_struct_counts: int
    gyro_radps: float  # GYRO.GyroRate_radps (valid and not saturated; else sensors_ok is False)
    sensors_ok: bool = True


class StepperCommand(NamedTuple):
    enable_wheels: bool
    enable_struct: bool
    front_nm: float
    rear_nm: float
    struct_nm: float


class StepperTelemetry(NamedTuple):
    tick: int
    mode: StepperMode
    phase: tr.TraversePhase | None  # None: no traverse running
    pitch_rad: float
    pitch_rate_radps: float
    psi_rad: float
    gyro_bias_radps: float
    four_wheels_down: bool  # what the controller expects (and lets the attitude use)
    rear_x_m: float  # rear axle odometry from the start, r (phi + psi - pitch)
    front_nm: float
    rear_nm: float
    struct_nm: float
    height_m: float  # the detected step height (NaN before the touch-down)
    step_face_x_m: float  # the step's face in the rear axle's odometry frame (NaN: no traverse)


class StepperControllerState(NamedTuple):
    started: bool = False
    counts: tuple[int, int, int] = (0, 0, 0)  # last (front, rear, struct) counters
    wheel_front_rad: float = 0.0
    wheel_rear_rad: float = 0.0
    psi_rad: float = 0.0
    psi_rate_radps: float = 0.0
    psi_hold_rad: float = 0.0
    attitude: att.AttitudeState = att.AttitudeState()
    four_wheels: bool = True
    reference_pitch_rad: float = 0.0
    traverse: tr.TraverseState | None = None
    traverse_params: tr.TraverseParams | None = None
    safe: bool = False
    safe_reason: str = ""

    @property
    def mode(self) -> StepperMode:
        if self.safe:
            return StepperMode.SAFE
        if self.traverse is None:
            return StepperMode.FOUR_WHEEL
        return _PHASE_MODE.get(self.traverse.phase, StepperMode.FOUR_WHEEL)


def absolute_shear_rad(counts: int, model: StepperParams = NOMINAL) -> float:
    """The shear [rad] of a structure counter reading: homed at psi = 0, the counter signed about it."""
    signed = (counts + COUNTER_SPAN // 2) % COUNTER_SPAN - COUNTER_SPAN // 2
    return signed * model.struct_rad_per_count


def traverse_params(request: TraverseRequest, model: StepperParams = NOMINAL) -> tr.TraverseParams:
    """The traverse for ``request`` from rest on four wheels (the rear axle's odometry starts at 0)."""
    height = request.height_m if request.height_m is not None else UNKNOWN_HEIGHT_LIFT_M
    target_pitch = math.asin(min(0.95, (height + LIFT_CLEARANCE_M) / model.wheelbase_m))
    return tr.TraverseParams(
        step_face_x_m=request.face_ahead_m + model.wheelbase_m + model.wheel_radius_m,
        swing_up=su.swing_up_params("rear", target_pitch, rise_duration_s=tr.RISE_DURATION_S),
        model=model,
    )


def initial_controller() -> StepperControllerState:
    return StepperControllerState()


def control_step(
    state: StepperControllerState,
    inputs: StepperInputs,
    request: TraverseRequest | None,
    dt_s: float,
    model: StepperParams = NOMINAL,
    attitude_params: att.AttitudeParams = ATTITUDE,
    armed: bool = True,
) -> tuple[StepperControllerState, StepperCommand, StepperTelemetry, tuple[str, ...]]:
    """One tick. ``request`` (at most one per tick) starts a traverse unless :func:`traverse_refusal` says why
    not; the refusal is then one of the events and the robot goes on as it was. Not ``armed``: every motor
    off (the estimates run on)."""
    counts = (inputs.enc_front_counts, inputs.enc_rear_counts, inputs.enc_struct_counts)
    if not state.started:
        psi = absolute_shear_rad(counts[2], model)
        state = state._replace(started=True, counts=counts, psi_rad=psi, psi_hold_rad=psi)
    d_front, d_rear, d_struct = (unwrap_delta(c, last) for c, last in zip(counts, state.counts, strict=True))
    psi = state.psi_rad + d_struct * model.struct_rad_per_count
    state = state._replace(
        counts=counts,
        wheel_front_rad=state.wheel_front_rad + d_front * model.wheel_rad_per_count,
        wheel_rear_rad=state.wheel_rear_rad + d_rear * model.wheel_rad_per_count,
        psi_rad=psi,
        psi_rate_radps=(psi - state.psi_rad) / dt_s,
    )
    events: list[str] = []
    still = d_front == 0 and d_rear == 0 and d_struct == 0
    attitude = att.attitude_step(
        state.attitude,
        att.AttitudeInputs(inputs.gyro_radps, state.four_wheels, still, state.reference_pitch_rad),
        attitude_params,
        dt_s,
    )
    state = state._replace(attitude=attitude)
    pitch_rate = inputs.gyro_radps - attitude.bias_radps

    if not inputs.sensors_ok and not state.safe:
        state = state._replace(safe=True, safe_reason="sensor frames lost")
        events.append("SAFE: sensor frames lost")
    if abs(attitude.pitch_rad) > TIP_PITCH_RAD and not state.safe:
        reason = f"tipping: pitch {math.degrees(attitude.pitch_rad):.0f} deg"
        state = state._replace(safe=True, safe_reason=reason)
        events.append(f"SAFE: {reason}")
    if request is not None:
        refusal = traverse_refusal(state, request, model, attitude_params)
        if refusal is not None:
            events.append(f"traverse refused: {refusal}")
        else:
            params = traverse_params(request, model)
            state = state._replace(traverse=tr.initial_traverse(), traverse_params=params)
            height = "detected" if request.height_m is None else f"{request.height_m:.3f} m"
            events.append(f"traverse: step face {request.face_ahead_m:.3f} m ahead, height {height}")

    if not armed:
        command = StepperCommand(False, False, 0.0, 0.0, 0.0)
        four_wheels, reference_pitch = state.four_wheels, state.reference_pitch_rad
    elif state.safe:
        out = safe_output(state.psi_rad, state.psi_rate_radps, inputs.sensors_ok)
        command = StepperCommand(*out)
        four_wheels, reference_pitch = state.four_wheels, state.reference_pitch_rad
    elif state.traverse is None:
        command = _hold(state, model)
        four_wheels, reference_pitch = True, 0.0
    else:
        assert state.traverse_params is not None
        before = state.traverse.phase
        t_inputs = tr.TraverseInputs(
            attitude.pitch_rad, pitch_rate, state.wheel_rear_rad, state.wheel_front_rad, state.psi_rad
        )
        traverse, out = tr.traverse_step(state.traverse, t_inputs, state.traverse_params, dt_s)
        state = state._replace(traverse=traverse)
        if traverse.phase is not before:
            events.append(f"traverse phase {before.name} -> {traverse.phase.name} at tick {inputs.tick}")
        command = StepperCommand(True, True, out.front_nm, out.rear_nm, out.struct_nm)
        four_wheels, reference_pitch = out.four_wheels_expected, out.reference_pitch_rad
    state = state._replace(four_wheels=four_wheels, reference_pitch_rad=reference_pitch)
    telemetry = StepperTelemetry(
        inputs.tick,
        state.mode,
        state.traverse.phase if state.traverse is not None else None,
        attitude.pitch_rad,
        pitch_rate,
        state.psi_rad,
        attitude.bias_radps,
        four_wheels,
        model.wheel_radius_m * (state.wheel_rear_rad + state.psi_rad - attitude.pitch_rad),
        command.front_nm,
        command.rear_nm,
        command.struct_nm,
        state.traverse.height_m if state.traverse is not None else math.nan,
        state.traverse_params.step_face_x_m if state.traverse_params is not None else math.nan,
    )
    return state, command, telemetry, tuple(events)


def _hold(state: StepperControllerState, model: StepperParams) -> StepperCommand:
    """At rest on four wheels: wheels coasting, the shear held where it was when the controller started."""
    torque = struct_gravity_torque_nm(model, state.psi_rad, state.attitude.pitch_rad, "rear")
    torque += HOLD_KP_NM_PER_RAD * (state.psi_hold_rad - state.psi_rad) - HOLD_KD_NM_PER_RADPS * state.psi_rate_radps
    low, high = bal.struct_torque_bounds_nm(model, state.psi_rate_radps)
    return StepperCommand(True, True, 0.0, 0.0, max(low, min(high, torque)))
