"""firmware.core.stepper_controller with plain numbers: odometry, refusals, the hold, SAFE."""

from __future__ import annotations

import math

import pytest

from firmware.core import stepper_controller as ctl
from firmware.core.stepper_modes import StepperMode
from firmware.core.stepper_params import NOMINAL, balance_pitch_rad

DT_S = 0.001


def _ready_state() -> ctl.StepperControllerState:
    """Started, at rest, with the gyro bias learnt (a full standstill window)."""
    state = ctl.initial_controller()
    for tick in range(ctl.ATTITUDE.bias_window_ticks + ctl.ATTITUDE.still_ticks_required + 5):
        state, *_ = ctl.control_step(state, ctl.StepperInputs(tick, 0, 0, 0, 0.01), None, DT_S)
    return state


def test_the_structure_counter_reads_as_a_signed_shear_about_home() -> None:
    per_count = NOMINAL.struct_rad_per_count
    assert ctl.absolute_shear_rad(0) == 0.0
    assert ctl.absolute_shear_rad(100) == pytest.approx(100 * per_count)
    assert ctl.absolute_shear_rad(65536 - 100) == pytest.approx(-100 * per_count)  # wrapped below zero
    assert ctl.absolute_shear_rad(32767) == pytest.approx(32767 * per_count)


def test_the_counters_unwrap_across_their_16_bit_wrap() -> None:
    state = ctl.initial_controller()
    state, *_ = ctl.control_step(state, ctl.StepperInputs(0, 65530, 10, 65000, 0.0), None, DT_S)
    state, *_ = ctl.control_step(state, ctl.StepperInputs(1, 4, 65531, 65010, 0.0), None, DT_S)
    assert state.wheel_front_rad == pytest.approx(10 * NOMINAL.wheel_rad_per_count)  # 65530 -> 4: +10 counts
    assert state.wheel_rear_rad == pytest.approx(-15 * NOMINAL.wheel_rad_per_count)  # 10 -> 65531: -15
    assert state.psi_rad == pytest.approx((65010 - 65536) * NOMINAL.struct_rad_per_count)


def test_the_max_step_height_is_the_geometrys() -> None:
    psi = NOMINAL.struct_range_rad - NOMINAL.struct_limit_switch_rad - ctl.SHEAR_MARGIN_RAD
    expected = NOMINAL.wheelbase_m * math.sin(balance_pitch_rad(NOMINAL, psi, "rear")) - ctl.LIFT_CLEARANCE_M
    assert ctl.max_step_height_m() == pytest.approx(expected)
    assert 1.2 * NOMINAL.wheel_radius_m < ctl.max_step_height_m() < NOMINAL.wheelbase_m


@pytest.mark.parametrize(
    ("request_", "reason"),
    [
        (ctl.TraverseRequest(0.75, 0.0), "step height 0 m"),
        (ctl.TraverseRequest(0.75, math.nan), "step height nan m"),
        (ctl.TraverseRequest(0.75, -0.1), "step height -0.1 m"),
        (ctl.TraverseRequest(0.75, 0.30), "the geometry passes steps above 0 up to 0.247 m"),
        (ctl.TraverseRequest(0.1, 0.12), "step face distance 0.1 m"),
        (ctl.TraverseRequest(math.inf, 0.12), "step face distance inf m"),
    ],
)
def test_bad_traverse_requests_are_refused_with_the_reason(request_: ctl.TraverseRequest, reason: str) -> None:
    state = _ready_state()
    assert reason in (ctl.traverse_refusal(state, request_) or "")
    after, command, _, events = ctl.control_step(state, ctl.StepperInputs(9999, 0, 0, 0, 0.01), request_, DT_S)
    assert after.traverse is None and after.mode is StepperMode.FOUR_WHEEL
    assert command.front_nm == command.rear_nm == 0.0
    assert events and events[0].startswith("traverse refused:")


def test_a_good_request_starts_the_traverse_and_a_second_one_is_refused() -> None:
    state = _ready_state()
    request = ctl.TraverseRequest(0.75, 0.12)
    assert ctl.traverse_refusal(state, request) is None
    state, _, telemetry, events = ctl.control_step(state, ctl.StepperInputs(9999, 0, 0, 0, 0.01), request, DT_S)
    assert state.traverse is not None and telemetry.phase is not None
    assert events[0] == "traverse: step face 0.750 m ahead, height 0.120 m"
    assert state.traverse_params.step_face_x_m == pytest.approx(0.75 + NOMINAL.wheelbase_m + NOMINAL.wheel_radius_m)
    assert ctl.traverse_refusal(state, request) == "a traverse is already running"


def test_the_lift_target_clears_the_given_height_or_the_default_one() -> None:
    given = ctl.traverse_params(ctl.TraverseRequest(0.75, 0.10))
    detect = ctl.traverse_params(ctl.TraverseRequest(0.75))
    assert NOMINAL.wheelbase_m * math.sin(given.swing_up.target_pitch_rad) == pytest.approx(0.12)
    assert NOMINAL.wheelbase_m * math.sin(detect.swing_up.target_pitch_rad) == pytest.approx(
        ctl.UNKNOWN_HEIGHT_LIFT_M + ctl.LIFT_CLEARANCE_M
    )


def test_at_rest_the_shear_is_held_against_a_disturbance_and_the_wheels_coast() -> None:
    state = _ready_state()
    counts = 1000  # the shear pushed forward by 1000 counts (1.8 deg): the PD pushes it back
    _, command, _, _ = ctl.control_step(state, ctl.StepperInputs(9999, 0, 0, counts, 0.01), None, DT_S)
    assert command.enable_struct and command.enable_wheels
    assert command.front_nm == command.rear_nm == 0.0
    assert command.struct_nm < 0.0


def test_lost_sensors_latch_safe_which_disables_the_wheels() -> None:
    state = _ready_state()
    state, command, telemetry, events = ctl.control_step(
        state, ctl.StepperInputs(9999, 0, 0, 0, 0.01, sensors_ok=False), None, DT_S
    )
    assert telemetry.mode is StepperMode.SAFE and events == ("SAFE: sensor frames lost",)
    assert not command.enable_wheels and not command.enable_struct  # the shear encoder is not trusted either
    state, command, _, _ = ctl.control_step(state, ctl.StepperInputs(10000, 0, 0, 0, 0.01), None, DT_S)
    assert state.mode is StepperMode.SAFE  # latched: sensors back do not leave SAFE
    assert not command.enable_wheels and command.enable_struct


def test_a_pitch_past_the_tip_limit_aborts_into_safe() -> None:
    state = _ready_state()
    state = state._replace(attitude=state.attitude._replace(pitch_rad=ctl.TIP_PITCH_RAD + 0.01))
    state, command, telemetry, events = ctl.control_step(state, ctl.StepperInputs(9999, 0, 0, 0, 0.01), None, DT_S)
    assert telemetry.mode is StepperMode.SAFE and events == ("SAFE: tipping: pitch 42 deg",)  # rounded
    assert not command.enable_wheels and command.front_nm == command.rear_nm == 0.0
