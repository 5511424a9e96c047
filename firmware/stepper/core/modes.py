"""The stepper's running-mode transfer (paper 2): one Enum and one pure transition function, the supervisor
of the firmware's control step (firmware.stepper.core.controller runs it every tick).

    FOUR_WHEEL --lift(side, pitch)--> SWING_UP --caught--> TWO_WHEEL --land--> LANDING --touch-down--> FOUR_WHEEL
    any --abort / sensor fault / guard violated--> SAFE --reset (four wheels down, at rest)--> FOUR_WHEEL

The manoeuvre (firmware.stepper.core.traverse) drives the motors and asks for each transition; this machine
accepts or refuses it against what the estimates say (contact inferred from the encoders and the gyro only:
:func:`wheels_consistent`), and its guards end any mode in SAFE. Its parameters are the supervisor's
tolerances, not the manoeuvre's timing, so a faster or slower traverse must pass them unchanged. Each mode's
guards and the contact inference: docs/stepper.md, "The mode-transfer state machine".

Times are ticks (the plant's counter); angles rad, rates rad/s, speeds m/s. Pitch positive front up.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import NamedTuple

from firmware.stepper.core.params import (
    NOMINAL,
    StepperParams,
    WheelPair,
    balance_pitch_rad,
    balance_psi_rad,
    struct_gravity_torque_nm,
)


class StepperMode(enum.Enum):
    FOUR_WHEEL = 0
    SWING_UP = 1
    TWO_WHEEL = 2
    LANDING = 3
    SAFE = 4

    @property
    def balancing(self) -> bool:
        """The gyro balancer drives the wheels (two wheels down)."""
        return self in (StepperMode.TWO_WHEEL, StepperMode.LANDING)

    @property
    def four_wheels_expected(self) -> bool:
        """The attitude may use the ground's pitch and learn the bias (with contact confirmed)."""
        return self is StepperMode.FOUR_WHEEL


class RequestKind(enum.Enum):
    NONE = 0
    LIFT = 1  # 4 -> 2 on ``side`` to ``target_pitch_rad``
    LAND = 2  # 2 -> 4
    ABORT = 3
    RESET = 4  # leave SAFE
    TOUCH_DOWN = 5  # the manoeuvre's detector: the lifted pair is down (LANDING -> FOUR_WHEEL)


class Request(NamedTuple):
    kind: RequestKind = RequestKind.NONE
    side: WheelPair = "rear"
    target_pitch_rad: float = 0.0


NO_REQUEST = Request()


