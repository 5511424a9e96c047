"""firmware.stepper.core.controller with plain numbers: odometry, refusals, the hold, and the mode-transfer
supervisor (firmware.stepper.core.modes) governing the traverse: its SAFE takes over, the traverse's
requests, the operator's abort and reset."""

from __future__ import annotations

import math

import pytest

from firmware.stepper.core import controller as ctl
from firmware.stepper.core import modes as sm
from firmware.stepper.core import traverse as tr
from firmware.stepper.core.modes import RequestKind, StepperMode
from firmware.stepper.core.params import NOMINAL, balance_pitch_rad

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


def test_the_geometrys_max_step_height_is_the_shears_lift() -> None:
    psi = NOMINAL.struct_range_rad - NOMINAL.struct_limit_switch_rad - ctl.SHEAR_MARGIN_RAD
    expected = NOMINAL.wheelbase_m * math.sin(balance_pitch_rad(NOMINAL, psi, "rear")) - ctl.LIFT_CLEARANCE_M
    assert ctl.geometry_max_step_height_m() == pytest.approx(expected)
    assert 1.2 * NOMINAL.wheel_radius_m < ctl.geometry_max_step_height_m() < NOMINAL.wheelbase_m


@pytest.mark.parametrize(
    ("height_m", "detected", "accepted"),
    [
        # Accepted: the trials' 0.12 m step, detected (tests/integration/test_stepper_traverse.py passes it,
        # vsbot stepper-trials 20/20), and the ends of the ranges that passed in closed loop, the height within
        # 5 mm (0.11 m detected: 3/3; 0.10 m and 0.14 m given: 3/3).
        (0.12, True, True),
        (0.11, True, True),
        (0.10, False, True),
        (0.12, False, True),
        (0.14, False, True),
        # Refused: what failed (0.08 m detected: two runs of three; 0.14 m detected: 3/3, the lift is for
        # 0.12 m; 0.16 m given: 3/3) and what the geometry alone would still lift (0.247 m).
        (0.08, True, False),
        (0.10, True, False),  # passes, but its detected height comes out 8.5-12.4 mm high
        (0.099, False, False),
        (0.121, True, False),
        (0.141, False, False),
        (0.16, False, False),
        (0.24, False, False),
    ],
)
def test_only_the_step_heights_that_passed_in_closed_loop_are_accepted(
    height_m: float, detected: bool, accepted: bool
) -> None:
    refusal = ctl.step_height_refusal(height_m, detected=detected)
    assert (refusal is None) is accepted
    if not accepted:
        low, high = ctl.step_height_range_m(detected=detected)
        assert f"passes steps from {low:.3f} up to {high:.3f} m" in refusal
    assert ctl.max_step_height_m() == ctl.MAX_GIVEN_STEP_HEIGHT_M < ctl.geometry_max_step_height_m()
    assert ctl.traverse_refusal(_ready_state(), ctl.TraverseRequest(0.75, height_m)) == (
        None if ctl.step_height_refusal(height_m) is None else ctl.step_height_refusal(height_m)
    )


