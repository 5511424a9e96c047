"""Stepper step traverse (firmware.stepper.core.traverse): its geometry and the pure step's hand-over, climb
and on-top laws, on plain numbers. The closed loop against MuJoCo is tests/integration/test_stepper_traverse.py.
"""

from __future__ import annotations

import itertools
import math

import pytest

from firmware.stepper.core import balancer as bal
from firmware.stepper.core import traverse as tr
from firmware.stepper.core.params import NOMINAL, balance_pitch_rad, balance_psi_rad, cog_in_axle_frame_m

DT = 0.001
STEP_H_M = 0.12
ASTRIDE_RAD = math.asin(STEP_H_M / NOMINAL.wheelbase_m)  # 23.6 deg: front on the step, rear on the floor
PARAMS = tr.traverse_params(1.0, math.asin(0.14 / NOMINAL.wheelbase_m))
R = NOMINAL.wheel_radius_m


def cog_fraction(psi_rad: float, pitch_rad: float) -> float:
    """Where the CoG lies horizontally between the rear axle (0) and the front axle (1), four wheels down."""
    x, z = cog_in_axle_frame_m(NOMINAL, psi_rad)
    half, c, s = NOMINAL.wheelbase_m / 2.0, math.cos(pitch_rad), math.sin(pitch_rad)
    return ((x + half) * c - z * s) / (NOMINAL.wheelbase_m * c)


@pytest.mark.parametrize("pitch_deg", [0.0, 10.0, 23.6])
@pytest.mark.parametrize("fraction", [0.3, 0.5, 0.8])
def test_four_wheel_psi_puts_the_cog_at_the_fraction_between_the_axles(pitch_deg: float, fraction: float):
    pitch = math.radians(pitch_deg)
    psi = tr.four_wheel_psi_rad(NOMINAL, pitch, fraction)
    assert cog_fraction(psi, pitch) == pytest.approx(fraction, abs=1e-9)


def test_four_wheel_psi_is_zero_level_and_midway_and_nan_out_of_reach():
    assert tr.four_wheel_psi_rad(NOMINAL, 0.0, 0.5) == pytest.approx(0.0, abs=1e-12)
    # Astride the step the shear cannot bring the CoG past 88 % of the way to the front axle.
    assert math.isnan(tr.four_wheel_psi_rad(NOMINAL, ASTRIDE_RAD, 0.95))


def test_astride_the_step_no_shear_balances_on_the_front_wheels():
    """Why the rear is not lifted by a swing-up onto the front pair (the module docstring): at the astride
    pitch no shear in the range puts the CoG over the front axle, and the front balance pitch tops out at
    10.6 deg with the shear at its limit switch."""
    assert math.isnan(balance_psi_rad(NOMINAL, ASTRIDE_RAD, "front"))
    switch = NOMINAL.struct_range_rad - NOMINAL.struct_limit_switch_rad
    assert math.degrees(balance_pitch_rad(NOMINAL, switch, "front")) == pytest.approx(10.6, abs=0.1)
    # The CoG stays behind the front axle: at most 88 % of the way there, 3.3 cm short of it.
    assert cog_fraction(switch, ASTRIDE_RAD) == pytest.approx(0.88, abs=0.005)
    assert (1.0 - cog_fraction(switch, ASTRIDE_RAD)) * NOMINAL.wheelbase_m * math.cos(ASTRIDE_RAD) > 0.03


def inputs(pitch_rad: float = ASTRIDE_RAD, rate: float = 0.0, rear: float = 0.0, front: float = 0.0, psi=0.3):
    return tr.TraverseInputs(pitch_rad, rate, rear, front, psi)


def state_in(phase: tr.TraversePhase, i: tr.TraverseInputs, **fields) -> tr.TraverseState:
    """A traverse state in ``phase`` at rest at ``i``, its axles held where ``i`` puts them."""
    x_rear = R * (i.wheel_rear_rad + i.psi_rad - i.pitch_rad)
    x_front = R * (i.wheel_front_rad + i.psi_rad - i.pitch_rad)
    base = tr.TraverseState(
        phase=phase,
        initialized=True,
        last_wheel_rad=i.wheel_rear_rad,
        last_psi_rad=i.psi_rad,
        last_front_rad=i.wheel_front_rad,
        psi_hold_rad=i.psi_rad,
        psi_ref_rad=i.psi_rad,
        psi_to_rad=i.psi_rad,
        hold_rear_x_m=x_rear,
        hold_front_x_m=x_front,
        touch_pitch_rad=i.pitch_rad,
        height_m=STEP_H_M,
    )
    return base._replace(**fields)


