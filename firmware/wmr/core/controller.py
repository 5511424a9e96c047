"""The wmr firmware's control step: estimator, path generator, tracker and failsafe, one tick at a time.

``control_step(state, inputs, trajectory, config, dt_s) -> (state, command, telemetry, events)`` is pure:
the shell (firmware.wmr.node) feeds it the tick's decoded CAN measurements and a sensor-fault flag, and
sends the command it returns. Modes are one Enum and one transition function:

    IDLE --start--> TRACKING --trajectory ends--> HOLDING (tracks the final rest posture)
    any --sensor fault--> FAILSAFE (zero torque, driver disabled; latched until reset)
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

from firmware.common.core.tracking_error import Posture
from firmware.wmr.core.estimator import (
    EncoderGyroSample,
    EstimatorParams,
    EstimatorState,
    body_velocity,
    estimator_step,
    initial_state,
)
from firmware.wmr.core.kanayama import KanayamaGains, kanayama_torques
from firmware.wmr.core.model import NominalWmr, accelerations
from firmware.wmr.core.vsc import Reference, VscGains, vsc_torques


class WmrMode(enum.Enum):
    IDLE = 0
    TRACKING = 1
    HOLDING = 2
    FAILSAFE = 3


class TrajectoryLike(Protocol):
    duration_s: float

    def sample(self, t_s: float) -> Reference: ...


@dataclass(frozen=True)
class WmrControllerConfig:
    controller: str = "vsc"  # "vsc" or "kanayama"
    vsc: VscGains = field(default_factory=VscGains)
    kanayama: KanayamaGains | None = None
    model: NominalWmr = field(default_factory=NominalWmr)
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    torque_limit_nm: float = 10.0
    start_delay_s: float = 0.5  # standstill before the trajectory starts: the gyro bias is learnt here
    start_pose: Posture = field(default_factory=lambda: Posture(0.0, 0.0, 0.0))  # known pose at tick 0

    def __post_init__(self) -> None:
        if self.controller not in ("vsc", "kanayama"):
            raise ValueError(f"controller must be 'vsc' or 'kanayama', not {self.controller!r}")
        if self.controller == "kanayama" and self.kanayama is None:
            raise ValueError("the kanayama controller needs KanayamaGains")
        if not (math.isfinite(self.torque_limit_nm) and self.torque_limit_nm > 0):
            raise ValueError(f"torque limit must be positive, not {self.torque_limit_nm}")


class ControllerState(NamedTuple):
    mode: WmrMode
    estimator: EstimatorState
    start_tick: int
    tau_r_nm: float  # the command in force
    tau_l_nm: float
    # What the nominal model predicts the command in force does to the wheels [rad/s^2]: the
    # observer's prediction for the next tick (computed with the H and G that made the command).
    wheel_accel_r_radps2: float = 0.0
    wheel_accel_l_radps2: float = 0.0


class ControlInputs(NamedTuple):
    tick: int
    enc_r_counts: int
    enc_l_counts: int
    gyro_radps: float
    sensor_fault: bool = False  # the inputs cannot be trusted (or the loop overran): FAILSAFE
    fault_reason: str = ""  # what the fault is, one line (for the vehicle's STATUSTEXT)


class WheelCommand(NamedTuple):
    enable: bool
    tau_r_nm: float
    tau_l_nm: float
    brake: bool = False  # with enable False: the driver shorts the windings (stops the wheels) instead of coasting


class Telemetry(NamedTuple):
    """What one tick computed, for telemetry and run records (SI units)."""

    tick: int
    mode: WmrMode
    t_s: float  # trajectory time
    reference: Reference
    posture: Posture
    v_mps: float
    w_radps: float
    beta_rad: float
    p_ec: Posture
    v_e_mps: float
    w_e_radps: float
    s: tuple[float, float]
    tau_r_nm: float
    tau_l_nm: float


def initial_controller_state(config: WmrControllerConfig) -> ControllerState:
    pose = config.start_pose
    return ControllerState(WmrMode.IDLE, initial_state(pose.x_m, pose.y_m, pose.theta_rad), 0, 0.0, 0.0)


def next_mode(mode: WmrMode, *, start: bool, finished: bool, sensor_fault: bool) -> WmrMode:
    """The mode transition function (see the module docstring)."""
    if sensor_fault or mode is WmrMode.FAILSAFE:
        return WmrMode.FAILSAFE
    if mode is WmrMode.IDLE:
        return WmrMode.TRACKING if start else WmrMode.IDLE
    if mode is WmrMode.TRACKING and finished:
        return WmrMode.HOLDING
    return mode


def _wheel_accelerations(model: NominalWmr, terms: tuple, tau_r: float, tau_l: float) -> tuple[float, float]:
    v_dot, w_dot = accelerations(*terms, tau_r, tau_l)
    half, r = model.half_track_m, model.r
    return (v_dot + half * w_dot) / r, (v_dot - half * w_dot) / r


def control_step(
    state: ControllerState,
    inputs: ControlInputs,
    trajectory: TrajectoryLike,
    config: WmrControllerConfig,
    dt_s: float,
) -> tuple[ControllerState, WheelCommand, Telemetry, tuple[str, ...]]:
    """One tick of a scenario: the trajectory starts by itself after ``start_delay_s`` and ends in HOLDING."""
    start_tick = inputs.tick if state.mode is WmrMode.IDLE else state.start_tick
    # Trajectory time as a whole number of periods times dt_s, the same float on every run and replay.
    t_s = (inputs.tick - start_tick - round(config.start_delay_s / dt_s)) * dt_s
    mode = next_mode(state.mode, start=True, finished=t_s > trajectory.duration_s, sensor_fault=inputs.sensor_fault)
    events: tuple[str, ...] = ()
    if mode is not state.mode:
        events = (f"mode {state.mode.name} -> {mode.name} at tick {inputs.tick}",)
    reference = trajectory.sample(max(0.0, t_s))
    if start_tick != state.start_tick:
        state = state._replace(start_tick=start_tick)
    new_state, command, telemetry = tracker_step(state, inputs, reference, t_s, mode, True, config, dt_s)
    return new_state, command, telemetry, events


def tracker_step(
    state: ControllerState,
    inputs: ControlInputs,
    reference: Reference,
    t_s: float,
    mode: WmrMode,
    enable: bool,
    config: WmrControllerConfig,
    dt_s: float,
) -> tuple[ControllerState, WheelCommand, Telemetry]:
    """Estimate, run the tracker on ``reference``, saturate, and report; the caller chose mode and reference.

    ``enable`` False (disarmed) or ``mode`` FAILSAFE: the estimator runs on, the command is zero with the
    driver disabled. ``t_s`` is the reference's time, for telemetry only.
    """
    est_params = config.estimator
    sample = EncoderGyroSample(
        inputs.enc_r_counts,
        inputs.enc_l_counts,
        inputs.gyro_radps,
        state.wheel_accel_r_radps2,
        state.wheel_accel_l_radps2,
    )
    estimate = estimator_step(state.estimator, sample, est_params, dt_s)
    posture = Posture(estimate.x_m, estimate.y_m, estimate.theta_rad)
    v_c, w_c = body_velocity(estimate, est_params)

    terms = config.model.terms(estimate.beta_rad, v_c, w_c)
    if config.controller == "vsc":
        out = vsc_torques(reference, posture, v_c, w_c, estimate.beta_rad, config.vsc, config.model, terms)
        tau_r, tau_l, p_ec, v_e, w_e, s = out
    else:
        k_out = kanayama_torques(reference, posture, v_c, w_c, estimate.beta_rad, config.kanayama, config.model)
        tau_r, tau_l, p_ec = k_out.tau_r_nm, k_out.tau_l_nm, k_out.p_ec
        v_e, w_e, s = v_c - reference.v_mps, reference.w_radps - w_c, (math.nan, math.nan)

    limit = config.torque_limit_nm
    if mode is WmrMode.FAILSAFE or not enable:
        command = WheelCommand(False, 0.0, 0.0, brake=True)  # disarmed or failed: the wheels brake
    else:
        command = WheelCommand(True, max(-limit, min(limit, tau_r)), max(-limit, min(limit, tau_l)))
    acc_r, acc_l = _wheel_accelerations(config.model, terms, command.tau_r_nm, command.tau_l_nm)
    new_state = ControllerState(mode, estimate, state.start_tick, command.tau_r_nm, command.tau_l_nm, acc_r, acc_l)
    telemetry = Telemetry(
        inputs.tick,
        mode,
        t_s,
        reference,
        posture,
        v_c,
        w_c,
        estimate.beta_rad,
        p_ec,
        v_e,
        w_e,
        s,
        command.tau_r_nm,
        command.tau_l_nm,
    )
    return new_state, command, telemetry
