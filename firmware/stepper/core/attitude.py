"""The stepper's pitch from its rate gyro, with the gyro bias estimated (paper 2 uses only the rate gyro).

Per tick (pure: ``attitude_step(state, inputs, params, dt_s) -> state``):

- **Integrate**: pitch += (gyro - bias estimate) dt. This is all there is on two wheels: the beam's pitch
  then has no other sensor, so the bias must already be known when the robot leaves four-wheeled mode.
- **Learn the bias at standstill on four wheels**: the beam does not turn, so the gyro reads its bias
  (plus noise): a running average with a time constant of ``bias_window_ticks``.
- **Complementary correction on four wheels** (optional, ``correction_time_constant_s``): with four
  wheels down the pitch is known from the geometry (0 on flat ground; asin(h / B) with one wheel pair on a
  step of height h: :func:`four_wheel_pitch_rad`), so the integrated pitch is pulled towards it, and the
  persistent part of that error (a bias the standstill average has not seen yet, e.g. while driving) is
  fed back into the bias estimate (a PI complementary filter).

Sign: pitch and gyro rate positive when the front rises (protocol/vsbot.dbc GYRO). Units rad, rad/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple


@dataclass(frozen=True)
class AttitudeParams:
    # Standstill average of the gyro: 500 samples at 1 kHz (0.5 s). The gyro's white noise (3 mrad/s per
    # sample) then leaves about 3e-3 / sqrt(2 x 500) = 0.1 mrad/s of bias error; its random walk
    # (1 mrad/s per sqrt(s)) moves the bias by 0.7 mrad/s in 0.5 s, so a longer window would lag it.
    bias_window_ticks: int = 500
    # The wheels must have stood still this long before the gyro counts as reading its bias (a robot
    # crossing zero speed is not at rest; rocking on its tyres dies out within ~20 ms).
    still_ticks_required: int = 50
    # Pull of the geometric pitch on four wheels: time constant [s]; 0 disables the correction.
    correction_time_constant_s: float = 0.5
    # Integral share of that pull into the bias [1/s^2 as rad/s per rad s]; 0: proportional only.
    correction_bias_gain: float = 0.5

    def __post_init__(self) -> None:
        if self.bias_window_ticks < 1 or self.still_ticks_required < 0:
            raise ValueError("bias window >= 1 tick and still ticks >= 0 required")
        if not (self.correction_time_constant_s >= 0.0 and self.correction_bias_gain >= 0.0):
            raise ValueError("correction time constant and bias gain must be >= 0")


class AttitudeInputs(NamedTuple):
    """One tick's inputs: the gyro sample and what the mode logic knows about the contact."""

    gyro_radps: float  # GYRO.GyroRate_radps, positive front up
    four_wheels_down: bool  # all four wheels on the ground (mode FOUR_WHEEL with contact)
    wheels_still: bool  # no encoder count moved on any motor this tick
    reference_pitch_rad: float = 0.0  # the pitch four wheels down imply (:func:`four_wheel_pitch_rad`)


class AttitudeState(NamedTuple):
    pitch_rad: float = 0.0
    bias_radps: float = 0.0
    still_ticks: int = 0  # consecutive ticks at standstill on four wheels
    bias_samples: int = 0  # standstill samples averaged so far (the average starts as a plain mean)


def initial_attitude(pitch_rad: float = 0.0, bias_radps: float = 0.0) -> AttitudeState:
    """The estimate before the first sample: the robot boots on four wheels at a known pitch."""
    return AttitudeState(pitch_rad=pitch_rad, bias_radps=bias_radps)


def four_wheel_pitch_rad(wheelbase_m: float, front_above_rear_m: float) -> float:
    """Beam pitch [rad] with four wheels down and the front axle ``front_above_rear_m`` [m] higher than the
    rear one: 0 on flat ground, asin(h / B) with the front wheels on top of a step of height h and the rear
    ones still below it (the axle line is parallel to the beam and B long at every shear)."""
    return math.asin(max(-1.0, min(1.0, front_above_rear_m / wheelbase_m)))


def bias_learnt(state: AttitudeState, params: AttitudeParams) -> bool:
    """True once a full window of standstill samples has been averaged: two-wheeled mode may be entered."""
    return state.bias_samples >= params.bias_window_ticks


def attitude_step(state: AttitudeState, inputs: AttitudeInputs, params: AttitudeParams, dt_s: float) -> AttitudeState:
    """The estimate after one gyro sample (``dt_s`` [s] after the previous one)."""
    rate = inputs.gyro_radps
    pitch = state.pitch_rad + (rate - state.bias_radps) * dt_s
    bias, samples = state.bias_radps, state.bias_samples
    still_ticks = state.still_ticks + 1 if (inputs.four_wheels_down and inputs.wheels_still) else 0
    if still_ticks > params.still_ticks_required:
        # A running mean first (fast convergence from boot), then an exponential window that follows drift.
        samples += 1
        bias += (rate - bias) / min(samples, params.bias_window_ticks)
    if inputs.four_wheels_down and params.correction_time_constant_s > 0.0:
        error = inputs.reference_pitch_rad - pitch
        pitch += error * dt_s / params.correction_time_constant_s
        # An integrated pitch that keeps falling behind the geometry means the bias is off: a gyro reading
        # too high (bias under-estimated) makes the pitch run above the reference (error < 0).
        bias -= params.correction_bias_gain * error * dt_s
    return AttitudeState(pitch, bias, still_ticks, samples)
