"""The stepper's mode-transfer state machine (firmware.core.stepper_modes): every transition, every guard,
the abort path from each mode. Plain numbers: the estimates a tick would give, chosen per case."""

from __future__ import annotations

import math

import pytest

from firmware.core import stepper_modes as sm
from firmware.core.stepper_modes import NO_REQUEST, Request, RequestKind, StepperMode
from firmware.core.stepper_params import NOMINAL, balance_pitch_rad, balance_psi_rad

P = sm.ModeParams()
T_REAR = math.radians(27.0)  # lifts the front wheel 0.136 m: over a 0.12 m step
PSI_REAR = balance_psi_rad(NOMINAL, T_REAR, "rear")  # -0.142 rad
T_FRONT = math.radians(-20.0)
PSI_FRONT = balance_psi_rad(NOMINAL, T_FRONT, "front")
STEP_PITCH = math.asin(0.12 / 0.30)  # front wheels on top of a 0.12 m step, rear ones below
LIFT = Request(RequestKind.LIFT, "rear", T_REAR)
LAND = Request(RequestKind.LAND)
ABORT = Request(RequestKind.ABORT)
RESET = Request(RequestKind.RESET)
M = StepperMode


def inp(tick=1000, pitch=0.0, rate=0.0, psi=0.0, vf=0.0, vr=0.0, ground=0.0, ok=True, bias=True, req=NO_REQUEST):
    return sm.ModeInputs(tick, pitch, rate, psi, vf, vr, ground, ok, bias, req)


def two_wheel_inp(**kw):
    """Balanced on the rear wheels at the target; the lifted front wheel spins free."""
    base = {"pitch": T_REAR, "psi": PSI_REAR, "vf": 0.4}
    return inp(**{**base, **kw})


FOUR = sm.ModeState(contact_ticks=P.contact_ticks)  # down, contact confirmed
SWING = sm.ModeState(M.SWING_UP, "rear", T_REAR, entered_tick=1000)
TWO = sm.ModeState(M.TWO_WHEEL, "rear", T_REAR, entered_tick=1000)
LANDING = sm.ModeState(M.LANDING, "rear", T_REAR, entered_tick=1000, landing_start_pitch_rad=T_REAR)
SAFE = sm.ModeState(M.SAFE, reason="abort requested")


def step(state, inputs):
    return sm.mode_step(state, inputs, P)


def only_event(events, kind):
    assert len(events) == 1 and events[0].kind == kind, events
    return events[0].text


# -- contact inference -------------------------------------------------------------------------------------


def test_four_wheels_down_is_confirmed_after_consecutive_consistent_ticks():
    state = sm.ModeState()
    for _ in range(P.contact_ticks):
        state, events = step(state, inp())
        assert events == ()
    assert state.contact_ticks == P.contact_ticks


@pytest.mark.parametrize(
    ("case", "kwargs"),
    [
        ("pitch off the ground's", {"pitch": math.radians(2.0)}),
        ("pitch rate", {"rate": 0.1}),
        ("wheel speeds disagree (one pair spinning in the air)", {"vf": 0.1, "vr": 0.0}),
    ],
)
def test_an_inconsistent_tick_restarts_the_contact_count(case, kwargs):
    assert not sm.wheels_consistent(inp(**kwargs), P), case
    state, _ = step(FOUR, inp(**kwargs))
    assert state.contact_ticks == 0 and state.mode is M.FOUR_WHEEL


def test_contact_on_the_step_uses_the_step_pitch():
    assert sm.wheels_consistent(inp(pitch=STEP_PITCH, ground=STEP_PITCH, vf=0.1, vr=0.1), P)
    assert not sm.wheels_consistent(inp(pitch=STEP_PITCH), P)


# -- FOUR_WHEEL --------------------------------------------------------------------------------------------


def test_four_wheel_stays_without_a_request():
    state, events = step(FOUR, inp())
    assert state.mode is M.FOUR_WHEEL and events == ()


def test_lift_on_the_rear_wheels_enters_swing_up():
    state, events = step(FOUR, inp(req=LIFT))
    assert (state.mode, state.side, state.target_pitch_rad, state.entered_tick) == (M.SWING_UP, "rear", T_REAR, 1000)
    assert only_event(events, "mode") == "FOUR_WHEEL -> SWING_UP: lift on the rear wheels"


def test_lift_on_the_front_wheels_enters_swing_up():
    state, _ = step(FOUR, inp(req=Request(RequestKind.LIFT, "front", T_FRONT)))
    assert (state.mode, state.side) == (M.SWING_UP, "front")


