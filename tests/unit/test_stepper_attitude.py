"""Stepper attitude (firmware.stepper.core.attitude): pitch from the rate gyro with its bias estimated.

Plain numbers: a gyro that reads true rate + bias (+ seeded noise where stated), fed tick by tick.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware.stepper.core.attitude import (
    AttitudeInputs,
    AttitudeParams,
    attitude_step,
    bias_learnt,
    four_wheel_pitch_rad,
    initial_attitude,
)

DT = 0.001
PARAMS = AttitudeParams()


def run(state, ticks, *, rate=0.0, bias=0.0, down=True, still=True, ref=0.0, params=PARAMS, noise=None):
    for _ in range(ticks):
        gyro = rate + bias + (0.0 if noise is None else float(noise.normal(0.0, 0.003)))
        state = attitude_step(state, AttitudeInputs(gyro, down, still, ref), params, DT)
    return state


def test_a_constant_bias_is_learnt_at_standstill_on_four_wheels():
    noise = np.random.default_rng(1)
    state = run(initial_attitude(), 2000, bias=0.01, noise=noise)
    assert state.bias_radps == pytest.approx(0.01, abs=3e-4)
    assert abs(state.pitch_rad) < 1e-3  # the geometry held the pitch at 0 while the bias was learnt
    assert bias_learnt(state, PARAMS)


def test_the_bias_is_not_learnt_before_the_wheels_have_stood_still_long_enough():
    state = run(
        initial_attitude(), PARAMS.still_ticks_required, bias=0.01, params=AttitudeParams(correction_bias_gain=0.0)
    )
    assert state.bias_samples == 0 and not bias_learnt(state, PARAMS)


def test_a_learnt_bias_keeps_the_integrated_pitch_still_on_two_wheels():
    state = run(initial_attitude(), 2000, bias=0.01)
    state = run(state, 3000, bias=0.01, down=False, still=False)  # 3 s of pure integration
    assert abs(state.pitch_rad) < 2e-3
    # Without the bias estimate the same 3 s would have drifted by 30 mrad.
    naive = run(initial_attitude(), 3000, bias=0.01, down=False, still=False)
    assert naive.pitch_rad == pytest.approx(0.03, rel=1e-6)


def test_a_drifting_bias_is_tracked_at_standstill():
    """Bias ramping by 5 mrad/s over 5 s (far more than the plant's 1 mrad/s per sqrt(s) random walk)."""
    state = initial_attitude()
    errors = []
    for k in range(5000):
        bias = 0.01 + 0.001 * k * DT
        state = attitude_step(state, AttitudeInputs(bias, True, True, 0.0), PARAMS, DT)
        errors.append(state.bias_radps - bias)
    assert max(abs(e) for e in errors[2000:]) < 1e-3  # the window's lag: ramp x 0.5 s = 0.5 mrad/s


def test_the_bias_is_learnt_while_driving_on_four_wheels_by_the_complementary_correction():
    """Driving (wheels not still): no standstill average, only the geometry's pitch corrects."""
    state = run(initial_attitude(), 15000, bias=0.01, still=False)
    assert state.bias_radps == pytest.approx(0.01, abs=5e-4)
    assert abs(state.pitch_rad) < 1e-3


def test_no_correction_in_two_wheeled_mode():
    """On two wheels the reference pitch is not known: the estimate integrates the gyro and nothing else."""
    state = initial_attitude(pitch_rad=0.3, bias_radps=0.002)
    after = run(state, 1000, rate=0.1, bias=0.002, down=False, still=True, ref=0.0)
    assert after.pitch_rad == pytest.approx(0.3 + 0.1, abs=1e-9)
    assert after.bias_radps == 0.002 and after.bias_samples == 0


def test_the_correction_pulls_towards_the_step_pitch_with_the_front_on_top():
    ref = four_wheel_pitch_rad(0.30, 0.12)
    assert ref == pytest.approx(math.asin(0.4))
    state = run(initial_attitude(pitch_rad=ref + 0.02), 3000, ref=ref)
    assert state.pitch_rad == pytest.approx(ref, abs=1e-3)


def test_the_correction_can_be_disabled():
    state = run(initial_attitude(pitch_rad=0.02), 1000, params=AttitudeParams(correction_time_constant_s=0.0))
    assert state.pitch_rad == pytest.approx(0.02, abs=1e-12)


@pytest.mark.parametrize(
    "kwargs", [{"bias_window_ticks": 0}, {"still_ticks_required": -1}, {"correction_time_constant_s": -1.0}]
)
def test_bad_parameters_are_refused(kwargs):
    with pytest.raises(ValueError):
        AttitudeParams(**kwargs)
