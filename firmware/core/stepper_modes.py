"""The stepper's running-mode transfer (paper 2): one Enum and one pure transition function.

    FOUR_WHEEL --lift(side, pitch)--> SWING_UP --caught--> TWO_WHEEL --land--> LANDING --contact--> FOUR_WHEEL
    any --abort / sensor fault / guard violated--> SAFE --reset (four wheels down, at rest)--> FOUR_WHEEL

- **FOUR_WHEEL**: statically stable on four wheels; the structure motor holds psi. A lift request is
  accepted only with the gyro bias learnt, four wheels down (contact inferred, below), at rest, the shear
  near its centre, and a target pitch that some shear inside the range balances.
- **SWING_UP** (4 -> 2): the structure motor's torque shears the CoG over the ``side`` axle and the robot
  rises on it, the other pair lifting (the paper: "we make effective use of the driving torque of the
  motor which changes the body's structure"). Caught (-> TWO_WHEEL) once the pitch is within
  ``catch_window_rad`` of the target and the pitch rate below ``catch_rate_radps`` (the balancer can take
  it from there); an overshoot past the target or ``swing_up_timeout_ticks`` aborts.
- **TWO_WHEEL**: the gyro balancer (firmware.core.stepper_balancer) on the ``side`` wheels. Aborts when
  the pitch leaves the balance pitch by ``tip_margin_rad`` or the shear nears its end stops.
- **LANDING** (2 -> 4): the balancer's pitch reference is lowered at ``landing_rate_radps``
  (:func:`landing_pitch_ref_rad`) so the lifted wheel comes down at B x rate (0.3 m x 0.2 rad/s =
  0.06 m/s; the plant's tyres give 1.9 x the static load at 0.1 m/s, 1.5 x at 0.05). Touch-down is the
  contact inference holding for ``contact_ticks`` ticks.
- **SAFE**: wheels coast, the structure motor (if its encoder is trusted) brings psi back to 0 gently,
  which puts the CoG between the axles: a robot on two wheels comes down onto four. Latched until a reset
  request finds four wheels down, at rest, sensors healthy.

Contact inference (:func:`wheels_consistent`), from the encoders and the gyro only: four wheels are down
when the pitch equals the pitch the ground implies (0 on flat ground, asin(h / B) with the front pair on a
step of height h), the pitch rate is small, and both wheel pairs roll at the same speed (r (phi + psi -
pitch) differentiated: on the ground both axles move with the beam; a lifted wheel spins free).

Times are ticks (the plant's counter); angles rad, rates rad/s, speeds m/s. Pitch positive front up.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import NamedTuple

from firmware.core.stepper_params import NOMINAL, StepperParams, WheelPair, balance_pitch_rad, balance_psi_rad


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


class Request(NamedTuple):
    kind: RequestKind = RequestKind.NONE
    side: WheelPair = "rear"
    target_pitch_rad: float = 0.0


NO_REQUEST = Request()


@dataclass(frozen=True)
class ModeParams:
    model: StepperParams = NOMINAL
    period_s: float = 0.001  # the control period one tick stands for (the landing ramp is in seconds)
    rest_rate_radps: float = 0.05  # |pitch rate| below this: not rotating
    rest_speed_mps: float = 0.02  # |rolling speed| below this: standing
    contact_pitch_tol_rad: float = math.radians(1.0)  # |pitch - ground pitch| for four wheels down
    contact_speed_tol_mps: float = 0.03  # |front - rear rolling speed| for four wheels down
    contact_ticks: int = 50  # the inference must hold this long (the tyres' rebound dies out in ~20 ms)
    start_psi_window_rad: float = math.radians(5.0)  # a lift starts from a centred pantograph
    # Margin to the end stops that the balance shear of a target pitch must keep (limit switches + room to
    # regulate: the balancer needs a few degrees of shear either way).
    psi_margin_rad: float = math.radians(5.0)
    catch_window_rad: float = math.radians(3.0)  # SWING_UP -> TWO_WHEEL: |pitch - target| below this ...
    catch_rate_radps: float = 0.5  # ... and |pitch rate| below this
    overshoot_rad: float = math.radians(10.0)  # SWING_UP past the target by this: it will tip over
    tip_margin_rad: float = math.radians(20.0)  # TWO_WHEEL / LANDING: this far off the balance pitch: tipping
    four_wheel_tip_rad: float = math.radians(10.0)  # FOUR_WHEEL: pitch this far off the ground's: not down
    land_window_rad: float = math.radians(3.0)  # LAND accepted within this of the balance pitch
    landing_rate_radps: float = 0.2  # pitch reference descent in LANDING
    swing_up_timeout_ticks: int = 2000  # 2 s at 1 kHz
    landing_timeout_ticks: int = 6000  # a 30 deg descent at 0.2 rad/s takes 2.6 s


class ModeInputs(NamedTuple):
    """One tick's view of the robot (estimates from the encoders and the gyro; no ground truth)."""

    tick: int
    pitch_rad: float
    pitch_rate_radps: float
    psi_rad: float
    front_speed_mps: float  # r (phi_f + psi - pitch)' : the front axle's rolling speed if it is down
    rear_speed_mps: float
    ground_pitch_rad: float = 0.0  # the pitch four wheels down imply here
    sensors_ok: bool = True
    bias_ready: bool = True
    request: Request = NO_REQUEST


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