@pytest.mark.parametrize(
    ("case", "state", "kwargs", "reason"),
    [
        ("bias not learnt", FOUR, {"bias": False}, "gyro bias not learnt"),
        ("contact not confirmed", FOUR._replace(contact_ticks=0), {}, "contact not confirmed"),
        ("pitching", FOUR, {"rate": 0.06}, "moving"),
        ("rolling", FOUR, {"vf": 0.025, "vr": 0.025}, "moving"),
        ("shear not centred", FOUR, {"psi": math.radians(6.0)}, "not centred"),
        ("target no shear balances", FOUR, {"req": Request(RequestKind.LIFT, "rear", math.radians(70.0))}, "no shear"),
        ("target NaN", FOUR, {"req": Request(RequestKind.LIFT, "rear", math.nan)}, "no shear"),
        (
            "target needs the shear past the margin",
            FOUR,
            {"req": Request(RequestKind.LIFT, "rear", balance_pitch_rad(NOMINAL, -math.radians(52.0), "rear"))},
            "no shear",
        ),
        ("rear target below the ground", FOUR, {"req": Request(RequestKind.LIFT, "rear", -0.1)}, "does not lift"),
        ("front target above the ground", FOUR, {"req": Request(RequestKind.LIFT, "front", 0.02)}, "does not lift"),
    ],
)
def test_lift_is_refused_when_a_guard_fails(case, state, kwargs, reason):
    base = {"req": LIFT}
    # The contact count restarts on an inconsistent tick; a guard that fails the inference keeps it.
    new, events = step(state, inp(**{**base, **kwargs}))
    assert new.mode is M.FOUR_WHEEL, case
    assert reason in only_event(events, "refused"), case


def test_a_rear_target_at_the_ground_pitch_does_not_lift():
    """Balancing at the ground's own pitch would not lift the other pair (rear: psi -43 deg, level)."""
    _, events = step(FOUR, inp(req=Request(RequestKind.LIFT, "rear", 0.0)))
    assert "does not lift" in only_event(events, "refused")


def test_land_on_four_wheels_is_refused():
    state, events = step(FOUR, inp(req=LAND))
    assert state.mode is M.FOUR_WHEEL and "already on four wheels" in only_event(events, "refused")


def test_four_wheel_pitch_far_off_the_ground_is_safe():
    state, events = step(FOUR, inp(pitch=math.radians(11.0)))
    assert state.mode is M.SAFE and "pitch off" in state.reason
    assert only_event(events, "mode").startswith("FOUR_WHEEL -> SAFE")


# -- SWING_UP ----------------------------------------------------------------------------------------------


def test_swing_up_continues_while_rising():
    state, events = step(SWING, inp(pitch=math.radians(10.0), rate=1.5, vf=0.3))
    assert state.mode is M.SWING_UP and events == ()


@pytest.mark.parametrize("offset_deg", [-2.9, 0.0, 2.9])
def test_swing_up_is_caught_near_the_target_at_low_rate(offset_deg):
    state, events = step(SWING, two_wheel_inp(pitch=T_REAR + math.radians(offset_deg), rate=0.4))
    assert state.mode is M.TWO_WHEEL and state.entered_tick == 1000
    assert only_event(events, "mode") == "SWING_UP -> TWO_WHEEL: caught at the balance pitch"


@pytest.mark.parametrize(
    ("case", "kwargs"),
    [("outside the catch window", {"pitch": T_REAR - math.radians(3.1)}), ("too fast", {"rate": 0.6})],
)
def test_swing_up_is_not_caught_outside_the_guards(case, kwargs):
    state, _ = step(SWING, two_wheel_inp(**kwargs))
    assert state.mode is M.SWING_UP, case


@pytest.mark.parametrize(
    ("swing", "pitch"),
    [(SWING, T_REAR + math.radians(10.5)), (SWING._replace(side="front", target_pitch_rad=T_FRONT), T_FRONT - 0.19)],
)
def test_swing_up_overshooting_the_target_is_safe(swing, pitch):
    state, _ = step(swing, two_wheel_inp(pitch=pitch, rate=1.0))
    assert state.mode is M.SAFE and "overshot" in state.reason


def test_swing_up_times_out_into_safe():
    rising = {"pitch": math.radians(10.0), "rate": 1.0, "vf": 0.3}
    at_limit = 1000 + P.swing_up_timeout_ticks
    assert step(SWING, inp(tick=at_limit, **rising))[0].mode is M.SWING_UP
    state, _ = step(SWING, inp(tick=at_limit + 1, **rising))
    assert state.mode is M.SAFE and "timed out" in state.reason


@pytest.mark.parametrize("request_", [LAND, LIFT, RESET])
def test_requests_while_swinging_up_are_refused(request_):
    state, events = step(SWING, inp(pitch=0.1, rate=1.0, vf=0.3, req=request_))
    assert state.mode is M.SWING_UP and "swinging up" in only_event(events, "refused")


