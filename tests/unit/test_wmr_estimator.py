"""wmr estimator (firmware.wmr.core.estimator) against the true physics and the plant's sensor models.

The robot is driven by plant_sim.wmr.physics.rk4_step; its encoders and gyro are read through
plant_sim.common.sensors with a seeded Generator; the estimator sees only those numbers (and, like the
controller, the wheel accelerations predicted for the torque in force).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware.wmr.core.estimator import (
    ENCODER_MODULO,
    EncoderGyroSample,
    EstimatorParams,
    EstimatorState,
    body_velocity,
    estimator_step,
    initial_state,
    unwrap_delta,
)
from plant_sim.common.sensors import EncoderModel, GyroModel
from plant_sim.wmr.physics import WmrBody, WmrState, derivative, rk4_step

DT = 1e-3
ENCODER = EncoderModel()
Torques = Callable[[float, WmrState], tuple[float, float]]

# -- counters ------------------------------------------------------------------------------------------


def test_unwrap_forward_across_the_wrap():
    assert unwrap_delta(5, 65530) == 11


def test_unwrap_backward_across_the_wrap():
    assert unwrap_delta(65530, 5) == -11


def test_unwrap_without_wrap():
    assert unwrap_delta(1200, 1000) == 200
    assert unwrap_delta(1000, 1200) == -200
    assert unwrap_delta(7, 7) == 0


@given(last=st.integers(0, ENCODER_MODULO - 1), delta=st.integers(-(ENCODER_MODULO // 2), ENCODER_MODULO // 2 - 1))
def test_unwrap_recovers_every_increment_up_to_half_the_range(last, delta):
    assert unwrap_delta((last + delta) % ENCODER_MODULO, last) == delta


def test_half_the_range_forward_reads_as_backward():
    # +32768 and -32768 are the same counter reading: the increment is taken as -32768.
    assert unwrap_delta(32768, 0) == -32768


# -- closed-loop drive helpers ---------------------------------------------------------------------------


@dataclass
class Drive:
    errors: np.ndarray  # rows: t, x err, y err, theta err, v err, w err, beta err, bias estimate
    truth: WmrState
    estimate: EstimatorState


def _drive(
    torques: Torques,
    duration_s: float,
    *,
    body: WmrBody | None = None,
    params: EstimatorParams | None = None,
    gyro: GyroModel | None = None,
    start: WmrState | None = None,
    seed: int = 7,
) -> Drive:
    body = body or WmrBody()
    params = params or EstimatorParams()
    gyro = gyro or GyroModel()
    state = start or WmrState()
    rng = np.random.default_rng(seed)
    estimate = initial_state(state.x_m, state.y_m, state.theta_rad, state.beta_rad)
    accel = (0.0, 0.0)
    r, half = params.wheel_radius_m, params.half_track_m
    rows = []
    for i in range(round(duration_s / DT) + 1):
        t = i * DT
        rate, _ = gyro.measure(state.w_radps, gyro.bias_radps, rng)
        sample = EncoderGyroSample(ENCODER.counts(state.phi_r_rad), ENCODER.counts(state.phi_l_rad), rate, *accel)
        estimate = estimator_step(estimate, sample, params, DT)
        v, w = body_velocity(estimate, params)
        rows.append(
            (
                t,
                estimate.x_m - state.x_m,
                estimate.y_m - state.y_m,
                math.remainder(estimate.theta_rad - state.theta_rad, math.tau),
                v - state.v_mps,
                w - state.w_radps,
                math.remainder(estimate.beta_rad - state.beta_rad, math.tau),
                estimate.gyro_bias_radps,
            )
        )
        tau_r, tau_l = torques(t, state)
        # What the controller feeds the observer: the wheel accelerations its model predicts for the
        # torque in force over the coming tick (here the model is exact, with the firmware's radius).
        v_dot, w_dot = derivative(state, tau_r, tau_l, body)[3:5]
        accel = ((v_dot + half * w_dot) / r, (v_dot - half * w_dot) / r)
        state = rk4_step(state, tau_r, tau_l, DT, body)
    return Drive(np.array(rows), state, estimate)


def _curve(delay_s: float = 0.0) -> Torques:
    """A curved drive: speed up to 0.3 m/s, yaw rate 0.3 + 0.6 sin(0.5 t) rad/s, after ``delay_s`` at rest."""

    def torques(t: float, s: WmrState) -> tuple[float, float]:
        if t < delay_s:
            return 0.0, 0.0
        t -= delay_s
        v_target, w_target = 0.3 * min(1.0, t), 0.3 + 0.6 * math.sin(0.5 * t)
        common, differential = 8.0 * (v_target - s.v_mps), 1.0 * (w_target - s.w_radps)
        return common + differential, common - differential

    return torques


def _still(t: float, s: WmrState) -> tuple[float, float]:
    return 0.0, 0.0


# -- tracking ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def curved_drive() -> Drive:
    return _drive(_curve(), 10.0, start=WmrState(x_m=0.5, y_m=-0.2, theta_rad=0.7))


def test_pose_is_tracked_on_a_curved_drive_without_slip(curved_drive):
    e = curved_drive.errors
    assert curved_drive.truth.theta_rad - 0.7 > 2.0  # it turned, and drove ~3 m
    assert math.hypot(curved_drive.truth.x_m - 0.5, curved_drive.truth.y_m + 0.2) > 1.0
    assert np.hypot(e[:, 1], e[:, 2]).max() < 1e-3  # 1 mm
    assert np.abs(e[:, 3]).max() < 1e-3  # 1 mrad


def test_encoder_counters_wrapped_during_the_drive(curved_drive):
    assert curved_drive.truth.phi_r_rad * ENCODER.counts_per_rev / math.tau > 2 * ENCODER_MODULO


def test_velocity_is_tracked_after_the_observer_settles(curved_drive):
    settled = curved_drive.errors[curved_drive.errors[:, 0] > 0.1]  # poles at -150 1/s: settled in ~30 ms
    assert np.abs(settled[:, 4]).max() < 2e-3  # m/s
    assert np.abs(settled[:, 5]).max() < 1e-2  # rad/s (1 count per tick is 0.38 rad/s of wheel rate)


def test_caster_angle_follows_eq_5_from_the_estimated_velocity(curved_drive):
    assert np.abs(curved_drive.errors[:, 6]).max() < 1e-3


def test_reverse_drive_across_the_counter_wrap():
    def backwards(t: float, s: WmrState) -> tuple[float, float]:
        common = 5.0 * (-0.2 - s.v_mps)
        return common, common

    drive = _drive(backwards, 1.0, body=WmrBody(cog_y_m=0.0), start=WmrState(beta_rad=0.0))
    assert ENCODER.counts(drive.truth.phi_r_rad) > ENCODER_MODULO // 2  # wrapped below 0
    assert drive.truth.x_m < -0.1
    assert np.hypot(drive.errors[:, 1], drive.errors[:, 2]).max() < 1e-3


def test_first_sample_only_latches_the_counters():
    state = estimator_step(initial_state(1.0, 2.0, 0.5), EncoderGyroSample(60000, 123, 0.0), EstimatorParams(), DT)
    assert state.initialized
    assert (state.last_counts_r, state.last_counts_l) == (60000, 123)
    assert (state.x_m, state.y_m, state.theta_rad, state.phi_r_rad) == (1.0, 2.0, 0.5, 0.0)


# -- gyro bias --------------------------------------------------------------------------------------------


def test_gyro_bias_is_learnt_at_standstill():
    # A sub-LSB bias (0.0043 with a 0.001 LSB), recovered because the noise dithers the quantizer.
    gyro = GyroModel(noise_std_radps=0.0005, bias_radps=0.0043)
    drive = _drive(_still, 4.0, gyro=gyro)
    assert drive.estimate.gyro_bias_radps == pytest.approx(0.0043, abs=1e-4)


def test_gyro_bias_is_learnt_at_standstill_with_the_default_gyro_and_a_long_window():
    # The default gyro's 0.002 rad/s noise through a 2000-tick average: sigma / sqrt(2 N - 1) = 3.2e-5.
    drive = _drive(_still, 12.0, params=EstimatorParams(bias_window_ticks=2000))
    assert drive.estimate.gyro_bias_radps == pytest.approx(GyroModel().bias_radps, abs=1e-4)


def test_default_bias_window_is_unbiased_with_the_spread_of_an_exponential_average():
    gyro, window = GyroModel(), EstimatorParams().bias_window_ticks
    finals = np.array([_drive(_still, 3.0, gyro=gyro, seed=seed).estimate.gyro_bias_radps for seed in range(20)])
    errors = finals - gyro.bias_radps
    spread = math.hypot(gyro.noise_std_radps, gyro.lsb_radps / math.sqrt(12.0)) / math.sqrt(2 * window - 1)
    assert abs(errors.mean()) < 3.0 * spread / math.sqrt(len(errors))
    assert 0.5 * spread < errors.std() < 1.5 * spread  # ~6.4e-5 rad/s: a single sample is not within 1e-4


def test_bias_learning_waits_for_20_still_ticks():
    drive = _drive(_still, 0.05)
    bias = drive.errors[:, 7]
    assert np.all(bias[:21] == 0.0)  # sample 0 latches the counters, samples 1..20 count still ticks
    assert bias[21] != 0.0  # the 21st still tick is the first that is averaged


def test_bias_is_not_learnt_while_moving(curved_drive):
    # Started moving at once: the wheels never stood still for 20 ticks.
    assert np.all(curved_drive.errors[:, 7] == 0.0)


# -- gyro blend --------------------------------------------------------------------------------------------


def _radius_mismatch_heading_error(gyro_weight: float) -> float:
    drive = _drive(
        _curve(delay_s=2.0),  # 2 s at rest first: the bias is learnt
        10.0,
        body=WmrBody(wheel_radius_m=0.0707),  # true wheels 1 % larger than the firmware believes (0.07)
        params=EstimatorParams(gyro_weight=gyro_weight),
    )
    return abs(drive.errors[-1, 3])


def test_gyro_blend_reduces_the_heading_error_of_a_wheel_radius_mismatch():
    # A symmetric radius error scales the encoder heading rate by 0.07 / 0.0707: ~1 % of the angle turned.
    odometry_only = _radius_mismatch_heading_error(0.0)
    half = _radius_mismatch_heading_error(0.5)
    gyro_only = _radius_mismatch_heading_error(1.0)
    assert odometry_only == pytest.approx(4.27 * (1.0 - 0.07 / 0.0707), rel=0.02)  # turned 4.27 rad
    assert half == pytest.approx(odometry_only / 2.0, rel=0.1)
    assert gyro_only < 0.1 * odometry_only


def test_heading_does_not_drift_at_standstill_with_the_gyro_blend():
    # The bias learner assumes the robot does not turn while its wheels stand still; the heading must
    # then not integrate the (still unlearnt) bias either.
    drive = _drive(_still, 3.0, params=EstimatorParams(gyro_weight=1.0))
    assert abs(drive.errors[-1, 3]) < 2e-4