@dataclass(frozen=True)
class ModeParams:
    model: StepperParams = NOMINAL
    rest_rate_radps: float = 0.05  # |pitch rate| below this: not rotating
    rest_speed_mps: float = 0.02  # |rolling speed| below this: standing
    contact_pitch_tol_rad: float = math.radians(1.0)  # |pitch - ground pitch| for four wheels down
    contact_speed_tol_mps: float = 0.03  # |front - rear rolling speed| for four wheels down
    # The inference must hold this long. 200, not 50: the tyres' rebound dies out in ~20 ms, but a balancing
    # robot's swing passes a still point too (the pitch rate crossing zero, the lifted wheel then rolling
    # with the other): in the traverse's DRIVE (seed 0) the pitch dipped to 0.5 deg above a 0.12 m step's
    # astride pitch and the inference held for ~50 ticks with the front tyre in the air.
    contact_ticks: int = 200
    # A lift starts with the CoG over the ``side`` axle: the balance pitch of the measured shear on that pair
    # within this of the ground's pitch. It replaces a centred-shear window (5 deg): the lift is asked for at
    # the swing-up's hand-over, after the shear on four wheels, where the shear is -40 deg and its balance
    # pitch 2.5 deg (a centred shear balances at 32 deg: no lift starts from there).
    lift_balance_window_rad: float = math.radians(5.0)
    # Margin to the end stops that the balance shear of a target pitch must keep (limit switches + room to
    # regulate: the balancer needs a few degrees of shear either way).
    psi_margin_rad: float = math.radians(5.0)
    # SWING_UP -> TWO_WHEEL: |pitch - target| below this (3 deg before: the balancer rising leans off its
    # balance pitch as it moves, up to ~4 deg measured on two wheels, and the rise may drive) ...
    catch_window_rad: float = math.radians(5.0)
    catch_rate_radps: float = 0.5  # ... and |pitch rate| below this
    overshoot_rad: float = math.radians(10.0)  # SWING_UP past the target by this: it will tip over
    tip_margin_rad: float = math.radians(20.0)  # TWO_WHEEL / LANDING: this far off the balance pitch: tipping
    four_wheel_tip_rad: float = math.radians(10.0)  # FOUR_WHEEL: pitch this far off the ground's: not down
    # LAND accepted within this of the balance pitch (3 deg before): the balancer leans off its balance pitch
    # while its position loop moves and brakes the robot: 24.0-31.0 deg about 27.9 in the traverse's DRIVE
    # (seed 0), 2.2 deg off at its DRIVE -> LAND hand-over.
    land_window_rad: float = math.radians(6.0)
    # LAND refused only while the ``side`` pair drives or the pitch swings (the standstill bounds, 0.02 m/s
    # and 0.05 rad/s, refused the traverse's hand-over: it lands creeping forward at 0.08 m/s and hands over
    # below 0.05 m/s, 0.054 filtered, and a rise that drives hands over at up to 0.15 m/s).
    land_speed_mps: float = 0.25
    land_rate_radps: float = 0.3
    # TOUCH_DOWN accepted once the pitch has come down by this since LANDING began: the lift clears the step
    # by 2 cm (firmware.stepper.core.controller.LIFT_CLEARANCE_M, 4 deg at the 0.3 m wheelbase); a
    # touch-down reported before any descent is a misfired detector.
    touch_down_drop_rad: float = math.radians(1.0)
    # 5 s (2 s before, the traverse's own RISE: a catch at the end of the ramp would have timed out): the
    # supervisor bounds a swing-up that never gets there, not the manoeuvre's timing; the longest rise any
    # swing-up uses is 3 s (stepper_swing_up's default), plus the settling.
    swing_up_timeout_ticks: int = 5000
    # 10 s (6 s before, for a 30 deg descent at a 0.2 rad/s pitch ramp this machine no longer imposes): the
    # traverse lowers its shear at 0.1 rad/s, and lowering it from a 27.8 deg balance to the limit switch,
    # the lowest balance there is, takes 8.2 s; a landing still in the air after that has missed its ground.
    landing_timeout_ticks: int = 10_000


class ModeInputs(NamedTuple):
    """One tick's view of the robot (estimates from the encoders and the gyro; no ground truth)."""

    tick: int
    pitch_rad: float
    pitch_rate_radps: float
    psi_rad: float
    front_speed_mps: float  # r (phi_f + psi - pitch)' : the front axle's rolling speed if it is down
    rear_speed_mps: float
    ground_pitch_rad: float = 0.0  # the pitch four wheels down imply here (NaN: not known)
    sensors_ok: bool = True
    bias_ready: bool = True
    request: Request = NO_REQUEST
    ground_span_rad: float = 0.0  # four wheels down anywhere from ground_pitch_rad to ground_pitch_rad + this


class ModeState(NamedTuple):
    mode: StepperMode = StepperMode.FOUR_WHEEL
    side: WheelPair = "rear"
    target_pitch_rad: float = 0.0  # the balance pitch TWO_WHEEL holds
    entered_tick: int = 0
    contact_ticks: int = 0  # consecutive ticks of consistent four-wheel contact
    landing_start_pitch_rad: float = 0.0
    reason: str = ""  # why SAFE was entered


class ModeEvent(NamedTuple):
    """``kind`` "mode" (a transition; ``text`` the reason) or "refused" (a request and why)."""

    kind: str
    text: str
    mode: StepperMode


def _off_ground_rad(inputs: ModeInputs) -> float:
    """How far the pitch is from what four wheels down imply (NaN: the ground's pitch is not known)."""
    low = inputs.ground_pitch_rad
    high = low + max(0.0, inputs.ground_span_rad)
    return max(low - inputs.pitch_rad, inputs.pitch_rad - high, 0.0) if math.isfinite(low) else math.nan


