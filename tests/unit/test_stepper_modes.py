"""The stepper's mode-transfer state machine (firmware.stepper.core.modes): every transition, every guard,
the abort path from each mode. Plain numbers: the estimates a tick would give, chosen per case (where a
number is the closed-loop traverse's, it says so)."""

from __future__ import annotations

import math

import pytest

from firmware.stepper.core import modes as sm
from firmware.stepper.core.modes import NO_REQUEST, Request, RequestKind, StepperMode
from firmware.stepper.core.params import NOMINAL, balance_pitch_rad, balance_psi_rad, struct_gravity_torque_nm

P = sm.ModeParams()
T_REAR = math.radians(27.0)  # lifts the front wheel 0.136 m: over a 0.12 m step
PSI_REAR = balance_psi_rad(NOMINAL, T_REAR, "rear")  # -0.142 rad
T_FRONT = math.radians(-20.0)
PSI_FRONT = balance_psi_rad(NOMINAL, T_FRONT, "front")
STEP_PITCH = math.asin(0.12 / 0.30)  # front wheels on top of a 0.12 m step, rear ones below
# The swing-up's hand-over shear: the CoG just ahead of the axle (balance pitch 2.5 deg), four wheels down.
PSI_LIFT_REAR = balance_psi_rad(NOMINAL, math.radians(2.5), "rear")  # -40.4 deg
PSI_LIFT_FRONT = balance_psi_rad(NOMINAL, math.radians(-2.5), "front")
LIFT = Request(RequestKind.LIFT, "rear", T_REAR)
LAND = Request(RequestKind.LAND)
ABORT = Request(RequestKind.ABORT)
RESET = Request(RequestKind.RESET)
TOUCH_DOWN = Request(RequestKind.TOUCH_DOWN)
M = StepperMode
LIMIT = NOMINAL.struct_range_rad - NOMINAL.struct_limit_switch_rad  # the shear where the limit switch closes


def inp(
    tick=1000, pitch=0.0, rate=0.0, psi=0.0, vf=0.0, vr=0.0, ground=0.0, ok=True, bias=True, req=NO_REQUEST, span=0.0
):
    return sm.ModeInputs(tick, pitch, rate, psi, vf, vr, ground, ok, bias, req, span)


def lift_inp(**kw):
    """At rest on four wheels at the swing-up's hand-over shear, asking for the lift."""
    return inp(**{"psi": PSI_LIFT_REAR, "req": LIFT, **kw})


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


def test_while_the_rear_climbs_the_face_any_pitch_between_floor_and_astride_is_down():
    for pitch in (-0.01, 0.0, 0.2, STEP_PITCH, STEP_PITCH + 0.01):
        assert sm.wheels_consistent(inp(pitch=pitch, ground=0.0, span=STEP_PITCH), P), pitch
    assert not sm.wheels_consistent(inp(pitch=STEP_PITCH + math.radians(1.5), span=STEP_PITCH), P)
    assert not sm.wheels_consistent(inp(pitch=-math.radians(1.5), span=STEP_PITCH), P)


def test_where_the_ground_is_not_known_no_contact_is_inferred():
    """The front over a step whose height is still to be detected: NaN."""
    assert not sm.wheels_consistent(inp(pitch=STEP_PITCH, ground=math.nan), P)


def test_a_balancing_swing_through_a_still_point_is_not_contact():
    """Measured in the traverse's DRIVE: the pitch dipped to 0.5 deg above a 0.12 m step's astride pitch, the
    inference consistent for ~50 ticks with the front tyre in the air (50 was the window before)."""
    state = TWO
    for k in range(100):
        state, _ = step(state, two_wheel_inp(tick=2000 + k, pitch=STEP_PITCH + 0.009, ground=STEP_PITCH, vf=0.0))
    assert state.mode is M.TWO_WHEEL and state.contact_ticks == 100 < P.contact_ticks


# -- FOUR_WHEEL --------------------------------------------------------------------------------------------


def test_four_wheel_stays_without_a_request():
    state, events = step(FOUR, inp())
    assert state.mode is M.FOUR_WHEEL and events == ()


def test_lift_on_the_rear_wheels_enters_swing_up():
    state, events = step(FOUR, lift_inp())
    assert (state.mode, state.side, state.target_pitch_rad, state.entered_tick) == (M.SWING_UP, "rear", T_REAR, 1000)
    assert only_event(events, "mode") == "FOUR_WHEEL -> SWING_UP: lift on the rear wheels"