def wheels_consistent(inputs: ModeInputs, params: ModeParams) -> bool:
    """This tick's encoders and gyro agree with four wheels on the ground."""
    return (
        abs(inputs.pitch_rad - inputs.ground_pitch_rad) <= params.contact_pitch_tol_rad
        and abs(inputs.pitch_rate_radps) <= params.rest_rate_radps
        and abs(inputs.front_speed_mps - inputs.rear_speed_mps) <= params.contact_speed_tol_mps
    )


def landing_pitch_ref_rad(state: ModeState, tick: int, params: ModeParams, ground_pitch_rad: float) -> float:
    """The balancer's pitch reference in LANDING: from the pitch landing started at towards the ground's
    pitch at ``landing_rate_radps``, then held there (contact ends LANDING)."""
    elapsed_s = (tick - state.entered_tick) * params.period_s
    start = state.landing_start_pitch_rad
    step = params.landing_rate_radps * elapsed_s
    if start >= ground_pitch_rad:
        return max(ground_pitch_rad, start - step)
    return min(ground_pitch_rad, start + step)


def _enter(state: ModeState, mode: StepperMode, tick: int, text: str, **changes: object) -> tuple[ModeState, tuple]:
    new = state._replace(mode=mode, entered_tick=tick, **changes)
    return new, (ModeEvent("mode", f"{state.mode.name} -> {mode.name}: {text}", mode),)


def _safe(state: ModeState, tick: int, reason: str) -> tuple[ModeState, tuple]:
    return _enter(state, StepperMode.SAFE, tick, reason, reason=reason)


def _refuse(state: ModeState, text: str) -> tuple[ModeState, tuple]:
    return state, (ModeEvent("refused", text, state.mode),)


def _at_rest(inputs: ModeInputs, params: ModeParams, on: WheelPair | None = None) -> bool:
    """Not pitching and not rolling: both wheel pairs, or only the ``on`` pair (the lifted one spins free)."""
    speeds = {"front": inputs.front_speed_mps, "rear": inputs.rear_speed_mps}
    rolling = max(abs(v) for v in speeds.values()) if on is None else abs(speeds[on])
    return abs(inputs.pitch_rate_radps) <= params.rest_rate_radps and rolling <= params.rest_speed_mps


def lift_refusal(state: ModeState, inputs: ModeInputs, params: ModeParams) -> str | None:
    """Why a LIFT request is refused now, or None (guards of FOUR_WHEEL -> SWING_UP)."""
    req = inputs.request
    if state.mode is not StepperMode.FOUR_WHEEL:
        return f"lift refused: in {state.mode.name}, not FOUR_WHEEL"
    if not inputs.bias_ready:
        return "lift refused: gyro bias not learnt yet (stand still on four wheels first)"
    if not _at_rest(inputs, params):
        return "lift refused: the robot is moving"
    if state.contact_ticks < params.contact_ticks:
        return "lift refused: four-wheel contact not confirmed"
    if abs(inputs.psi_rad) > params.start_psi_window_rad:
        return f"lift refused: shear {math.degrees(inputs.psi_rad):.1f} deg, not centred"
    psi = (
        balance_psi_rad(params.model, req.target_pitch_rad, req.side)
        if math.isfinite(req.target_pitch_rad)
        else math.nan
    )
    limit = params.model.struct_range_rad - params.psi_margin_rad
    if not (math.isfinite(psi) and abs(psi) <= limit):
        return f"lift refused: no shear balances {req.target_pitch_rad!r} rad on the {req.side} wheels"
    going_up = (
        req.target_pitch_rad > inputs.ground_pitch_rad
        if req.side == "rear"
        else req.target_pitch_rad < inputs.ground_pitch_rad
    )
    if not going_up:
        return "lift refused: the target pitch does not lift the other wheel pair"
    return None


