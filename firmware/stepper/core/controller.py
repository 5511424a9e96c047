"""The stepper's control step: what the firmware runs each tick between the CAN frames in and out.

Pure and tick-driven (docs/architecture.md): raw encoder counters and the gyro sample in, three motor torques
and the enable bits out, with the tick's telemetry. It owns the shell-free parts the CAN node must not hold:
odometry (the counters unwrapped, each axle's rolling speed), attitude (firmware.stepper.core.attitude), the
supervisor (firmware.stepper.core.modes, run every tick on the estimates, deciding the running mode that
telemetry and HEARTBEAT report) and what drives the motors (held on four wheels, the traverse
firmware.stepper.core.traverse, or SAFE's output). The traverse asks the supervisor for each transition
(:func:`traverse_request`); a refusal or any guard ends it in SAFE. How each part works:
docs/stepper.md, "The control step".

Units: rad, rad/s, m, m/s, N m; pitch positive front up (protocol/vsbot.dbc).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from firmware.stepper.core import attitude as att
from firmware.stepper.core import balancer as bal
from firmware.stepper.core import modes as sm
from firmware.stepper.core import swing_up as su
from firmware.stepper.core import traverse as tr
from firmware.stepper.core.modes import StepperMode, safe_output
from firmware.stepper.core.params import (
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
MODES = sm.ModeParams()
HOLD_KP_NM_PER_RAD = 400.0  # the shear held on four wheels at rest (the traverse's own gains)
HOLD_KD_NM_PER_RADPS = 40.0
# SAFE entered on two wheels with the sensors healthy: the descent first. Why: with the wheels coasting the
# robot fell over backwards onto its body in closed loop from the rise, DRIVE and LAND alike (an operator's
# abort, seed 0): an inverted pendulum has no passive safe state, and moving the shear with the wheels free
# pitches the beam up by reaction. A descent on the balancer alone got the front pair down without body
# contact, but stopping there tipped the robot back (the CoG is over the rear axle at the touch-down), and
# shearing forward with the axles held lifted the nose. So the descent is the traverse's own LAND and
# hand-over (firmware.stepper.core.traverse: the shear lowered on the balancer, the touch-down detector,
# then the axles held while the shear moves the CoG forward with the nose kept down), stopped before it
# would climb: then SAFE holds the robot where it stands on four wheels.
DESCENT_MAX_TICKS = (
    15_000  # a descent still going after 15 s is held where it is (the landing timeout's 10 s + the hand-over)
)
_DESCENT_END = (tr.TraversePhase.STANCE, tr.TraversePhase.CLIMB, tr.TraversePhase.ON_TOP)
# The axles' rolling speeds for the contact inference: one count a tick is 10 mm/s at the 0.1 m tyre, so
# they are low-passed (20 ms: still well inside the tyres' ~20 ms rebound and the machine's 0.2 s window).
SPEED_FILTER_S = 0.02


SHEAR_MARGIN_RAD = math.radians(5.0)  # room the balancer needs between a balance shear and the limit switch
MIN_FACE_AHEAD_M = tr.STANDOFF_GAP_M  # the approach's stand-off (front tyre to face) must lie ahead of the start
MAX_FACE_AHEAD_M = 20.0  # a step further away than this is not "the step ahead"


class TraverseRequest(NamedTuple):
    """Pass the step ahead: its face ``face_ahead_m`` in front of the front tyre [m]; ``height_m`` None:
    detect it from the encoders."""

    face_ahead_m: float
    height_m: float | None = None


# The step heights the traverse has passed in closed loop (vsbot stepper-trials' trials, seed 0, runs 0-2 a
# height; the traverse of 1a4ee63 unless said). Height left to be detected (the trials' way): 0.04 m passed
# but the height came out +10-17 mm off, 0.06 m failed one run of three (61b7f32), 0.08 m two of three
# (SAFE: tipped in the hand-over), 0.10 m passed 3/3 (5.8-5.9 s, height <= 3.6 mm off, but one touch-down
# at 2.55 x, over the 2 x target), 0.12 m 20/20, 0.14 m failed 3/3 (61b7f32: the lift is for
# UNKNOWN_HEIGHT_LIFT_M). Height given: 0.08 m passed 3/3 (one touch-down 4.0 x; 61b7f32), 0.10 m 3/3
# (touch-down <= 1.27 x), 0.14 m 3/3 (5.0-5.4 s), 0.16 m and 0.20 m failed every run (61b7f32, SAFE: the
# higher rise overshot past 44 deg of pitch). A low step fails since
# LAND comes down from the 0.12 m lift slowly and long (the touch-down detector, tuned on 0.12 m, then reads
# the wrong pause) and a high one since the rise to its higher pitch overshoots: the range accepted is the
# range that passed, not the geometry's (geometry_max_step_height_m). With LAND's pre-shift (323e750) 0.10 m
# detected still passes 3/3 (4.45-4.69 s, touch-down <= 1.69 x) but its height comes out +8.5-12.4 mm: the
# pre-shift starts ~2.5 cm above that top and the detector reads the balancer catching the fall. 0.11 m
# detected: 3/3, 4.50-4.88 s, touch-down <= 1.23 x, height -1.5..+2.4 mm; 0.10 m given (vsbot up): on top,
# height 99.6 mm. So a detected step starts at 0.11 m (the ± 5 mm target), a given one at 0.10 m.
MIN_STEP_HEIGHT_M = 0.10
MIN_DETECTED_STEP_HEIGHT_M = 0.11
MAX_GIVEN_STEP_HEIGHT_M = 0.14  # with the height from the mission
MAX_DETECTED_STEP_HEIGHT_M = UNKNOWN_HEIGHT_LIFT_M  # with the height left to be detected: what the lift is for


def geometry_max_step_height_m(model: StepperParams = NOMINAL) -> float:
    """The highest step the geometry could lift the front over: balanced on the rear wheels at the largest
    shear short of the limit switch (less the balancer's margin), the front tyre's bottom B sin(pitch) up,
    less the clearance (0.247 m for the nominal robot). The traverse has not passed steps that high."""
    psi = model.struct_range_rad - model.struct_limit_switch_rad - SHEAR_MARGIN_RAD
    return model.wheelbase_m * math.sin(balance_pitch_rad(model, psi, "rear")) - LIFT_CLEARANCE_M


def step_height_range_m(model: StepperParams = NOMINAL, detected: bool = False) -> tuple[float, float]:
    """(lowest, highest) step [m] the traverse passes: with the height given, or ``detected`` from the
    encoders (the lift then is for the tallest, UNKNOWN_HEIGHT_LIFT_M); never above the geometry's limit."""
    low = MIN_DETECTED_STEP_HEIGHT_M if detected else MIN_STEP_HEIGHT_M
    high = MAX_DETECTED_STEP_HEIGHT_M if detected else MAX_GIVEN_STEP_HEIGHT_M
    return low, min(high, geometry_max_step_height_m(model))


def max_step_height_m(model: StepperParams = NOMINAL) -> float:
    """The highest step [m] the traverse passes with its height given (see :func:`step_height_range_m`)."""
    return step_height_range_m(model)[1]


def step_height_refusal(height_m: float, model: StepperParams = NOMINAL, detected: bool = False) -> str | None:
    """Why a step ``height_m`` high is refused (None: accepted); ``detected``: its height left to the encoders."""
    low, high = step_height_range_m(model, detected)
    if math.isfinite(height_m) and low <= height_m <= high:
        return None
    how = "detected" if detected else "given"
    return (
        f"step height {height_m:g} m: the traverse passes steps from {low:.3f} up to {high:.3f} m (height {how}; "
        f"the geometry alone would lift the front up to {geometry_max_step_height_m(model):.3f} m, but other "
        "steps failed in closed loop, or their height was detected more than 5 mm off)"
    )


def gyro_bias_ready(state: StepperControllerState, attitude_params: att.AttitudeParams = ATTITUDE) -> bool:
    """The attitude estimate has learnt the gyro's bias (a window of standstill on four wheels)."""
    return state.started and att.bias_learnt(state.attitude, attitude_params)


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
    if state.mode is not StepperMode.FOUR_WHEEL:
        return f"the robot is in {state.mode.name}, not FOUR_WHEEL"
    if state.traverse is not None:
        return "a traverse is already running"
    if not (math.isfinite(face) and MIN_FACE_AHEAD_M <= face <= MAX_FACE_AHEAD_M):
        span = f"{MIN_FACE_AHEAD_M:g} to {MAX_FACE_AHEAD_M:g} m"
        return f"step face distance {face:g} m: give {span} ahead of the front tyre"
    if height is not None:
        refusal = step_height_refusal(height, model)
        if refusal is not None:
            return refusal
    if not gyro_bias_ready(state, attitude_params):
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
    step_height_m: float = math.nan  # the height the traverse was given (NaN: to be detected)
    modes: sm.ModeState = sm.ModeState()  # the supervisor
    front_x_m: float = math.nan  # each axle's odometry r (phi + psi - pitch) at the last tick
    rear_x_m: float = math.nan
    front_speed_mps: float = 0.0  # their rates, low-passed (SPEED_FILTER_S)
    rear_speed_mps: float = 0.0
    last_mode_inputs: sm.ModeInputs | None = None  # what the supervisor saw last (judges a reset in advance)
    descent: tr.TraverseState | None = None  # SAFE on two wheels: the traverse's LAND and hand-over first
    descent_ticks: int = 0
    safe_hold: sm.SafeHold | None = None  # SAFE on four wheels: where it holds the robot

    @property
    def mode(self) -> StepperMode:
        return self.modes.mode

    @property
    def safe(self) -> bool:
        return self.modes.mode is StepperMode.SAFE

    @property
    def safe_reason(self) -> str:
        return self.modes.reason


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


def ground_pitch_rad(
    state: StepperControllerState, pitch_rad: float, model: StepperParams = NOMINAL
) -> tuple[float, float]:
    """(pitch [rad] four wheels down imply here, span [rad] above it) for the supervisor's contact inference
    and its four-wheel tip guard. 0 on the floor and on top; with the front axle over the step (past its
    face) asin(h / B) where h is known (given, or detected at the touch-down), NaN where not; while the
    rear pair climbs the face anywhere from 0 up to the astride pitch."""
    traverse, params = state.traverse, state.traverse_params
    if traverse is None or params is None:
        return 0.0, 0.0  # standing where it started (or after SAFE ended a traverse): the floor
    phase = traverse.phase
    if phase in (tr.TraversePhase.APPROACH, tr.TraversePhase.ON_TOP):
        return 0.0, 0.0
    height = traverse.height_m if math.isfinite(traverse.height_m) else state.step_height_m
    astride = math.asin(max(-1.0, min(1.0, height / model.wheelbase_m))) if math.isfinite(height) else math.nan
    if phase is tr.TraversePhase.CLIMB:
        return 0.0, astride if math.isfinite(astride) else 0.0
    if phase in (tr.TraversePhase.TOUCHED_DOWN, tr.TraversePhase.STANCE):
        return astride, 0.0
    # SWING_UP, DRIVE, LAND: over the floor until the front axle is past the step's face.
    x_rel = state.rear_x_m - traverse.x0_m
    front_over_step = traverse.initialized and x_rel + model.wheelbase_m * math.cos(pitch_rad) > params.step_face_x_m
    return (astride if front_over_step else 0.0), 0.0


def traverse_request(before: tr.TraverseState, after: tr.TraverseState, params: tr.TraverseParams) -> sm.Request:
    """The supervisor's request a traverse tick ``before`` -> ``after`` makes (NO_REQUEST: none)."""
    if before.lift_tick < 0 <= after.lift_tick:  # the swing-up's SHEAR -> RISE hand-over: the first lift
        return sm.Request(sm.RequestKind.LIFT, params.swing_up.on, params.swing_up.target_pitch_rad)
    if after.phase is tr.TraversePhase.LAND and before.phase is not tr.TraversePhase.LAND:
        return sm.Request(sm.RequestKind.LAND)
    if after.phase is tr.TraversePhase.TOUCHED_DOWN and before.phase is not tr.TraversePhase.TOUCHED_DOWN:
        return sm.Request(sm.RequestKind.TOUCH_DOWN)
    return sm.NO_REQUEST


def reset_refusal(state: StepperControllerState, mode_params: sm.ModeParams = MODES) -> str | None:
    """Why the operator's RESET would be refused now (None: it would leave SAFE), judged on the last
    tick's estimates; the next tick judges it again (and reports a refusal as an event)."""
    if not state.safe:
        return "the robot is not in SAFE"
    if state.last_mode_inputs is None:
        return "no sensor sample yet"
    return sm.reset_refusal(state.modes, state.last_mode_inputs, mode_params)


def latch_safe(
    state: StepperControllerState, tick: int, reason: str, sensors_ok: bool = False
) -> tuple[StepperControllerState, tuple[str, ...]]:
    """SAFE now for a fault the shell sees (the sensor frames silent, the loop overrun, a second sender): the
    traverse ends; with ``sensors_ok`` (the fault is not in the sensors) one balancing descends as SAFE does."""
    modes, mode_events = sm.enter_safe(state.modes, tick, reason)
    texts = tuple(_mode_texts(mode_events, tick))
    state, events = _end_traverse_if_safe(state._replace(modes=modes), texts, sensors_ok)
    return (state if sensors_ok else state._replace(descent=None)), events


def _mode_texts(events: tuple[sm.ModeEvent, ...], tick: int) -> list[str]:
    return [f"mode {e.text} at tick {tick}" if e.kind == "mode" else f"{e.text} at tick {tick}" for e in events]


def _end_traverse_if_safe(
    state: StepperControllerState, events: tuple[str, ...], sensors_ok: bool = True, model: StepperParams = NOMINAL
) -> tuple[StepperControllerState, tuple[str, ...]]:
    """SAFE ends the traverse; one balancing on the rear wheels goes on as SAFE's descent (its LAND) unless
    the sensors fail or the shear is at its limit switch (the landing lowers it further: SAFE holds it)."""
    traverse = state.traverse
    if not state.safe or traverse is None:
        return state, events
    text = f"traverse ended in {traverse.phase.name}: SAFE ({state.safe_reason})"
    rise = traverse.phase is tr.TraversePhase.SWING_UP and traverse.swing_up.phase is not su.SwingUpPhase.SHEAR
    balancing = rise or traverse.phase in (tr.TraversePhase.DRIVE, tr.TraversePhase.LAND)
    inside = abs(state.psi_rad) <= model.struct_range_rad - model.struct_limit_switch_rad
    if not (balancing and sensors_ok and inside and state.traverse_params is not None):
        return state._replace(traverse=None), (*events, text)
    descent = traverse
    if traverse.phase is not tr.TraversePhase.LAND:
        balancer = traverse.swing_up.balancer
        balancer = balancer._replace(x_ref_m=balancer.x_m, speed_ref_mps=0.0)  # from where it stands
        descent = traverse._replace(
            phase=tr.TraversePhase.LAND,
            phase_ticks=0,
            falling_ticks=0,
            touch_count=0,
            touch_pitch_sum_rad=0.0,
            touch_balance_sum_rad=0.0,
            psi_ref_rad=state.psi_rad,
            swing_up=traverse.swing_up._replace(balancer=balancer),
        )
    descent = descent._replace(land_fast=False)  # SAFE lands slowly all the way (a rise may still be rolling)
    state = state._replace(traverse=None, descent=descent, descent_ticks=0)
    return state, (*events, f"{text}; coming down onto four wheels (the traverse's landing)")


def _descent_step(
    state: StepperControllerState, pitch_rate_radps: float, sensors_ok: bool, tick: int, dt_s: float
) -> tuple[StepperControllerState, tr.TraverseOutput | None, tuple[str, ...]]:
    """One tick of SAFE's descent: the traverse's output, or None once it is over (then SAFE holds)."""
    d, params = state.descent, state.traverse_params
    if d is None or params is None:
        return state, None, ()
    if not sensors_ok:
        return state._replace(descent=None), None, (f"SAFE descent abandoned: sensor fault at tick {tick}",)
    t_inputs = tr.TraverseInputs(
        state.attitude.pitch_rad, pitch_rate_radps, state.wheel_rear_rad, state.wheel_front_rad, state.psi_rad
    )
    descent, out = tr.traverse_step(d, t_inputs, params, dt_s)
    if descent.phase in _DESCENT_END or state.descent_ticks + 1 >= DESCENT_MAX_TICKS:
        why = "down" if descent.phase in _DESCENT_END else "timed out"
        return state._replace(descent=None), None, (f"SAFE descent {why}: held on four wheels at tick {tick}",)
    return state._replace(descent=descent, descent_ticks=state.descent_ticks + 1), out, ()


def control_step(
    state: StepperControllerState,
    inputs: StepperInputs,
    request: TraverseRequest | None,
    dt_s: float,
    model: StepperParams = NOMINAL,
    attitude_params: att.AttitudeParams = ATTITUDE,
    armed: bool = True,
    operator: sm.RequestKind = sm.RequestKind.NONE,
    mode_params: sm.ModeParams = MODES,
) -> tuple[StepperControllerState, StepperCommand, StepperTelemetry, tuple[str, ...]]:
    """One tick. ``request`` (at most one per tick) starts a traverse unless :func:`traverse_refusal` says why
    not; the refusal is then one of the events and the robot goes on as it was. ``operator``: ABORT (SAFE
    now) or RESET (leave SAFE, if its guard allows) for the supervisor. Not ``armed``: every motor off (the
    estimates and the supervisor run on).

    In order: the estimates (:func:`_estimate`), a traverse started, the manoeuvre's tick
    (:func:`_manoeuvre_step`), the supervisor (:func:`_supervise`), and the command it allows
    (:func:`_command`)."""
    state, pitch_rate = _estimate(state, inputs, model, attitude_params, dt_s)
    events: list[str] = []
    if request is not None:
        state = _start_traverse(state, request, model, attitude_params, events)
    state, out, asked = _manoeuvre_step(state, pitch_rate, armed, inputs.tick, dt_s, events)
    if operator is not sm.RequestKind.NONE:
        asked = sm.Request(operator)  # the operator's ABORT or RESET goes first
    state = _supervise(state, inputs, pitch_rate, asked, operator, attitude_params, model, mode_params, events)
    state, command, four_wheels = _command(state, inputs, out, pitch_rate, armed, model, dt_s, events)
    attitude = state.attitude
    telemetry = StepperTelemetry(
        inputs.tick,
        state.mode,
        state.traverse.phase if state.traverse is not None else None,
        attitude.pitch_rad,
        pitch_rate,
        state.psi_rad,
        attitude.bias_radps,
        four_wheels,
        state.rear_x_m,
        command.front_nm,
        command.rear_nm,
        command.struct_nm,
        state.traverse.height_m if state.traverse is not None else math.nan,
        state.traverse_params.step_face_x_m if state.traverse_params is not None else math.nan,
    )
    return state, command, telemetry, tuple(events)


def _estimate(
    state: StepperControllerState,
    inputs: StepperInputs,
    model: StepperParams,
    attitude_params: att.AttitudeParams,
    dt_s: float,
) -> tuple[StepperControllerState, float]:
    """The encoders unwrapped, the attitude and the rolling speeds updated; the gyro's pitch rate less its bias."""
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
    still = d_front == 0 and d_rear == 0 and d_struct == 0
    attitude = att.attitude_step(
        state.attitude,
        att.AttitudeInputs(inputs.gyro_radps, state.four_wheels, still, state.reference_pitch_rad),
        attitude_params,
        dt_s,
    )
    state = state._replace(attitude=attitude)
    pitch_rate = inputs.gyro_radps - attitude.bias_radps
    return _rolling_speeds(state, attitude.pitch_rad, model, dt_s), pitch_rate


def _start_traverse(
    state: StepperControllerState,
    request: TraverseRequest,
    model: StepperParams,
    attitude_params: att.AttitudeParams,
    events: list[str],
) -> StepperControllerState:
    """The operator's traverse request: started, or refused with the reason (one of ``events``)."""
    refusal = traverse_refusal(state, request, model, attitude_params)
    if refusal is not None:
        events.append(f"traverse refused: {refusal}")
        return state
    params = traverse_params(request, model)
    height = math.nan if request.height_m is None else request.height_m
    state = state._replace(traverse=tr.initial_traverse(), traverse_params=params, step_height_m=height)
    given = "detected" if request.height_m is None else f"{request.height_m:.3f} m"
    events.append(f"traverse: step face {request.face_ahead_m:.3f} m ahead, height {given}")
    return state


def _manoeuvre_step(
    state: StepperControllerState, pitch_rate: float, armed: bool, tick: int, dt_s: float, events: list[str]
) -> tuple[StepperControllerState, tr.TraverseOutput | None, sm.Request]:
    """The manoeuvre: its torques for this tick (None: no traverse runs), and the request its phase change makes."""
    if state.traverse is None or state.safe or not armed:
        return state, None, sm.NO_REQUEST
    assert state.traverse_params is not None
    before = state.traverse
    t_inputs = tr.TraverseInputs(
        state.attitude.pitch_rad, pitch_rate, state.wheel_rear_rad, state.wheel_front_rad, state.psi_rad
    )
    traverse, out = tr.traverse_step(before, t_inputs, state.traverse_params, dt_s)
    state = state._replace(traverse=traverse)
    if traverse.phase is not before.phase:
        events.append(f"traverse phase {before.phase.name} -> {traverse.phase.name} at tick {tick}")
    return state, out, traverse_request(before, traverse, state.traverse_params)


def _supervise(
    state: StepperControllerState,
    inputs: StepperInputs,
    pitch_rate: float,
    asked: sm.Request,
    operator: sm.RequestKind,
    attitude_params: att.AttitudeParams,
    model: StepperParams,
    mode_params: sm.ModeParams,
    events: list[str],
) -> StepperControllerState:
    """The supervisor's tick on the request ``asked``; SAFE for a manoeuvre it refuses, and the traverse ended
    (or turned into SAFE's descent) once in SAFE."""
    m_inputs = mode_inputs(state, inputs, pitch_rate, asked, attitude_params, model)
    modes, mode_events = sm.mode_step(state.modes, m_inputs, mode_params)
    state = state._replace(modes=modes, last_mode_inputs=m_inputs._replace(request=sm.NO_REQUEST))
    events.extend(_mode_texts(mode_events, inputs.tick))
    refused = any(e.kind == "refused" for e in mode_events)
    if refused and asked.kind in (sm.RequestKind.LIFT, sm.RequestKind.LAND, sm.RequestKind.TOUCH_DOWN):
        # The manoeuvre went where the supervisor does not follow: stop it, safely.
        modes, safe_events = sm.enter_safe(state.modes, inputs.tick, f"the traverse's {asked.kind.name} refused")
        state = state._replace(modes=modes)
        events.extend(_mode_texts(safe_events, inputs.tick))
    if (
        operator is sm.RequestKind.RESET
        and state.mode is StepperMode.FOUR_WHEEL
        and any(e.kind == "mode" for e in mode_events)
    ):
        state = state._replace(psi_hold_rad=state.psi_rad, safe_hold=None, descent=None)  # hold the shear there
    state, ended = _end_traverse_if_safe(state, (), inputs.sensors_ok, model)
    events.extend(ended)
    return state


def _command(
    state: StepperControllerState,
    inputs: StepperInputs,
    out: tr.TraverseOutput | None,
    pitch_rate: float,
    armed: bool,
    model: StepperParams,
    dt_s: float,
    events: list[str],
) -> tuple[StepperControllerState, StepperCommand, bool]:
    """The motors' command: off (disarmed), SAFE's descent or hold, the rest hold, or the manoeuvre's; with it
    whether four wheels are down and the pitch they imply (kept in the state for the attitude's next tick)."""
    if not armed:
        command = StepperCommand(False, False, 0.0, 0.0, 0.0)
        four_wheels, reference_pitch = state.four_wheels, state.reference_pitch_rad
    elif state.safe:
        state, descending, descent_events = _descent_step(state, pitch_rate, inputs.sensors_ok, inputs.tick, dt_s)
        events.extend(descent_events)
        if descending is not None:
            command = StepperCommand(True, True, descending.front_nm, descending.rear_nm, descending.struct_nm)
            four_wheels, reference_pitch = descending.four_wheels_expected, descending.reference_pitch_rad
        else:
            if state.safe_hold is None:  # SAFE on four wheels from here: held where it stands
                state = state._replace(safe_hold=sm.SafeHold(state.psi_rad, state.front_x_m, state.rear_x_m))
            assert state.safe_hold is not None
            command = StepperCommand(*safe_output(_safe_measured(state), state.safe_hold, inputs.sensors_ok, model))
            four_wheels, reference_pitch = state.four_wheels, state.reference_pitch_rad
    elif out is None:
        command = _hold(state, model)
        four_wheels, reference_pitch = True, 0.0
    else:
        command = StepperCommand(True, True, out.front_nm, out.rear_nm, out.struct_nm)
        four_wheels, reference_pitch = out.four_wheels_expected, out.reference_pitch_rad
    state = state._replace(four_wheels=four_wheels, reference_pitch_rad=reference_pitch)
    return state, command, four_wheels


def _safe_measured(state: StepperControllerState) -> sm.SafeMeasured:
    return sm.SafeMeasured(
        state.psi_rad,
        state.psi_rate_radps,
        state.attitude.pitch_rad,
        state.front_x_m,
        state.rear_x_m,
        state.front_speed_mps,
        state.rear_speed_mps,
    )


def mode_inputs(
    state: StepperControllerState,
    inputs: StepperInputs,
    pitch_rate_radps: float,
    request: sm.Request = sm.NO_REQUEST,
    attitude_params: att.AttitudeParams = ATTITUDE,
    model: StepperParams = NOMINAL,
) -> sm.ModeInputs:
    """The supervisor's view of this tick: the estimates (no ground truth) and the request."""
    pitch = state.attitude.pitch_rad
    ground, span = ground_pitch_rad(state, pitch, model)
    return sm.ModeInputs(
        tick=inputs.tick,
        pitch_rad=pitch,
        pitch_rate_radps=pitch_rate_radps,
        psi_rad=state.psi_rad,
        front_speed_mps=state.front_speed_mps,
        rear_speed_mps=state.rear_speed_mps,
        ground_pitch_rad=ground,
        sensors_ok=inputs.sensors_ok,
        bias_ready=att.bias_learnt(state.attitude, attitude_params),
        request=request,
        ground_span_rad=span,
    )


def _rolling_speeds(
    state: StepperControllerState, pitch_rad: float, model: StepperParams, dt_s: float
) -> StepperControllerState:
    """Each axle's odometry r (phi + psi - pitch) and its low-passed rate."""
    r = model.wheel_radius_m
    front_x = r * (state.wheel_front_rad + state.psi_rad - pitch_rad)
    rear_x = r * (state.wheel_rear_rad + state.psi_rad - pitch_rad)
    if not math.isfinite(state.rear_x_m):
        return state._replace(front_x_m=front_x, rear_x_m=rear_x)
    alpha = dt_s / (SPEED_FILTER_S + dt_s)
    front = state.front_speed_mps + alpha * ((front_x - state.front_x_m) / dt_s - state.front_speed_mps)
    rear = state.rear_speed_mps + alpha * ((rear_x - state.rear_x_m) / dt_s - state.rear_speed_mps)
    return state._replace(front_x_m=front_x, rear_x_m=rear_x, front_speed_mps=front, rear_speed_mps=rear)


def _hold(state: StepperControllerState, model: StepperParams) -> StepperCommand:
    """At rest on four wheels: wheels coasting, the shear held where it was when the controller started."""
    torque = struct_gravity_torque_nm(model, state.psi_rad, state.attitude.pitch_rad, "rear")
    torque += HOLD_KP_NM_PER_RAD * (state.psi_hold_rad - state.psi_rad) - HOLD_KD_NM_PER_RADPS * state.psi_rate_radps
    low, high = bal.struct_torque_bounds_nm(model, state.psi_rate_radps)
    return StepperCommand(True, True, 0.0, 0.0, max(low, min(high, torque)))