def test_lift_on_the_front_wheels_enters_swing_up():
    state, _ = step(FOUR, inp(psi=PSI_LIFT_FRONT, req=Request(RequestKind.LIFT, "front", T_FRONT)))
    assert (state.mode, state.side) == (M.SWING_UP, "front")


def test_lift_at_the_hand_over_counts_the_contact_up_to_the_tick_before():
    """The swing-up hands over when the pitch has risen 1 deg (the contact's tolerance): that tick's
    inference fails, the contact confirmed until then counts."""
    state, _ = step(FOUR, lift_inp(pitch=math.radians(1.2)))
    assert state.mode is M.SWING_UP and state.contact_ticks == 0


def test_lift_as_the_closed_loop_traverse_asks_for_it():
    """The traverse's SHEAR -> RISE hand-over (seed 0): pitch 0.02 deg, psi -40.35 deg, both axles 2 mm/s."""
    state, _ = step(FOUR, lift_inp(pitch=math.radians(0.02), rate=0.001, psi=math.radians(-40.35), vf=0.002, vr=0.002))
    assert state.mode is M.SWING_UP


@pytest.mark.parametrize(
    ("case", "state", "kwargs", "reason"),
    [
        ("bias not learnt", FOUR, {"bias": False}, "gyro bias not learnt"),
        ("contact not confirmed", FOUR._replace(contact_ticks=0), {}, "contact not confirmed"),
        ("pitching", FOUR, {"rate": 0.06}, "moving"),
        ("rolling", FOUR, {"vf": 0.025, "vr": 0.025}, "moving"),
        ("CoG centred, not over the axle", FOUR, {"psi": 0.0}, "does not put the CoG over the rear axle"),
        (
            "CoG just outside the window",
            FOUR,
            {"psi": balance_psi_rad(NOMINAL, math.radians(5.1), "rear")},
            "does not put the CoG over",
        ),
        ("target no shear balances", FOUR, {"req": Request(RequestKind.LIFT, "rear", math.radians(70.0))}, "no shear"),
        ("target NaN", FOUR, {"req": Request(RequestKind.LIFT, "rear", math.nan)}, "no shear"),
        (
            "target needs the shear past the margin",
            FOUR,
            {"req": Request(RequestKind.LIFT, "rear", balance_pitch_rad(NOMINAL, -math.radians(52.0), "rear"))},
            "no shear",
        ),
        ("rear target below the ground", FOUR, {"req": Request(RequestKind.LIFT, "rear", -0.1)}, "does not lift"),
        (
            "front target above the ground",
            FOUR,
            {"psi": PSI_LIFT_FRONT, "req": Request(RequestKind.LIFT, "front", 0.02)},
            "does not lift",
        ),
    ],
)
def test_lift_is_refused_when_a_guard_fails(case, state, kwargs, reason):
    new, events = step(state, lift_inp(**kwargs))
    assert new.mode is M.FOUR_WHEEL, case
    assert reason in only_event(events, "refused"), case


def test_a_rear_target_at_the_ground_pitch_does_not_lift():
    """Balancing at the ground's own pitch would not lift the other pair (rear: psi -43 deg, level)."""
    _, events = step(FOUR, lift_inp(req=Request(RequestKind.LIFT, "rear", 0.0)))
    assert "does not lift" in only_event(events, "refused")


def test_land_on_four_wheels_is_refused():
    state, events = step(FOUR, inp(req=LAND))
    assert state.mode is M.FOUR_WHEEL and "already on four wheels" in only_event(events, "refused")


def test_four_wheel_pitch_far_off_the_ground_is_safe():
    state, events = step(FOUR, inp(pitch=math.radians(11.0)))
    assert state.mode is M.SAFE and "pitch off" in state.reason
    assert only_event(events, "mode").startswith("FOUR_WHEEL -> SAFE")