def mode_step(state: ModeState, inputs: ModeInputs, params: ModeParams) -> tuple[ModeState, tuple[ModeEvent, ...]]:
    """The mode after this tick's inputs, and what happened (events for the shell to log)."""
    contact = state.contact_ticks + 1 if wheels_consistent(inputs, params) else 0
    state = state._replace(contact_ticks=contact)
    down = contact >= params.contact_ticks
    mode, req, tick = state.mode, inputs.request, inputs.tick

    if mode is StepperMode.SAFE:
        if req.kind is RequestKind.RESET:
            if not inputs.sensors_ok:
                return _refuse(state, "reset refused: sensors failing")
            if not (down and _at_rest(inputs, params)):
                return _refuse(state, "reset refused: four wheels not down and at rest")
            return _enter(state, StepperMode.FOUR_WHEEL, tick, "reset", reason="")
        return state, ()

    # Every other mode: the abort path first.
    if not inputs.sensors_ok:
        return _safe(state, tick, "sensor fault")
    if req.kind is RequestKind.ABORT:
        return _safe(state, tick, "abort requested")

    if mode is StepperMode.FOUR_WHEEL:
        if abs(inputs.pitch_rad - inputs.ground_pitch_rad) > params.four_wheel_tip_rad:
            return _safe(state, tick, "pitch off the ground's on four wheels")
        if req.kind is RequestKind.LIFT:
            refusal = lift_refusal(state, inputs, params)
            if refusal is not None:
                return _refuse(state, refusal)
            return _enter(
                state, StepperMode.SWING_UP, tick, f"lift on the {req.side} wheels",
                side=req.side, target_pitch_rad=req.target_pitch_rad,
            )  # fmt: skip
        if req.kind is RequestKind.LAND:
            return _refuse(state, "land refused: already on four wheels")
        return state, ()

    error = inputs.pitch_rad - state.target_pitch_rad
    up = 1.0 if state.side == "rear" else -1.0  # the direction the pitch moves while lifting

    if mode is StepperMode.SWING_UP:
        if up * error > params.overshoot_rad:
            return _safe(state, tick, "swing-up overshot the balance pitch")
        if abs(error) <= params.catch_window_rad and abs(inputs.pitch_rate_radps) <= params.catch_rate_radps:
            return _enter(state, StepperMode.TWO_WHEEL, tick, "caught at the balance pitch")
        if tick - state.entered_tick > params.swing_up_timeout_ticks:
            return _safe(state, tick, "swing-up timed out")
        if req.kind is not RequestKind.NONE:
            return _refuse(state, f"{req.kind.name.lower()} refused: swinging up")
        return state, ()

    # TWO_WHEEL and LANDING: balancing.
    balance = balance_pitch_rad(params.model, inputs.psi_rad, state.side)
    if abs(inputs.pitch_rad - balance) > params.tip_margin_rad:
        return _safe(state, tick, "tipping: pitch far off the balance pitch")
    if abs(inputs.psi_rad) > params.model.struct_range_rad - params.model.struct_limit_switch_rad:
        return _safe(state, tick, "shear at its limit switch")

    if mode is StepperMode.TWO_WHEEL:
        if down:
            return _enter(state, StepperMode.FOUR_WHEEL, tick, "unexpected touch-down")
        if req.kind is RequestKind.LAND:
            if not _at_rest(inputs, params, state.side):
                return _refuse(state, "land refused: the robot is moving")
            if abs(error) > params.land_window_rad:
                return _refuse(state, "land refused: not at the balance pitch")
            return _enter(state, StepperMode.LANDING, tick, "landing", landing_start_pitch_rad=inputs.pitch_rad)
        if req.kind is not RequestKind.NONE:
            return _refuse(state, f"{req.kind.name.lower()} refused: on two wheels")
        return state, ()

    # LANDING
    if down:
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


SAFE_STRUCT_KP_NM_PER_RAD = 40.0  # gentle: the shear returns to 0 in about a second, no slam
SAFE_STRUCT_KD_NM_PER_RADPS = 10.0
SAFE_STRUCT_LIMIT_NM = 15.0  # half the motor's peak


def safe_output(psi_rad: float, psi_rate_radps: float, sensors_ok: bool) -> SafeOutput:
    """SAFE's actuation: wheels disabled (coasting); the shear driven gently back to 0 (CoG between the
    axles) if the structure encoder is trusted, otherwise every motor disabled."""
    if not (sensors_ok and math.isfinite(psi_rad) and math.isfinite(psi_rate_radps)):
        return SafeOutput(False, False, 0.0, 0.0, 0.0)
    torque = -SAFE_STRUCT_KP_NM_PER_RAD * psi_rad - SAFE_STRUCT_KD_NM_PER_RADPS * psi_rate_radps
    return SafeOutput(False, True, 0.0, 0.0, max(-SAFE_STRUCT_LIMIT_NM, min(SAFE_STRUCT_LIMIT_NM, torque)))