def wheels_consistent(inputs: ModeInputs, params: ModeParams) -> bool:
    """This tick's encoders and gyro agree with four wheels on the ground."""
    off = _off_ground_rad(inputs)
    return (
        math.isfinite(off)
        and off <= params.contact_pitch_tol_rad
        and abs(inputs.pitch_rate_radps) <= params.rest_rate_radps
        and abs(inputs.front_speed_mps - inputs.rear_speed_mps) <= params.contact_speed_tol_mps
    )


def _enter(state: ModeState, mode: StepperMode, tick: int, text: str, **changes: object) -> tuple[ModeState, tuple]:
    new = state._replace(mode=mode, entered_tick=tick, **changes)
    return new, (ModeEvent("mode", f"{state.mode.name} -> {mode.name}: {text}", mode),)


def enter_safe(state: ModeState, tick: int, reason: str) -> tuple[ModeState, tuple[ModeEvent, ...]]:
    """SAFE now, for ``reason`` (the shell's own faults, e.g. the sensor frames silent; a refused request of
    the manoeuvre). Already SAFE: unchanged, no event."""
    if state.mode is StepperMode.SAFE:
        return state, ()
    return _enter(state, StepperMode.SAFE, tick, reason, reason=reason)


_safe = enter_safe


def _refuse(state: ModeState, text: str) -> tuple[ModeState, tuple]:
    return state, (ModeEvent("refused", text, state.mode),)


def _at_rest(inputs: ModeInputs, params: ModeParams, on: WheelPair | None = None) -> bool:
    """Not pitching and not rolling: both wheel pairs, or only the ``on`` pair (the lifted one spins free)."""
    speeds = {"front": inputs.front_speed_mps, "rear": inputs.rear_speed_mps}
    rolling = max(abs(v) for v in speeds.values()) if on is None else abs(speeds[on])
    return abs(inputs.pitch_rate_radps) <= params.rest_rate_radps and rolling <= params.rest_speed_mps


def lift_refusal(state: ModeState, inputs: ModeInputs, params: ModeParams) -> str | None:
    """Why a LIFT request is refused now, or None (guards of FOUR_WHEEL -> SWING_UP). ``state`` is the one
    before this tick: its contact count is the contact up to the previous tick."""
    req = inputs.request
    if state.mode is not StepperMode.FOUR_WHEEL:
        return f"lift refused: in {state.mode.name}, not FOUR_WHEEL"
    if not inputs.bias_ready:
        return "lift refused: gyro bias not learnt yet (stand still on four wheels first)"
    if not _at_rest(inputs, params):
        return "lift refused: the robot is moving"
    if state.contact_ticks < params.contact_ticks:
        return "lift refused: four-wheel contact not confirmed"
    ground = inputs.ground_pitch_rad
    over_axle = balance_pitch_rad(params.model, inputs.psi_rad, req.side) - ground
    if not abs(over_axle) <= params.lift_balance_window_rad:
        return (
            f"lift refused: shear {math.degrees(inputs.psi_rad):.1f} deg does not put the CoG over the "
            f"{req.side} axle (its balance pitch is {math.degrees(over_axle):.1f} deg off the ground's)"
        )
    psi = (
        balance_psi_rad(params.model, req.target_pitch_rad, req.side)
        if math.isfinite(req.target_pitch_rad)
        else math.nan
    )
    limit = params.model.struct_range_rad - params.psi_margin_rad
    if not (math.isfinite(psi) and abs(psi) <= limit):
        return f"lift refused: no shear balances {req.target_pitch_rad!r} rad on the {req.side} wheels"
    going_up = req.target_pitch_rad > ground if req.side == "rear" else req.target_pitch_rad < ground
    if not going_up:
        return "lift refused: the target pitch does not lift the other wheel pair"
    return None