def test_the_hand_over_holds_still_at_rest_and_drives_the_rear_back_when_the_nose_rises():
    at_rest = inputs()
    state = state_in(tr.TraversePhase.TOUCHED_DOWN, at_rest, phase_ticks=10**6)  # ramp done
    _, out = tr.traverse_step(state, at_rest, PARAMS, DT)
    assert out.rear_nm == pytest.approx(0.0, abs=1e-9) and out.front_nm == pytest.approx(0.0, abs=1e-9)
    assert not out.four_wheels_expected  # the front may lift: no pitch correction
    # The nose 0.5 deg up and rising: a backward rear torque (its reaction pitches the body down), the
    # rear axle's hold faded out so it does not cancel it.
    up = inputs(pitch_rad=ASTRIDE_RAD + math.radians(0.5), rate=0.05)
    state = state_in(tr.TraversePhase.TOUCHED_DOWN, at_rest, phase_ticks=10**6)
    _, out = tr.traverse_step(state, up, PARAMS, DT)
    k_pitch, k_rate, _, _ = PARAMS.balancer.gains.at(at_rest.psi_rad)
    assert out.rear_nm == pytest.approx(-(k_pitch * math.radians(0.5) + k_rate * 0.05), rel=1e-6)
    assert out.rear_nm < -1.0


def test_the_hand_over_shears_forward_to_the_climb_shear_and_the_climb_drives_before_the_ramp_ends():
    at_rest = inputs(psi=-0.22)
    target = tr.four_wheel_psi_rad(NOMINAL, ASTRIDE_RAD, PARAMS.shift_fraction)
    state = state_in(tr.TraversePhase.TOUCHED_DOWN, at_rest, psi_to_rad=target)
    refs, phases, rear = [], [], []
    for _ in range(round(PARAMS.shift_duration_s / DT) + 1):
        state, out = tr.traverse_step(state, at_rest, PARAMS, DT)
        refs.append(state.psi_ref_rad)
        phases.append(out.phase)
        rear.append(out.rear_nm)
    assert refs[0] == pytest.approx(-0.22, abs=1e-6) and refs[-1] == pytest.approx(target, abs=1e-6)
    assert all(b >= a - 1e-12 for a, b in itertools.pairwise(refs))  # forward only, one ramp across phases
    # The climb takes over ``climb_overlap_s`` before the ramp ends and drives forward (stalled here: the
    # speed PI's torque grows).
    switch = phases.index(tr.TraversePhase.CLIMB)
    assert switch * DT == pytest.approx(PARAMS.shift_duration_s - PARAMS.climb_overlap_s, abs=2 * DT)
    assert set(phases[:switch]) == {tr.TraversePhase.TOUCHED_DOWN} and rear[-1] > 0.5


def test_a_hand_over_after_the_pre_shift_ramps_the_rest_in_its_share_of_the_time():
    at_rest = inputs(psi=-0.22)
    target = tr.four_wheel_psi_rad(NOMINAL, ASTRIDE_RAD, PARAMS.shift_fraction)
    state = state_in(tr.TraversePhase.TOUCHED_DOWN, at_rest, psi_to_rad=target, shift_left=0.5)
    phases = []
    for _ in range(round(0.5 * PARAMS.shift_duration_s / DT) + 1):
        state, out = tr.traverse_step(state, at_rest, PARAMS, DT)
        phases.append(out.phase)
    assert state.psi_ref_rad == pytest.approx(target, abs=1e-6)  # the ramp done in half the time
    switch = phases.index(tr.TraversePhase.CLIMB)  # and the climb's start scaled with it
    assert switch * DT == pytest.approx(0.5 * (PARAMS.shift_duration_s - PARAMS.climb_overlap_s), abs=2 * DT)


def land_state(pitch_rad: float, **fields) -> tuple[tr.TraverseState, tr.TraverseInputs]:
    """LAND's slow part past the pre-shift's delay, balanced at ``pitch_rad`` on the rear wheels."""
    psi = balance_psi_rad(NOMINAL, pitch_rad, "rear")
    i = inputs(pitch_rad=pitch_rad, psi=psi)
    ticks = round(PARAMS.land_shift_delay_s / DT) + 5
    base = state_in(tr.TraversePhase.LAND, i, land_fast=False, slow_ticks=ticks, height_m=math.nan)
    return base._replace(**fields), i