# -- TWO_WHEEL ---------------------------------------------------------------------------------------------


def test_two_wheel_stays_while_balanced():
    state, events = step(TWO, two_wheel_inp(rate=0.3))
    assert state.mode is M.TWO_WHEEL and events == ()


@pytest.mark.parametrize("offset_deg", [20.5, -20.5])
def test_two_wheel_tipping_is_safe(offset_deg):
    state, _ = step(TWO, two_wheel_inp(pitch=T_REAR + math.radians(offset_deg)))
    assert state.mode is M.SAFE and "tipping" in state.reason


def test_two_wheel_tipping_is_judged_against_the_balance_pitch_of_the_measured_shear():
    """The shear moved to -0.5 rad (balance 12 deg): 27 deg is now 15 deg off, not tipping yet."""
    state, _ = step(TWO, two_wheel_inp(psi=-0.5))
    assert state.mode is M.TWO_WHEEL
    state, _ = step(TWO, two_wheel_inp(psi=-0.75))  # balance 0.2 deg: 27 deg off
    assert state.mode is M.SAFE


def test_two_wheel_shear_at_its_limit_switch_is_safe():
    psi = -(NOMINAL.struct_range_rad - NOMINAL.struct_limit_switch_rad) - 1e-3
    state, _ = step(TWO, two_wheel_inp(psi=psi, pitch=balance_pitch_rad(NOMINAL, psi, "rear")))
    assert state.mode is M.SAFE and "limit switch" in state.reason


def test_two_wheel_unexpected_touch_down_returns_to_four_wheel():
    """The lifted front wheel set down on a step's top: pitch at the step's, both pairs rolling alike."""
    state = TWO._replace(contact_ticks=P.contact_ticks - 1)
    state, events = step(state, two_wheel_inp(pitch=STEP_PITCH, ground=STEP_PITCH, vf=0.0))
    assert state.mode is M.FOUR_WHEEL and "unexpected touch-down" in only_event(events, "mode")


def test_land_from_two_wheel_enters_landing():
    state, events = step(TWO, two_wheel_inp(pitch=T_REAR + 0.01, req=LAND))
    assert state.mode is M.LANDING and state.landing_start_pitch_rad == T_REAR + 0.01
    assert only_event(events, "mode") == "TWO_WHEEL -> LANDING: landing"


@pytest.mark.parametrize(
    ("case", "kwargs", "reason"),
    [
        ("pitching", {"rate": 0.06}, "moving"),
        ("driving", {"vr": 0.1}, "moving"),
        ("off the balance pitch", {"pitch": T_REAR + math.radians(3.5)}, "not at the balance pitch"),
    ],
)
def test_land_is_refused_when_a_guard_fails(case, kwargs, reason):
    state, events = step(TWO, two_wheel_inp(req=LAND, **kwargs))
    assert state.mode is M.TWO_WHEEL
    assert reason in only_event(events, "refused"), case


def test_lift_on_two_wheels_is_refused():
    state, events = step(TWO, two_wheel_inp(req=LIFT))
    assert state.mode is M.TWO_WHEEL and "on two wheels" in only_event(events, "refused")


# -- LANDING -----------------------------------------------------------------------------------------------


def test_landing_pitch_reference_descends_at_the_landing_rate_and_holds_at_the_ground():
    assert sm.landing_pitch_ref_rad(LANDING, 1000, P, 0.0) == T_REAR
    assert sm.landing_pitch_ref_rad(LANDING, 2000, P, 0.0) == pytest.approx(T_REAR - P.landing_rate_radps)
    assert sm.landing_pitch_ref_rad(LANDING, 10_000, P, 0.0) == 0.0
    # On the front wheels the pitch comes up to the ground's.
    front = LANDING._replace(side="front", landing_start_pitch_rad=T_FRONT)
    assert sm.landing_pitch_ref_rad(front, 2000, P, 0.0) == pytest.approx(T_FRONT + P.landing_rate_radps)
    assert sm.landing_pitch_ref_rad(front, 10_000, P, 0.0) == 0.0
    # The lifted wheel's touch-down speed: B x rate, well under 0.1 m/s.
    assert NOMINAL.wheelbase_m * P.landing_rate_radps <= 0.1


def test_landing_continues_while_descending():
    state, events = step(LANDING, two_wheel_inp(pitch=math.radians(10.0), psi=-0.5, rate=-0.2))
    assert state.mode is M.LANDING and events == ()


def test_landing_ends_in_four_wheel_when_contact_is_confirmed():
    level_psi = balance_psi_rad(NOMINAL, 0.0, "rear")  # the balance shear with the front just down
    state = LANDING
    for k in range(P.contact_ticks - 1):
        state, events = step(state, inp(tick=3000 + k, psi=level_psi))
        assert state.mode is M.LANDING and events == ()
    state, events = step(state, inp(tick=3100, psi=level_psi))
    assert state.mode is M.FOUR_WHEEL and only_event(events, "mode") == "LANDING -> FOUR_WHEEL: touch-down"