@pytest.mark.parametrize(
    ("case", "kwargs", "safe"),
    [
        ("astride the edge, at the astride pitch", {"pitch": STEP_PITCH, "ground": STEP_PITCH}, False),
        ("astride the edge, 11 deg below it", {"pitch": STEP_PITCH - math.radians(11.0), "ground": STEP_PITCH}, True),
        ("climbing, halfway down", {"pitch": STEP_PITCH / 2, "span": STEP_PITCH}, False),
        ("climbing, 11 deg below the floor", {"pitch": -math.radians(11.0), "span": STEP_PITCH}, True),
        ("climbing, 11 deg above astride", {"pitch": STEP_PITCH + math.radians(11.0), "span": STEP_PITCH}, True),
        ("ground not known", {"pitch": STEP_PITCH, "ground": math.nan}, False),
    ],
)
def test_four_wheel_tipping_is_judged_against_the_grounds_pitch_here(case, kwargs, safe):
    state, _ = step(FOUR, inp(**kwargs))
    assert (state.mode is M.SAFE) == safe, case


def test_touch_down_on_four_wheels_changes_nothing():
    """The contact inference saw the touch-down first (LANDING -> FOUR_WHEEL): the traverse's own comes late."""
    state, events = step(FOUR, inp(pitch=STEP_PITCH, ground=STEP_PITCH, req=TOUCH_DOWN))
    assert state.mode is M.FOUR_WHEEL and events == ()


def test_reset_on_four_wheels_is_refused():
    state, events = step(FOUR, inp(req=RESET))
    assert state.mode is M.FOUR_WHEEL and "not in SAFE" in only_event(events, "refused")


# -- SWING_UP ----------------------------------------------------------------------------------------------


def test_swing_up_continues_while_rising():
    state, events = step(SWING, inp(pitch=math.radians(10.0), rate=1.5, vf=0.3))
    assert state.mode is M.SWING_UP and events == ()


@pytest.mark.parametrize("offset_deg", [-4.9, 0.0, 4.9])
def test_swing_up_is_caught_near_the_target_at_low_rate(offset_deg):
    state, events = step(SWING, two_wheel_inp(pitch=T_REAR + math.radians(offset_deg), rate=0.4))
    assert state.mode is M.TWO_WHEEL and state.entered_tick == 1000
    assert only_event(events, "mode") == "SWING_UP -> TWO_WHEEL: caught at the balance pitch"