def reset_refusal(state: ModeState, inputs: ModeInputs, params: ModeParams) -> str | None:
    """Why a RESET request is refused now, or None (guards of SAFE -> FOUR_WHEEL): sensors healthy, four
    wheels down (the contact count including this tick's) and at rest."""
    if state.mode is not StepperMode.SAFE:
        return f"reset refused: in {state.mode.name}, not SAFE"
    if not inputs.sensors_ok:
        return "reset refused: sensors failing"
    contact = state.contact_ticks + 1 if wheels_consistent(inputs, params) else 0
    if not (contact >= params.contact_ticks and _at_rest(inputs, params)):
        return "reset refused: four wheels not down and at rest"
    return None


def mode_step(state: ModeState, inputs: ModeInputs, params: ModeParams) -> tuple[ModeState, tuple[ModeEvent, ...]]:
    """The mode after this tick's inputs, and what happened (events for the shell to log).

    A transition the estimates make by themselves (caught, a touch-down by contact) does not swallow a
    request of the same tick: the request is then judged in the new mode."""
    new, events = _mode_step(state, inputs, params)
    automatic = events and events[-1].kind == "mode" and new.mode is not StepperMode.SAFE
    if automatic and inputs.request.kind is not RequestKind.NONE and new.mode is not state.mode:
        if _takes(state.mode, new.mode, inputs.request.kind):
            return new, events
        again, more = _mode_step(new._replace(contact_ticks=state.contact_ticks), inputs, params)
        return again, events + more
    return new, events


def _takes(before: StepperMode, after: StepperMode, kind: RequestKind) -> bool:
    """The transition ``before`` -> ``after`` is the one ``kind`` asks for (the request was accepted)."""
    return (before, after, kind) in {
        (StepperMode.FOUR_WHEEL, StepperMode.SWING_UP, RequestKind.LIFT),
        (StepperMode.TWO_WHEEL, StepperMode.LANDING, RequestKind.LAND),
        (StepperMode.LANDING, StepperMode.FOUR_WHEEL, RequestKind.TOUCH_DOWN),
        (StepperMode.SAFE, StepperMode.FOUR_WHEEL, RequestKind.RESET),
    }


def _mode_step(state: ModeState, inputs: ModeInputs, params: ModeParams) -> tuple[ModeState, tuple[ModeEvent, ...]]:
    """One tick of the supervisor: the contact count, then the current mode's guards (one function a mode)."""
    before = state
    contact = state.contact_ticks + 1 if wheels_consistent(inputs, params) else 0
    state = state._replace(contact_ticks=contact)
    down = contact >= params.contact_ticks
    mode, tick = state.mode, inputs.tick
    if mode is StepperMode.SAFE:
        return _in_safe(state, before, inputs, params)
    # Every other mode: the abort path first.
    fault = _abort_reason(inputs, params)
    if fault is not None:
        return _safe(state, tick, fault)
    if mode is StepperMode.FOUR_WHEEL:
        return _in_four_wheel(state, before, inputs, params)
    if mode is StepperMode.SWING_UP:
        return _in_swing_up(state, inputs, params)
    # TWO_WHEEL and LANDING: balancing.
    balance = balance_pitch_rad(params.model, inputs.psi_rad, state.side)
    if abs(inputs.pitch_rad - balance) > params.tip_margin_rad:
        return _safe(state, tick, "tipping: pitch far off the balance pitch")
    if mode is StepperMode.TWO_WHEEL:
        return _in_two_wheel(state, inputs, params, balance, down)
    return _in_landing(state, inputs, params, down)


def _in_safe(
    state: ModeState, before: ModeState, inputs: ModeInputs, params: ModeParams
) -> tuple[ModeState, tuple[ModeEvent, ...]]:
    if inputs.request.kind is RequestKind.RESET:
        refusal = reset_refusal(before, inputs, params)
        if refusal is not None:
            return _refuse(state, refusal)
        return _enter(state, StepperMode.FOUR_WHEEL, inputs.tick, "reset", reason="")
    return state, ()


def _abort_reason(inputs: ModeInputs, params: ModeParams) -> str | None:
    """Why any mode but SAFE goes to SAFE now, whatever it does (None: it need not)."""
    if not inputs.sensors_ok:
        return "sensor fault"
    if inputs.request.kind is RequestKind.ABORT:
        return "abort requested"
    if abs(inputs.psi_rad) > params.model.struct_range_rad - params.model.struct_limit_switch_rad:
        return f"shear {math.degrees(inputs.psi_rad):.1f} deg at its limit switch"
    return None