def test_landing_times_out_into_safe():
    at_limit = 1000 + P.landing_timeout_ticks
    assert step(LANDING, two_wheel_inp(tick=at_limit))[0].mode is M.LANDING
    state, _ = step(LANDING, two_wheel_inp(tick=at_limit + 1))
    assert state.mode is M.SAFE and "landing timed out" in state.reason


def test_landing_tipping_is_safe():
    state, _ = step(LANDING, two_wheel_inp(pitch=T_REAR + math.radians(21.0)))
    assert state.mode is M.SAFE and "tipping" in state.reason


@pytest.mark.parametrize("request_", [LAND, LIFT])
def test_requests_while_landing_are_refused(request_):
    state, events = step(LANDING, two_wheel_inp(req=request_))
    assert state.mode is M.LANDING and "landing" in only_event(events, "refused")


# -- the abort path from every mode, and SAFE ---------------------------------------------------------------

NON_SAFE = [
    (FOUR, inp()),
    (SWING, inp(pitch=0.1, rate=1.0, vf=0.3)),
    (TWO, two_wheel_inp()),
    (LANDING, two_wheel_inp()),
]


@pytest.mark.parametrize(("state", "inputs"), NON_SAFE, ids=lambda v: getattr(getattr(v, "mode", None), "name", ""))
def test_abort_from_every_mode_is_safe(state, inputs):
    new, events = step(state, inputs._replace(request=ABORT))
    assert new.mode is M.SAFE and new.reason == "abort requested" and new.entered_tick == inputs.tick
    assert only_event(events, "mode") == f"{state.mode.name} -> SAFE: abort requested"


@pytest.mark.parametrize(("state", "inputs"), NON_SAFE, ids=lambda v: getattr(getattr(v, "mode", None), "name", ""))
def test_a_sensor_fault_in_every_mode_is_safe(state, inputs):
    new, _ = step(state, inputs._replace(sensors_ok=False))
    assert new.mode is M.SAFE and new.reason == "sensor fault"


@pytest.mark.parametrize("request_", [NO_REQUEST, LIFT, LAND, ABORT])
def test_safe_is_latched(request_):
    state, events = step(SAFE, inp(req=request_))
    assert state.mode is M.SAFE and events == ()


def test_reset_leaves_safe_with_four_wheels_down_at_rest():
    state = SAFE._replace(contact_ticks=P.contact_ticks - 1)
    new, events = step(state, inp(req=RESET))
    assert new.mode is M.FOUR_WHEEL and new.reason == ""
    assert only_event(events, "mode") == "SAFE -> FOUR_WHEEL: reset"


@pytest.mark.parametrize(
    ("case", "contact", "kwargs", "reason"),
    [
        ("sensors failing", P.contact_ticks, {"ok": False}, "sensors failing"),
        ("contact not confirmed", 0, {}, "four wheels not down"),
        ("on two wheels", P.contact_ticks, {"pitch": 0.4}, "four wheels not down"),
        ("rolling", P.contact_ticks, {"vf": 0.025, "vr": 0.025}, "at rest"),
    ],
)
def test_reset_is_refused_when_a_guard_fails(case, contact, kwargs, reason):
    state, events = step(SAFE._replace(contact_ticks=contact), inp(req=RESET, **kwargs))
    assert state.mode is M.SAFE, case
    assert reason in only_event(events, "refused"), case


def test_safe_output_coasts_the_wheels_and_recentres_the_shear_gently():
    out = sm.safe_output(-0.5, 0.0, True)
    assert (out.enable_wheels, out.enable_struct, out.front_nm, out.rear_nm) == (False, True, 0.0, 0.0)
    assert out.struct_nm == sm.SAFE_STRUCT_LIMIT_NM  # towards psi = 0, limited
    assert sm.safe_output(0.1, 0.0, True).struct_nm == pytest.approx(-4.0)


@pytest.mark.parametrize(("psi", "rate", "ok"), [(0.1, 0.0, False), (math.nan, 0.0, True), (0.1, math.inf, True)])
def test_safe_output_disables_everything_without_trusted_sensors(psi, rate, ok):
    assert sm.safe_output(psi, rate, ok) == sm.SafeOutput(False, False, 0.0, 0.0, 0.0)


def test_modes_answer_what_they_allow():
    assert [m for m in StepperMode if m.balancing] == [M.TWO_WHEEL, M.LANDING]
    assert [m for m in StepperMode if m.four_wheels_expected] == [M.FOUR_WHEEL]