def test_land_pre_shifts_the_cog_forward_near_the_top_after_its_fast_part_but_not_in_safes_descent():
    pitch = PARAMS.land_slow_pitch_rad - math.radians(0.5)  # in the slow part: the tyre near the top
    state, i = land_state(pitch, land_had_fast=True)
    after, _ = tr.traverse_step(state, i, PARAMS, DT)
    assert after.psi_ref_rad == pytest.approx(state.psi_ref_rad + PARAMS.land_shift_rate_radps * DT, abs=1e-9)
    assert after.shift_pitch0_rad == pitch  # the falling pitch's start, and the height's balance pitch
    assert after.shift_balance0_rad == pytest.approx(pitch, abs=1e-6)
    # SAFE's descent (no fast part: from any height) lowers the shear, slowly.
    state, i = land_state(pitch, land_had_fast=False)
    after, _ = tr.traverse_step(state, i, PARAMS, DT)
    assert after.psi_ref_rad == pytest.approx(state.psi_ref_rad + PARAMS.land_psi_rate_radps * DT, abs=1e-9)
    assert math.isnan(after.shift_pitch0_rad)


def test_the_climb_pushes_the_front_harder_than_the_rear_climbs():
    """The face's friction lifts the rear only if the front pair presses it against the face harder than the
    rear tyre's torque asks of the friction: front torque = ratio x rear, ratio > 1 / mu."""
    i = inputs(psi=tr.four_wheel_psi_rad(NOMINAL, ASTRIDE_RAD, PARAMS.climb_fraction))
    state = state_in(tr.TraversePhase.CLIMB, i, phase_ticks=10)
    for _ in range(300):  # stalled at the face: the speed PI's integral builds the torque up
        state, out = tr.traverse_step(state, i, PARAMS, DT)
    assert out.rear_nm > 1.0
    assert out.front_nm == pytest.approx(PARAMS.climb_front_ratio * out.rear_nm, rel=1e-9)
    assert PARAMS.climb_front_ratio > 1.0 / 0.9  # the tyres' friction
    assert state.phase is tr.TraversePhase.CLIMB


def test_on_top_is_the_pitch_down_by_most_of_the_astride_pitch_relative_to_the_touch_down_and_still():
    touch_pitch = ASTRIDE_RAD + math.radians(1.5)  # the gyro's pitch at the touch-down, 1.5 deg off
    start = inputs(pitch_rad=touch_pitch)
    state = state_in(tr.TraversePhase.CLIMB, start, phase_ticks=10)
    # Level by the gyro, but only 75 % of the astride pitch below the touch-down's: still climbing.
    low = inputs(pitch_rad=touch_pitch - 0.75 * ASTRIDE_RAD)
    for _ in range(200):
        state, out = tr.traverse_step(state, low, PARAMS, DT)
    assert state.phase is tr.TraversePhase.CLIMB
    down = inputs(pitch_rad=touch_pitch - 0.9 * ASTRIDE_RAD)
    for _ in range(PARAMS.on_top_ticks):
        state, out = tr.traverse_step(state, down, PARAMS, DT)
    assert state.phase is tr.TraversePhase.ON_TOP and state.on_top_tick == state.tick
    state, out = tr.traverse_step(state, down, PARAMS, DT)
    assert out.four_wheels_expected and out.reference_pitch_rad == 0.0  # level ground again
    assert state.psi_to_rad == pytest.approx(0.0, abs=1e-12)  # the CoG back midway


def test_on_top_also_when_the_rear_has_rolled_far_whatever_the_pitch_says():
    """A height estimate too high (or the gyro's drift) can hide the pitch's drop: the distance the rear
    rolled since the touch-down ends the climb anyway (a trial drove on over the far end without this)."""
    start = inputs()
    state = state_in(tr.TraversePhase.CLIMB, start, phase_ticks=10)
    near = 0.5 * PARAMS.climb_max_m  # rolled half the limit [m]: pitch unchanged, still climbing
    far = PARAMS.climb_max_m + 0.01
    state, _ = tr.traverse_step(state, start._replace(wheel_rear_rad=near / R), PARAMS, DT)
    assert state.phase is tr.TraversePhase.CLIMB and state.on_top_count == 0
    for _ in range(PARAMS.on_top_ticks):
        state, _ = tr.traverse_step(state, start._replace(wheel_rear_rad=far / R), PARAMS, DT)
    assert state.phase is tr.TraversePhase.ON_TOP


def test_the_balancer_holds_an_overridden_equilibrium_pitch():
    params = bal.balancer_params("rear")
    pitch = math.radians(23.6)
    inp = bal.BalancerInputs(pitch, 0.0, 0.0, -0.22, -0.22)
    _, default = bal.balancer_step(bal.initial_balancer(), inp, params, DT)
    _, held = bal.balancer_step(bal.initial_balancer(), inp._replace(pitch0_rad=pitch), params, DT)
    assert held.rear_nm == pytest.approx(0.0, abs=1e-9)  # at its (overridden) equilibrium, at rest
    assert abs(default.rear_nm) > 0.1  # the balance pitch of psi = -0.22 is not 23.6 deg