@pytest.mark.parametrize(
    ("request_", "reason"),
    [
        (ctl.TraverseRequest(0.75, 0.0), "step height 0 m"),
        (ctl.TraverseRequest(0.75, math.nan), "step height nan m"),
        (ctl.TraverseRequest(0.75, -0.1), "step height -0.1 m"),
        (ctl.TraverseRequest(0.75, 0.30), "the traverse passes steps from 0.100 up to 0.140 m"),
        (ctl.TraverseRequest(0.75, 0.05), "the traverse passes steps from 0.100 up to 0.140 m"),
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
    assert telemetry.mode is StepperMode.SAFE and events == ("mode FOUR_WHEEL -> SAFE: sensor fault at tick 9999",)
    assert not command.enable_wheels and not command.enable_struct  # the shear encoder is not trusted either
    state, command, _, _ = ctl.control_step(state, ctl.StepperInputs(10000, 0, 0, 0, 0.01), None, DT_S)
    assert state.mode is StepperMode.SAFE  # latched: sensors back do not leave SAFE
    assert command.enable_wheels and command.enable_struct  # SAFE's hold: where it stands
    moved = ctl.StepperInputs(10001, 100, 100, 0, 0.01)  # both wheels pushed forward: held back
    _, command, _, _ = ctl.control_step(state, moved, None, DT_S)
    assert command.front_nm < 0.0 and command.rear_nm < 0.0


def test_a_pitch_far_off_the_floor_on_four_wheels_aborts_into_safe() -> None:
    """The supervisor's FOUR_WHEEL guard (10 deg off the ground's pitch), not a crash check of its own."""
    state = _ready_state()
    state = state._replace(attitude=state.attitude._replace(pitch_rad=sm.ModeParams().four_wheel_tip_rad + 0.01))
    state, command, telemetry, events = ctl.control_step(state, ctl.StepperInputs(9999, 0, 0, 0, 0.01), None, DT_S)
    assert telemetry.mode is StepperMode.SAFE and state.safe_reason == "pitch off the ground's on four wheels"
    assert events == ("mode FOUR_WHEEL -> SAFE: pitch off the ground's on four wheels at tick 9999",)
    assert state.safe_hold == sm.SafeHold(state.psi_rad, state.front_x_m, state.rear_x_m)  # held where it is
    assert tuple(command) == tuple(sm.safe_output(ctl._safe_measured(state), state.safe_hold, True))


# -- the supervisor governs the traverse -------------------------------------------------------------------

REQUEST = ctl.TraverseRequest(0.75, 0.12)
PER_COUNT = NOMINAL.struct_rad_per_count


def _counts_of(psi_rad: float) -> int:
    return round(psi_rad / PER_COUNT) % 65536


def _balancing(psi_rad: float, mode: StepperMode = StepperMode.TWO_WHEEL, x_to_go_m: float = 0.5):
    """A traverse in DRIVE, balanced on the rear wheels at the shear ``psi_rad`` (pitch at its balance, the
    robot still), ``x_to_go_m`` short of where DRIVE lands; the supervisor in ``mode``. Returns the state and
    the next tick's inputs (nothing moved)."""
    state = _ready_state()
    tick = 9999
    state, *_ = ctl.control_step(state, ctl.StepperInputs(tick, 0, 0, 0, 0.01), REQUEST, DT_S)
    counts = _counts_of(psi_rad)
    pitch = balance_pitch_rad(NOMINAL, psi_rad, "rear")
    params = state.traverse_params
    x_abs = NOMINAL.wheel_radius_m * (state.wheel_rear_rad + psi_rad - pitch)
    traverse = state.traverse._replace(
        phase=tr.TraversePhase.DRIVE,
        initialized=True,
        x0_m=x_abs - (params.drive_x_m - x_to_go_m),
        last_wheel_rad=state.wheel_rear_rad,
        last_psi_rad=psi_rad,
        last_front_rad=state.wheel_front_rad,
        lift_tick=10,
        psi_ref_rad=psi_rad,
    )
    target = params.swing_up.target_pitch_rad
    state = state._replace(
        counts=(0, 0, counts),
        psi_rad=psi_rad,
        attitude=state.attitude._replace(pitch_rad=pitch),
        four_wheels=False,
        traverse=traverse,
        modes=sm.ModeState(mode, "rear", target, entered_tick=tick),
        rear_x_m=x_abs,
        front_x_m=NOMINAL.wheel_radius_m * (state.wheel_front_rad + psi_rad - pitch),
    )
    bias = state.attitude.bias_radps
    return state, ctl.StepperInputs(tick + 1, 0, 0, counts, bias)


def test_the_shear_past_its_limit_switch_while_balancing_is_safe_with_the_traverse_ended() -> None:
    limit = NOMINAL.struct_range_rad - NOMINAL.struct_limit_switch_rad
    state, inputs = _balancing(-limit + 0.002)
    state, command, telemetry, _ = ctl.control_step(state, inputs, None, DT_S)
    assert state.mode is StepperMode.TWO_WHEEL and command.enable_wheels  # still inside: the traverse drives
    past = inputs._replace(tick=inputs.tick + 1, enc_struct_counts=_counts_of(-limit - 0.002))
    state, command, telemetry, events = ctl.control_step(state, past, None, DT_S)
    assert telemetry.mode is StepperMode.SAFE and "limit switch" in state.safe_reason
    assert state.traverse is None and telemetry.phase is None  # the traverse ended ...
    assert state.descent is None  # no landing with the shear at its limit switch (it would lower it further)
    expected = sm.safe_output(ctl._safe_measured(state), state.safe_hold, True)
    assert tuple(command) == tuple(expected)  # ... and SAFE's output commanded: held where it stands
    assert state.safe_hold.psi_rad == state.psi_rad and command.struct_nm != 0.0
    assert events[-2].startswith("mode TWO_WHEEL -> SAFE: shear -54.1 deg at its limit switch")
    assert events[-1] == f"traverse ended in DRIVE: SAFE ({state.safe_reason})"


def test_tipping_off_the_balance_pitch_while_balancing_is_safe_and_comes_down_on_the_traverses_landing() -> None:
    """SAFE on two wheels does not coast (the robot fell over backwards in closed loop): the traverse ends, its
    LAND and hand-over go on as SAFE's descent until four wheels are down, then SAFE holds."""
    state, inputs = _balancing(-0.2)
    state = state._replace(attitude=state.attitude._replace(pitch_rad=state.attitude.pitch_rad + math.radians(21.0)))
    state, command, telemetry, events = ctl.control_step(state, inputs, None, DT_S)
    assert state.mode is StepperMode.SAFE and "tipping" in state.safe_reason
    assert state.traverse is None and telemetry.phase is None
    assert state.descent is not None and state.descent.phase is tr.TraversePhase.LAND
    assert command.enable_wheels  # the balancer's torques
    assert events[-1].endswith("coming down onto four wheels (the traverse's landing)")
    down = state._replace(descent=state.descent._replace(phase=tr.TraversePhase.STANCE))
    state, command, _, events = ctl.control_step(down, inputs._replace(tick=inputs.tick + 1), None, DT_S)
    assert state.descent is None and state.safe_hold is not None
    assert events == ("SAFE descent down: held on four wheels at tick 10001",)


def test_the_traverse_landing_asks_the_supervisor_which_lands() -> None:
    state, inputs = _balancing(-0.2, x_to_go_m=0.0)  # arrived: DRIVE -> LAND this tick
    state, command, telemetry, events = ctl.control_step(state, inputs, None, DT_S)
    assert telemetry.phase is tr.TraversePhase.LAND and telemetry.mode is StepperMode.LANDING
    assert command.enable_wheels  # the traverse's torques
    assert "mode TWO_WHEEL -> LANDING: landing at tick 10000" in events


def test_a_traverse_request_the_supervisor_refuses_stops_the_traverse_safely() -> None:
    """The traverse lands while the supervisor never saw the swing-up caught: the LAND is refused, said so,
    and SAFE ends the traverse (not ignored)."""
    state, inputs = _balancing(-0.2, mode=StepperMode.SWING_UP, x_to_go_m=0.0)
    state = state._replace(modes=state.modes._replace(target_pitch_rad=state.attitude.pitch_rad + 0.2))
    state, _, telemetry, events = ctl.control_step(state, inputs, None, DT_S)
    assert telemetry.mode is StepperMode.SAFE and state.traverse is None and state.descent is not None
    assert "land refused: swinging up at tick 10000" in events
    assert state.safe_reason == "the traverse's LAND refused"


def test_the_operator_aborts_a_traverse_into_safe() -> None:
    state, inputs = _balancing(-0.2)
    state, command, _, events = ctl.control_step(state, inputs, None, DT_S, operator=RequestKind.ABORT)
    assert state.mode is StepperMode.SAFE and state.safe_reason == "abort requested" and state.traverse is None
    assert state.descent is not None and command.enable_wheels  # coming down on the balancer
    assert events[0] == "mode TWO_WHEEL -> SAFE: abort requested at tick 10000"


def test_reset_leaves_safe_once_four_wheels_are_down_at_rest_and_a_traverse_may_start_again() -> None:
    state = _ready_state()
    tick = 9999
    state, *_ = ctl.control_step(state, ctl.StepperInputs(tick, 0, 0, 0, 0.01), None, DT_S, operator=RequestKind.ABORT)
    assert state.safe and ctl.traverse_refusal(state, REQUEST).startswith("the robot is in SAFE (abort requested)")
    state = state._replace(modes=state.modes._replace(contact_ticks=0))  # as if it had just come down
    assert ctl.reset_refusal(state) == "reset refused: four wheels not down and at rest"
    _, _, _, events = ctl.control_step(
        state, ctl.StepperInputs(tick + 1, 0, 0, 0, 0.01), None, DT_S, operator=RequestKind.RESET
    )
    assert events == ("reset refused: four wheels not down and at rest at tick 10000",)
    for k in range(sm.ModeParams().contact_ticks):
        state, *_ = ctl.control_step(state, ctl.StepperInputs(tick + 1 + k, 0, 0, 0, 0.01), None, DT_S)
    assert ctl.reset_refusal(state) is None
    state, command, _, events = ctl.control_step(
        state, ctl.StepperInputs(tick + 500, 0, 0, 0, 0.01), None, DT_S, operator=RequestKind.RESET
    )
    assert state.mode is StepperMode.FOUR_WHEEL and events == ("mode SAFE -> FOUR_WHEEL: reset at tick 10499",)
    assert command.enable_wheels and command.enable_struct  # the hold again
    assert ctl.traverse_refusal(state, REQUEST) is None


def test_the_traverse_asks_for_lift_land_and_touch_down_at_its_phase_changes() -> None:
    params = ctl.traverse_params(REQUEST)
    shear = tr.TraverseState(phase=tr.TraversePhase.SWING_UP)
    lift = ctl.traverse_request(shear, shear._replace(lift_tick=2000), params)
    assert lift == sm.Request(RequestKind.LIFT, "rear", params.swing_up.target_pitch_rad)
    drive = tr.TraverseState(phase=tr.TraversePhase.DRIVE, lift_tick=2000)
    assert ctl.traverse_request(drive, drive._replace(phase=tr.TraversePhase.LAND), params).kind is RequestKind.LAND
    rise = shear._replace(lift_tick=2000)  # a rise that drives may go straight to LAND
    assert ctl.traverse_request(rise, rise._replace(phase=tr.TraversePhase.LAND), params).kind is RequestKind.LAND
    land = drive._replace(phase=tr.TraversePhase.LAND)
    touched = land._replace(phase=tr.TraversePhase.TOUCHED_DOWN)
    assert ctl.traverse_request(land, touched, params).kind is RequestKind.TOUCH_DOWN
    for before, after in ((drive, drive), (touched, touched._replace(phase=tr.TraversePhase.CLIMB))):
        assert ctl.traverse_request(before, after, params) is sm.NO_REQUEST


def test_the_grounds_pitch_the_supervisor_is_told_follows_the_traverse() -> None:
    astride = math.asin(0.12 / NOMINAL.wheelbase_m)
    state, _ = _balancing(-0.2, x_to_go_m=0.0)  # the front axle over the step, its height given
    pitch = state.attitude.pitch_rad
    assert ctl.ground_pitch_rad(state, pitch) == (pytest.approx(astride), 0.0)
    far, _ = _balancing(-0.2, x_to_go_m=1.0)  # the front still over the floor
    assert ctl.ground_pitch_rad(far, pitch) == (0.0, 0.0)
    detect = state._replace(step_height_m=math.nan)  # the height to be detected: not known over the step
    assert math.isnan(ctl.ground_pitch_rad(detect, pitch)[0])
    touched = detect._replace(traverse=state.traverse._replace(phase=tr.TraversePhase.TOUCHED_DOWN, height_m=0.121))
    assert ctl.ground_pitch_rad(touched, pitch) == (pytest.approx(math.asin(0.121 / 0.3)), 0.0)
    climbing = touched._replace(traverse=touched.traverse._replace(phase=tr.TraversePhase.CLIMB))
    assert ctl.ground_pitch_rad(climbing, pitch) == (0.0, pytest.approx(math.asin(0.121 / 0.3)))
    on_top = touched._replace(traverse=touched.traverse._replace(phase=tr.TraversePhase.ON_TOP))
    assert ctl.ground_pitch_rad(on_top, pitch) == (0.0, 0.0)
