"""wmr state estimator: p_c, q_c and the caster angle from wheel encoder counts and the rate gyro only.

Per tick (pure: ``estimator_step(state, measurement, params, dt_s) -> state``):

- Encoder counters (16-bit, wrapping) are unwrapped into wheel angles; an increment must stay within
  -32768..32767 counts per tick (2 wheel turns per tick at the default 16384 counts per turn).
- Position: odometry from the exact count increments (midpoint rule), so quantization does not
  accumulate: x += ds cos(theta + dtheta/2), y += ds sin(...), ds = r (dphi_R + dphi_L) / 2,
  dtheta = r (dphi_R - dphi_L) / (2 B); optionally blended with the gyro's heading increment while the
  wheels move (at standstill the gyro only teaches its bias).
- Velocity: a per-wheel second-order observer (both poles at -bandwidth) driven by the wheel
  accelerations the nominal model predicts for the last command, corrected by the measured angle.
  Differencing counts would give 0.38 rad/s steps at 1 kHz and 16384 counts per revolution.
- Gyro bias: averaged while both wheels stand still, subtracted from every sample.
- Caster angle: the kinematics of eq. (5) driven by the estimated q (it has no sensor).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

ENCODER_MODULO = 1 << 16


@dataclass(frozen=True)
class EstimatorParams:
    counts_per_rev: int = 16384
    wheel_radius_m: float = 0.07
    half_track_m: float = 0.25
    caster_offset_m: float = 0.25
    caster_rod_m: float = 0.05
    observer_bandwidth_radps: float = 150.0
    gyro_weight: float = 0.0  # share of the gyro in the heading increment, 0..1
    bias_window_ticks: int = 500  # standstill samples the bias average spans (time constant)


class EncoderGyroSample(NamedTuple):
    """One tick's measurements as the CAN frames carried them."""

    enc_r_counts: int
    enc_l_counts: int
    gyro_radps: float
    wheel_accel_r_radps2: float = 0.0  # what the nominal model predicts for the command in force
    wheel_accel_l_radps2: float = 0.0


class EstimatorState(NamedTuple):
    initialized: bool = False
    last_counts_r: int = 0
    last_counts_l: int = 0
    phi_r_rad: float = 0.0  # measured (unwrapped) wheel angles
    phi_l_rad: float = 0.0
    phi_hat_r_rad: float = 0.0  # observer
    phi_hat_l_rad: float = 0.0
    rate_r_radps: float = 0.0
    rate_l_radps: float = 0.0
    x_m: float = 0.0
    y_m: float = 0.0
    theta_rad: float = 0.0
    beta_rad: float = math.pi
    gyro_bias_radps: float = 0.0
    still_ticks: int = 0


def initial_state(
    x_m: float = 0.0, y_m: float = 0.0, theta_rad: float = 0.0, beta_rad: float = math.pi
) -> EstimatorState:
    """The estimate before the first sample: the pose the robot is known to start at."""
    return EstimatorState(x_m=x_m, y_m=y_m, theta_rad=theta_rad, beta_rad=beta_rad)


def unwrap_delta(counts: int, last_counts: int) -> int:
    """Signed count increment between two 16-bit counter readings."""
    return (counts - last_counts + ENCODER_MODULO // 2) % ENCODER_MODULO - ENCODER_MODULO // 2


def body_velocity(state: EstimatorState, params: EstimatorParams) -> tuple[float, float]:
    """(v [m/s], w [rad/s]) from the observer's wheel rates."""
    r, half = params.wheel_radius_m, params.half_track_m
    v = r * (state.rate_r_radps + state.rate_l_radps) / 2.0
    return v, r * (state.rate_r_radps - state.rate_l_radps) / (2.0 * half)


def estimator_step(
    state: EstimatorState, sample: EncoderGyroSample, params: EstimatorParams, dt_s: float
) -> EstimatorState:
    """The estimate after one tick's measurements."""
    rad_per_count = math.tau / params.counts_per_rev
    if not state.initialized:
        return state._replace(initialized=True, last_counts_r=sample.enc_r_counts, last_counts_l=sample.enc_l_counts)
    d_r = unwrap_delta(sample.enc_r_counts, state.last_counts_r)
    d_l = unwrap_delta(sample.enc_l_counts, state.last_counts_l)
    phi_r = state.phi_r_rad + d_r * rad_per_count
    phi_l = state.phi_l_rad + d_l * rad_per_count

    # Velocity observer, per wheel: predict with the model's acceleration, correct with the angle.
    w0 = params.observer_bandwidth_radps
    gain_angle, gain_rate = 2.0 * w0 * dt_s, w0 * w0 * dt_s
    phi_hat_r, rate_r = _observe(
        state.phi_hat_r_rad, state.rate_r_radps, sample.wheel_accel_r_radps2, phi_r, dt_s, gain_angle, gain_rate
    )
    phi_hat_l, rate_l = _observe(
        state.phi_hat_l_rad, state.rate_l_radps, sample.wheel_accel_l_radps2, phi_l, dt_s, gain_angle, gain_rate
    )

    # Gyro bias: learn it while the wheels stand still.
    still = d_r == 0 and d_l == 0
    still_ticks = state.still_ticks + 1 if still else 0
    bias = state.gyro_bias_radps
    if still_ticks > 20:  # the robot has really stopped, not just crossing zero speed
        bias += (sample.gyro_radps - bias) / params.bias_window_ticks

    # Odometry from the exact count increments.
    r, half = params.wheel_radius_m, params.half_track_m
    ds = r * (d_r + d_l) * rad_per_count / 2.0
    dtheta_enc = r * (d_r - d_l) * rad_per_count / (2.0 * half)
    gyro_weight = 0.0 if still else params.gyro_weight
    dtheta = dtheta_enc + gyro_weight * ((sample.gyro_radps - bias) * dt_s - dtheta_enc)
    heading_mid = state.theta_rad + dtheta / 2.0
    x = state.x_m + ds * math.cos(heading_mid)
    y = state.y_m + ds * math.sin(heading_mid)
    theta = state.theta_rad + dtheta

    v, w = r * (rate_r + rate_l) / 2.0, r * (rate_r - rate_l) / (2.0 * half)
    d, l_caster = params.caster_rod_m, params.caster_offset_m
    beta = state.beta_rad + dt_s * (math.sin(state.beta_rad) * v - (d + l_caster * math.cos(state.beta_rad)) * w) / d
    return EstimatorState(
        initialized=True,
        last_counts_r=sample.enc_r_counts,
        last_counts_l=sample.enc_l_counts,
        phi_r_rad=phi_r,
        phi_l_rad=phi_l,
        phi_hat_r_rad=phi_hat_r,
        phi_hat_l_rad=phi_hat_l,
        rate_r_radps=rate_r,
        rate_l_radps=rate_l,
        x_m=x,
        y_m=y,
        theta_rad=theta,
        beta_rad=math.remainder(beta, math.tau),
        gyro_bias_radps=bias,
        still_ticks=still_ticks,
    )


def _observe(
    angle: float, rate: float, accel: float, measured: float, dt_s: float, gain_angle: float, gain_rate: float
) -> tuple[float, float]:
    predicted_angle = angle + rate * dt_s + 0.5 * accel * dt_s * dt_s
    predicted_rate = rate + accel * dt_s
    innovation = measured - predicted_angle
    return predicted_angle + gain_angle * innovation, predicted_rate + gain_rate * innovation