def _in_four_wheel(
    state: ModeState, before: ModeState, inputs: ModeInputs, params: ModeParams
) -> tuple[ModeState, tuple[ModeEvent, ...]]:
    req, tick = inputs.request, inputs.tick
    off = _off_ground_rad(inputs)
    if math.isfinite(off) and off > params.four_wheel_tip_rad:
        return _safe(state, tick, "pitch off the ground's on four wheels")
    if req.kind is RequestKind.LIFT:
        refusal = lift_refusal(before, inputs, params)
        if refusal is not None:
            return _refuse(state, refusal)
        return _enter(
            state, StepperMode.SWING_UP, tick, f"lift on the {req.side} wheels",
            side=req.side, target_pitch_rad=req.target_pitch_rad,
        )  # fmt: skip
    if req.kind is RequestKind.LAND:
        return _refuse(state, "land refused: already on four wheels")
    if req.kind is RequestKind.RESET:
        return _refuse(state, "reset refused: not in SAFE")
    return state, ()  # TOUCH_DOWN: the contact inference saw it first (LANDING -> FOUR_WHEEL)


def _up(state: ModeState) -> float:
    """The direction the pitch moves while lifting."""
    return 1.0 if state.side == "rear" else -1.0


def _in_swing_up(state: ModeState, inputs: ModeInputs, params: ModeParams) -> tuple[ModeState, tuple[ModeEvent, ...]]:
    req, tick = inputs.request, inputs.tick
    error = inputs.pitch_rad - state.target_pitch_rad
    if _up(state) * error > params.overshoot_rad:
        return _safe(state, tick, "swing-up overshot the balance pitch")
    if abs(error) <= params.catch_window_rad and abs(inputs.pitch_rate_radps) <= params.catch_rate_radps:
        return _enter(state, StepperMode.TWO_WHEEL, tick, "caught at the balance pitch")
    if tick - state.entered_tick > params.swing_up_timeout_ticks:
        return _safe(state, tick, "swing-up timed out")
    if req.kind is not RequestKind.NONE:
        return _refuse(state, f"{req.kind.name.lower()} refused: swinging up")
    return state, ()


def _in_two_wheel(
    state: ModeState, inputs: ModeInputs, params: ModeParams, balance: float, down: bool
) -> tuple[ModeState, tuple[ModeEvent, ...]]:
    req, tick = inputs.request, inputs.tick
    if down:
        return _enter(state, StepperMode.FOUR_WHEEL, tick, "unexpected touch-down")
    if req.kind is RequestKind.LAND:
        speed = inputs.rear_speed_mps if state.side == "rear" else inputs.front_speed_mps
        if abs(inputs.pitch_rate_radps) > params.land_rate_radps or abs(speed) > params.land_speed_mps:
            return _refuse(state, "land refused: the robot is moving")
        if abs(inputs.pitch_rad - balance) > params.land_window_rad:
            return _refuse(state, "land refused: not at the balance pitch")
        return _enter(state, StepperMode.LANDING, tick, "landing", landing_start_pitch_rad=inputs.pitch_rad)
    if req.kind is not RequestKind.NONE:
        return _refuse(state, f"{req.kind.name.lower()} refused: on two wheels")
    return state, ()


def _in_landing(
    state: ModeState, inputs: ModeInputs, params: ModeParams, down: bool
) -> tuple[ModeState, tuple[ModeEvent, ...]]:
    req, tick = inputs.request, inputs.tick
    if down:
        return _enter(state, StepperMode.FOUR_WHEEL, tick, "touch-down (contact)")
    if req.kind is RequestKind.TOUCH_DOWN:
        if _up(state) * (state.landing_start_pitch_rad - inputs.pitch_rad) < params.touch_down_drop_rad:
            return _refuse(state, "touch-down refused: the pitch has not come down since the landing began")
        return _enter(state, StepperMode.FOUR_WHEEL, tick, "touch-down")
    if tick - state.entered_tick > params.landing_timeout_ticks:
        return _safe(state, tick, "landing timed out")
    if req.kind is not RequestKind.NONE:
        return _refuse(state, f"{req.kind.name.lower()} refused: landing")
    return state, ()