@pytest.mark.parametrize(
    ("case", "kwargs"),
    [("outside the catch window", {"pitch": T_REAR - math.radians(5.1)}), ("too fast", {"rate": 0.6})],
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


def test_swing_up_timeout_outlasts_the_longest_rise():
    """The traverse rises in 2 s, the swing-up's own default in 3 s: neither may time out."""
    assert P.swing_up_timeout_ticks * 0.001 >= 1.5 * 3.0


def test_a_caught_swing_up_does_not_swallow_a_land_request_of_the_same_tick():
    """A rise that drives may hand over to LAND the tick it is caught: judged in TWO_WHEEL, accepted."""
    state, events = step(SWING, two_wheel_inp(rate=0.1, req=LAND))
    assert state.mode is M.LANDING
    assert [e.text for e in events] == [
        "SWING_UP -> TWO_WHEEL: caught at the balance pitch",
        "TWO_WHEEL -> LANDING: landing",
    ]


def test_swing_up_times_out_into_safe():
    rising = {"pitch": math.radians(10.0), "rate": 1.0, "vf": 0.3}
    at_limit = 1000 + P.swing_up_timeout_ticks
    assert step(SWING, inp(tick=at_limit, **rising))[0].mode is M.SWING_UP
    state, _ = step(SWING, inp(tick=at_limit + 1, **rising))
    assert state.mode is M.SAFE and "timed out" in state.reason


@pytest.mark.parametrize("request_", [LAND, LIFT, RESET, TOUCH_DOWN])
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
    psi = -LIMIT - 1e-3
    state, _ = step(TWO, two_wheel_inp(psi=psi, pitch=balance_pitch_rad(NOMINAL, psi, "rear")))
    assert state.mode is M.SAFE and "limit switch" in state.reason


def test_two_wheel_unexpected_touch_down_returns_to_four_wheel():
    """The lifted front wheel set down on a step's top: pitch at the step's, both pairs rolling alike."""
    state = TWO._replace(contact_ticks=P.contact_ticks - 1)
    state, events = step(state, two_wheel_inp(pitch=STEP_PITCH, ground=STEP_PITCH, vf=0.0))
    assert state.mode is M.FOUR_WHEEL and "unexpected touch-down" in only_event(events, "mode")


def test_land_as_the_closed_loop_traverse_asks_for_it():
    """The traverse's DRIVE -> LAND (seed 0): 2.2 deg above the balance pitch, pitch rate -0.034 rad/s, the
    rear axle still rolling at 0.054 m/s (filtered); both refused by the standstill bounds before."""
    state, _ = step(TWO, two_wheel_inp(pitch=T_REAR + math.radians(2.2), rate=-0.034, vr=0.054, req=LAND))
    assert state.mode is M.LANDING


def test_land_from_two_wheel_enters_landing():
    state, events = step(TWO, two_wheel_inp(pitch=T_REAR + 0.01, req=LAND))
    assert state.mode is M.LANDING and state.landing_start_pitch_rad == T_REAR + 0.01
    assert only_event(events, "mode") == "TWO_WHEEL -> LANDING: landing"


@pytest.mark.parametrize(
    ("case", "kwargs", "reason"),
    [
        ("pitching", {"rate": P.land_rate_radps + 0.01}, "moving"),
        ("driving", {"vr": P.land_speed_mps + 0.01}, "moving"),
        ("off the balance pitch", {"pitch": T_REAR + math.radians(6.1)}, "not at the balance pitch"),
    ],
)
def test_land_is_refused_when_a_guard_fails(case, kwargs, reason):
    state, events = step(TWO, two_wheel_inp(req=LAND, **kwargs))
    assert state.mode is M.TWO_WHEEL
    assert reason in only_event(events, "refused"), case


@pytest.mark.parametrize("request_", [LIFT, TOUCH_DOWN, RESET])
def test_lift_touch_down_and_reset_on_two_wheels_are_refused(request_):
    state, events = step(TWO, two_wheel_inp(req=request_))
    assert state.mode is M.TWO_WHEEL and "on two wheels" in only_event(events, "refused")


# -- LANDING -----------------------------------------------------------------------------------------------


def test_landing_ends_in_four_wheel_at_the_traverses_touch_down():
    """The traverse's detector (seed 0): the pitch down 6.4 deg since the landing began, nearly still."""
    state, events = step(LANDING, two_wheel_inp(pitch=T_REAR - math.radians(6.4), rate=-0.01, psi=-0.2, req=TOUCH_DOWN))
    assert state.mode is M.FOUR_WHEEL and only_event(events, "mode") == "LANDING -> FOUR_WHEEL: touch-down"


def test_a_touch_down_before_any_descent_is_refused():
    state, events = step(LANDING, two_wheel_inp(pitch=T_REAR - math.radians(0.9), req=TOUCH_DOWN))
    assert state.mode is M.LANDING and "has not come down" in only_event(events, "refused")


def test_landing_timeout_outlasts_lowering_the_shear_to_the_limit_switch():
    """The traverse lowers its shear at 0.1 rad/s: from the balance shear of the target to the limit switch."""
    assert P.landing_timeout_ticks * 0.001 > (LIMIT - abs(PSI_REAR)) / 0.1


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
    assert state.mode is M.FOUR_WHEEL and only_event(events, "mode") == "LANDING -> FOUR_WHEEL: touch-down (contact)"


def test_landing_times_out_into_safe():
    at_limit = 1000 + P.landing_timeout_ticks
    assert step(LANDING, two_wheel_inp(tick=at_limit))[0].mode is M.LANDING
    state, _ = step(LANDING, two_wheel_inp(tick=at_limit + 1))
    assert state.mode is M.SAFE and "landing timed out" in state.reason


def test_landing_tipping_is_safe():
    state, _ = step(LANDING, two_wheel_inp(pitch=T_REAR + math.radians(21.0)))
    assert state.mode is M.SAFE and "tipping" in state.reason


@pytest.mark.parametrize("request_", [LAND, LIFT, RESET])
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


@pytest.mark.parametrize(("state", "inputs"), NON_SAFE, ids=lambda v: getattr(getattr(v, "mode", None), "name", ""))
def test_the_shear_past_its_limit_switch_in_every_mode_is_safe(state, inputs):
    for psi in (LIMIT + 1e-3, -LIMIT - 1e-3):
        new, _ = step(state, inputs._replace(psi_rad=psi))
        assert new.mode is M.SAFE and "limit switch" in new.reason


def test_enter_safe_latches_with_the_reason_once():
    state, events = sm.enter_safe(TWO, 1234, "sensor frames lost")
    assert (state.mode, state.reason, state.entered_tick) == (M.SAFE, "sensor frames lost", 1234)
    assert only_event(events, "mode") == "TWO_WHEEL -> SAFE: sensor frames lost"
    assert sm.enter_safe(state, 1300, "again") == (state, ())


@pytest.mark.parametrize("request_", [NO_REQUEST, LIFT, LAND, ABORT, TOUCH_DOWN])
def test_safe_is_latched(request_):
    state, events = step(SAFE, inp(req=request_))
    assert state.mode is M.SAFE and events == ()


def test_reset_leaves_safe_with_four_wheels_down_at_rest():
    state = SAFE._replace(contact_ticks=P.contact_ticks - 1)
    assert sm.reset_refusal(state, inp(), P) is None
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
    assert reason in sm.reset_refusal(SAFE._replace(contact_ticks=contact), inp(**kwargs), P)


HOLD = sm.SafeHold(psi_rad=0.2, front_x_m=1.0, rear_x_m=0.7)
STILL = sm.SafeMeasured(0.2, 0.0, STEP_PITCH, 1.0, 0.7, 0.0, 0.0)


def test_safe_output_holds_the_shear_against_gravity_and_both_axles_where_they_stood():
    out = sm.safe_output(STILL, HOLD, True)
    assert (out.enable_wheels, out.enable_struct) == (True, True)
    assert out.front_nm == out.rear_nm == 0.0  # where they stood, still
    assert out.struct_nm == pytest.approx(struct_gravity_torque_nm(NOMINAL, 0.2, STEP_PITCH, "rear"))
    rolled = STILL._replace(front_x_m=1.01, rear_x_m=0.69, front_speed_mps=0.1)  # front 1 cm on, rear 1 cm back
    out = sm.safe_output(rolled, HOLD, True)
    assert out.front_nm == pytest.approx(-0.01 * sm.SAFE_AXLE_KP_NM_PER_M - 0.1 * sm.SAFE_AXLE_KD_NM_PER_MPS)
    assert out.rear_nm == pytest.approx(0.01 * sm.SAFE_AXLE_KP_NM_PER_M)
    far = STILL._replace(rear_x_m=0.0)  # limited to the drivers' range
    assert sm.safe_output(far, HOLD, True).rear_nm == sm.SAFE_WHEEL_LIMIT_NM


def test_safe_output_follows_the_shear_reference_it_is_given():
    moving = HOLD._replace(psi_rad=0.3, psi_rate_radps=0.1)
    gravity = struct_gravity_torque_nm(NOMINAL, 0.2, STEP_PITCH, "rear")
    expected = gravity + 0.1 * sm.SAFE_STRUCT_KP_NM_PER_RAD + 0.1 * sm.SAFE_STRUCT_KD_NM_PER_RADPS
    assert sm.safe_output(STILL, moving, True).struct_nm == pytest.approx(min(sm.SAFE_STRUCT_LIMIT_NM, expected))


def test_safe_output_holds_the_beams_weight_where_the_former_law_could_not():
    """At the shear's 45 deg the beam's weight needs ~21 N m: beyond the former law's 15 N m limit."""
    psi = -math.radians(45.0)
    pitch = balance_pitch_rad(NOMINAL, psi, "rear")
    gravity = struct_gravity_torque_nm(NOMINAL, psi, pitch, "rear")
    assert abs(gravity) > 15.0
    out = sm.safe_output(STILL._replace(psi_rad=psi, pitch_rad=pitch), HOLD._replace(psi_rad=psi), True)
    assert out.struct_nm == pytest.approx(gravity)


@pytest.mark.parametrize(
    ("measured", "ok"),
    [(STILL, False), (STILL._replace(psi_rad=math.nan), True), (STILL._replace(psi_rate_radps=math.inf), True)],
)
def test_safe_output_disables_everything_without_trusted_sensors(measured, ok):
    assert sm.safe_output(measured, HOLD, ok) == sm.SafeOutput(False, False, 0.0, 0.0, 0.0)


def test_modes_answer_what_they_allow():
    assert [m for m in StepperMode if m.balancing] == [M.TWO_WHEEL, M.LANDING]
    assert [m for m in StepperMode if m.four_wheels_expected] == [M.FOUR_WHEEL]
