"""The stepper's 4 -> 2 swing-up (paper 2): shear the CoG over one axle, then rise with the balance.

The robot lifts its other wheel pair "making effective use of the driving torque of the motor which
changes the body's structure": the structure motor moves the CoG, not the wheels. One pure step function
(:func:`swing_up_step`), ticks counted in the state (no clock), three phases: SHEAR (four wheels down, the
shear on a minimum-jerk ramp until the CoG is nearly over the ``on`` axle), RISE (the gyro balancer takes
over near its operating point and its shear reference ramps to the target pitch's, while a velocity command
drives), BALANCED (the shear held at the target). Each phase and why it hands over there: docs/stepper.md,
"The swing-up".

Units: rad, rad/s, m, m/s, N m, s. Signs as in protocol/vsbot.dbc (pitch positive front up).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import NamedTuple

from firmware.stepper.core import balancer as bal
from firmware.stepper.core.params import NOMINAL, StepperParams, WheelPair, balance_psi_rad, struct_gravity_torque_nm


class SwingUpPhase(enum.Enum):
    SHEAR = 0
    RISE = 1
    BALANCED = 2


@dataclass(frozen=True)
class SwingUpParams:
    on: WheelPair
    target_pitch_rad: float
    balancer: bal.BalancerParams
    model: StepperParams = NOMINAL
    shear_duration_s: float = 2.5  # the CoG over the axle, from rest to rest
    # The hand-over shear balances at this pitch: the CoG still a little ahead of the axle, four wheels
    # down, the balancer starts this far below its equilibrium and its nose-up torque lifts the front.
    handover_pitch_rad: float = math.radians(2.5)
    rise_duration_s: float = 3.0  # psi from the hand-over to the target, from rest to rest
    liftoff_pitch_rad: float = math.radians(1.0)  # a rise this large hands over early
    # The axle hold on four wheels (wheel torque per axle error): 3 kN/m and 300 N s/m at the 0.1 m tyre.
    hold_kp_nm_per_m: float = 300.0
    hold_kd_nm_per_mps: float = 30.0
    psi_kp_nm_per_rad: float = 400.0
    psi_kd_nm_per_radps: float = 40.0
    speed_filter_s: float = 0.005

    @property
    def psi_lift_rad(self) -> float:
        """The hand-over shear: its two-wheeled equilibrium on ``on`` is ``handover_pitch_rad``."""
        return balance_psi_rad(self.model, self.handover_pitch_rad, self.on)

    @property
    def psi_target_rad(self) -> float:
        return balance_psi_rad(self.model, self.target_pitch_rad, self.on)


def swing_up_params(on: WheelPair, target_pitch_rad: float, **kwargs: float) -> SwingUpParams:
    """The swing-up onto ``on`` to ``target_pitch_rad`` with the balancer designed for ``on``."""
    params = SwingUpParams(on=on, target_pitch_rad=target_pitch_rad, balancer=bal.balancer_params(on), **kwargs)  # type: ignore[arg-type]
    if math.isnan(params.psi_target_rad):
        raise ValueError(f"no shear balances {target_pitch_rad} rad on the {on} wheels")
    return params


class SwingUpInputs(NamedTuple):
    pitch_rad: float  # attitude estimate
    pitch_rate_radps: float  # gyro minus its bias estimate
    wheel_rad: float  # unwrapped encoder angle of the ``on`` wheel pair against its leg
    psi_rad: float  # the shear, absolute
    # RISE and BALANCED: the balancer's velocity command [m/s], positive forward (the traverse drives
    # towards the step while it rises; 0: rise on the spot).
    speed_cmd_mps: float = 0.0


class SwingUpState(NamedTuple):
    phase: SwingUpPhase = SwingUpPhase.SHEAR
    initialized: bool = False
    phase_ticks: int = 0
    psi_from_rad: float = 0.0  # where the current phase's psi ramp started
    hold_x_m: float = 0.0  # the axle position held in SHEAR
    last_wheel_rad: float = 0.0
    last_psi_rad: float = 0.0
    wheel_rate_radps: float = 0.0
    psi_rate_radps: float = 0.0
    balancer: bal.BalancerState = bal.BalancerState()


class SwingUpOutput(NamedTuple):
    front_nm: float
    rear_nm: float
    struct_nm: float
    psi_ref_rad: float
    phase: SwingUpPhase
    wheel_saturated: bool


def initial_swing_up() -> SwingUpState:
    return SwingUpState()


def min_jerk(u: float) -> tuple[float, float]:
    """(s, ds/du) of the quintic 10u^3 - 15u^4 + 6u^5 on [0, 1], clamped outside: rest to rest."""
    if u <= 0.0:
        return 0.0, 0.0
    if u >= 1.0:
        return 1.0, 0.0
    return u**3 * (10.0 - 15.0 * u + 6.0 * u**2), 30.0 * u**2 * (1.0 - u) ** 2


def ramp_rad(start_rad: float, end_rad: float, elapsed_s: float, duration_s: float) -> tuple[float, float]:
    """(value [rad], rate [rad/s]) of a minimum-jerk ramp from ``start_rad`` to ``end_rad``."""
    s, ds = min_jerk(elapsed_s / duration_s)
    return start_rad + (end_rad - start_rad) * s, (end_rad - start_rad) * ds / duration_s


def swing_up_step(
    state: SwingUpState, inputs: SwingUpInputs, params: SwingUpParams, dt_s: float
) -> tuple[SwingUpState, SwingUpOutput]:
    """One tick of the swing-up: the new state and the motor torques [N m] with the shear reference."""
    model = params.model
    r = model.wheel_radius_m
    x = r * (inputs.wheel_rad + inputs.psi_rad - inputs.pitch_rad)
    if not state.initialized:
        state = SwingUpState(SwingUpPhase.SHEAR, True, 0, inputs.psi_rad, x, inputs.wheel_rad, inputs.psi_rad, 0.0, 0.0)
    alpha = dt_s / (params.speed_filter_s + dt_s)
    wheel_rate = state.wheel_rate_radps + alpha * (
        (inputs.wheel_rad - state.last_wheel_rad) / dt_s - state.wheel_rate_radps
    )
    psi_rate = state.psi_rate_radps + alpha * ((inputs.psi_rad - state.last_psi_rad) / dt_s - state.psi_rate_radps)
    state = state._replace(
        last_wheel_rad=inputs.wheel_rad,
        last_psi_rad=inputs.psi_rad,
        wheel_rate_radps=wheel_rate,
        psi_rate_radps=psi_rate,
    )

    if state.phase is SwingUpPhase.SHEAR:
        psi_lift = params.psi_lift_rad
        sign = 1.0 if psi_lift > state.psi_from_rad else -1.0
        reached = state.phase_ticks * dt_s >= params.shear_duration_s and sign * (inputs.psi_rad - psi_lift) >= -0.005
        lifting = abs(inputs.pitch_rad) > params.liftoff_pitch_rad
        if reached or lifting:
            state = state._replace(phase=SwingUpPhase.RISE, phase_ticks=0, psi_from_rad=inputs.psi_rad)
        else:
            psi_ref, psi_ref_rate = ramp_rad(
                state.psi_from_rad, psi_lift, state.phase_ticks * dt_s, params.shear_duration_s
            )
            speed = r * (wheel_rate + psi_rate - inputs.pitch_rate_radps)
            wanted = -params.hold_kp_nm_per_m * (x - state.hold_x_m) - params.hold_kd_nm_per_mps * speed
            low, high = bal.wheel_torque_bounds_nm(model, wheel_rate)
            wheel = max(low, min(high, wanted))
            struct = struct_gravity_torque_nm(model, inputs.psi_rad, inputs.pitch_rad, params.on)
            struct += wheel  # the wheel motor's reaction on its leg (generalized force -tau on psi)
            struct += params.psi_kp_nm_per_rad * (psi_ref - inputs.psi_rad)
            struct += params.psi_kd_nm_per_radps * (psi_ref_rate - psi_rate)
            s_low, s_high = bal.struct_torque_bounds_nm(model, psi_rate)
            struct = max(s_low, min(s_high, struct))
            front, rear = (0.0, wheel) if params.on == "rear" else (wheel, 0.0)
            state = state._replace(phase_ticks=state.phase_ticks + 1)
            return state, SwingUpOutput(front, rear, struct, psi_ref, SwingUpPhase.SHEAR, wheel != wanted)

    # RISE and BALANCED: the balancer, its shear reference on the ramp to the target.
    psi_ref, psi_ref_rate = ramp_rad(
        state.psi_from_rad, params.psi_target_rad, state.phase_ticks * dt_s, params.rise_duration_s
    )
    # The balancer's structure loop is a PD on psi alone; leading the reference by kd / kp times its rate
    # gives it the ramp's velocity reference.
    b = params.balancer
    lead = b.psi_kd_nm_per_radps / b.psi_kp_nm_per_rad * psi_ref_rate
    balancer_inputs = bal.BalancerInputs(
        inputs.pitch_rad,
        inputs.pitch_rate_radps,
        inputs.wheel_rad,
        inputs.psi_rad,
        psi_ref + lead,
        inputs.speed_cmd_mps,
    )
    balancer, out = bal.balancer_step(state.balancer, balancer_inputs, b, dt_s)
    phase = state.phase
    ticks = state.phase_ticks + 1
    if phase is SwingUpPhase.RISE and ticks * dt_s >= params.rise_duration_s:
        phase = SwingUpPhase.BALANCED
    state = state._replace(phase=phase, phase_ticks=ticks, balancer=balancer)
    return state, SwingUpOutput(out.front_nm, out.rear_nm, out.struct_nm, psi_ref, phase, out.wheel_saturated)