class SafeOutput(NamedTuple):
    enable_wheels: bool
    enable_struct: bool
    front_nm: float
    rear_nm: float
    struct_nm: float


class SafeHold(NamedTuple):
    """Where SAFE holds the robot: the shear (its reference and that's rate) and each axle's odometry
    r (phi + psi - pitch) [rad, rad/s, m]."""

    psi_rad: float
    front_x_m: float
    rear_x_m: float
    psi_rate_radps: float = 0.0


class SafeMeasured(NamedTuple):
    """This tick's estimates for SAFE's hold."""

    psi_rad: float
    psi_rate_radps: float
    pitch_rad: float
    front_x_m: float
    rear_x_m: float
    front_speed_mps: float
    rear_speed_mps: float


# SAFE's law on four wheels: stop and stay. Measured in closed loop (an operator's abort, seed 0) with the
# former law, the wheels coasting and a PD of 40 N m/rad and 10 N m s/rad limited to 15 N m bringing the
# shear back to 0 without gravity's term: the PD could not hold the beam's weight (21 N m at 45 deg), the
# shear sagged to its stop, and the robot fell over backwards onto its body from anywhere on two wheels;
# with gravity's term, moving the shear with the wheels free pitched the beam up by reaction, and astride the
# step's edge the coasting wheels rolled the robot back off it (the front pair then hit the floor at 9.8 x
# its static load). So both axles are held where they stood (a PD on each axle's odometry, the traverse's
# four-wheel hold gains) and the shear follows the reference ``hold`` gives (gravity fed forward, the hold's
# PD): the controller moves it slowly to put the CoG midway between the axles (just down from two wheels
# the CoG is over the rear axle and the robot would tip back). On two wheels the firmware first comes down
# onto four on the balancer (firmware.stepper.core.controller's SafeDescent): there is no passive safe state
# for an inverted pendulum.
SAFE_STRUCT_KP_NM_PER_RAD = 400.0
SAFE_STRUCT_KD_NM_PER_RADPS = 40.0
SAFE_STRUCT_LIMIT_NM = 30.0  # the motor's peak (the DBC's range)
SAFE_AXLE_KP_NM_PER_M = 300.0
SAFE_AXLE_KD_NM_PER_MPS = 30.0
SAFE_WHEEL_LIMIT_NM = 15.0  # the wheel drivers' limit (the DBC's range)


def safe_output(measured: SafeMeasured, hold: SafeHold, sensors_ok: bool, model: StepperParams = NOMINAL) -> SafeOutput:
    """SAFE's actuation on four wheels: the shear and both axles held where ``hold`` says, gravity's torque on
    the shear fed forward; every motor disabled when the encoders or the gyro are not trusted."""
    values = (*measured, *hold)
    if not (sensors_ok and all(math.isfinite(v) for v in values)):
        return SafeOutput(False, False, 0.0, 0.0, 0.0)
    psi, rate = measured.psi_rad, measured.psi_rate_radps
    struct = struct_gravity_torque_nm(model, psi, measured.pitch_rad, "rear")
    struct += SAFE_STRUCT_KP_NM_PER_RAD * (hold.psi_rad - psi) + SAFE_STRUCT_KD_NM_PER_RADPS * (
        hold.psi_rate_radps - rate
    )

    def axle(x_m: float, hold_m: float, speed_mps: float) -> float:
        torque = -SAFE_AXLE_KP_NM_PER_M * (x_m - hold_m) - SAFE_AXLE_KD_NM_PER_MPS * speed_mps
        return max(-SAFE_WHEEL_LIMIT_NM, min(SAFE_WHEEL_LIMIT_NM, torque))

    front = axle(measured.front_x_m, hold.front_x_m, measured.front_speed_mps)
    rear = axle(measured.rear_x_m, hold.rear_x_m, measured.rear_speed_mps)
    return SafeOutput(True, True, front, rear, max(-SAFE_STRUCT_LIMIT_NM, min(SAFE_STRUCT_LIMIT_NM, struct)))
