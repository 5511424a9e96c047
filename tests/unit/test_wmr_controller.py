"""wmr control step (firmware.wmr.core.controller): the mode function, FAILSAFE, saturation, config checks.

The trajectory is a fake with the interface control_step needs (duration_s, sample(t) -> 7-tuple), so
these tests do not depend on firmware.common.core.trajectory.
"""

from __future__ import annotations

import itertools
import math

import pytest

from firmware.common.core.tracking_error import Posture
from firmware.wmr.core.controller import (
    ControlInputs,
    WheelCommand,
    WmrControllerConfig,
    WmrMode,
    control_step,
    initial_controller_state,
    next_mode,
)
from firmware.wmr.core.vsc import Reference, VscGains

DT = 1e-3
IDLE, TRACKING, HOLDING, FAILSAFE = WmrMode.IDLE, WmrMode.TRACKING, WmrMode.HOLDING, WmrMode.FAILSAFE


class FakeTrajectory:
    """A fixed reference posture, at rest, for ``duration_s``; records the times it was sampled at."""

    def __init__(self, duration_s: float, posture: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.duration_s = duration_s
        self.posture = posture
        self.sampled: list[float] = []

    def sample(self, t_s: float) -> Reference:
        self.sampled.append(t_s)
        return Reference(*self.posture, 0.0, 0.0, 0.0, 0.0)


def _still(tick: int, *, fault: bool = False) -> ControlInputs:
    """A robot standing at its start pose: counters and gyro at zero."""
    return ControlInputs(tick, 0, 0, 0.0, fault)


def _run(config, trajectory, faults=(), ticks: int = 1):
    """``ticks`` control steps from the initial state; returns the list of (state, command, telemetry, events)."""
    state = initial_controller_state(config)
    results = []
    for tick in range(ticks):
        state, command, telemetry, events = control_step(
            state, _still(tick, fault=tick in faults), trajectory, config, DT
        )
        results.append((state, command, telemetry, events))
    return results


# -- next_mode: every transition and guard ----------------------------------------------------------------


def test_idle_stays_idle_without_start():
    assert next_mode(IDLE, start=False, finished=False, sensor_fault=False) is IDLE
    assert next_mode(IDLE, start=False, finished=True, sensor_fault=False) is IDLE


def test_idle_to_tracking_on_start():
    assert next_mode(IDLE, start=True, finished=False, sensor_fault=False) is TRACKING


def test_tracking_stays_tracking_until_finished():
    assert next_mode(TRACKING, start=False, finished=False, sensor_fault=False) is TRACKING
    assert next_mode(TRACKING, start=True, finished=False, sensor_fault=False) is TRACKING


def test_tracking_to_holding_when_finished():
    assert next_mode(TRACKING, start=True, finished=True, sensor_fault=False) is HOLDING
    assert next_mode(TRACKING, start=False, finished=True, sensor_fault=False) is HOLDING


def test_holding_stays_holding():
    for start, finished in itertools.product((False, True), repeat=2):
        assert next_mode(HOLDING, start=start, finished=finished, sensor_fault=False) is HOLDING


@pytest.mark.parametrize("mode", list(WmrMode))
def test_sensor_fault_leads_to_failsafe_from_every_mode(mode):
    for start, finished in itertools.product((False, True), repeat=2):
        assert next_mode(mode, start=start, finished=finished, sensor_fault=True) is FAILSAFE


def test_failsafe_is_latched():
    for start, finished in itertools.product((False, True), repeat=2):
        assert next_mode(FAILSAFE, start=start, finished=finished, sensor_fault=False) is FAILSAFE


# The whole table, written out: (mode, start, finished) -> mode without a fault.
_TABLE = {
    (IDLE, False, False): IDLE,
    (IDLE, False, True): IDLE,
    (IDLE, True, False): TRACKING,
    (IDLE, True, True): TRACKING,  # starts; the next tick sees "finished" and holds
    (TRACKING, False, False): TRACKING,
    (TRACKING, True, False): TRACKING,
    (TRACKING, False, True): HOLDING,
    (TRACKING, True, True): HOLDING,
    **{(HOLDING, s, f): HOLDING for s, f in itertools.product((False, True), repeat=2)},
    **{(FAILSAFE, s, f): FAILSAFE for s, f in itertools.product((False, True), repeat=2)},
}


@pytest.mark.parametrize(("key", "expected"), list(_TABLE.items()), ids=lambda v: str(v))
def test_transition_table(key, expected):
    mode, start, finished = key
    assert next_mode(mode, start=start, finished=finished, sensor_fault=False) is expected
    assert next_mode(mode, start=start, finished=finished, sensor_fault=True) is FAILSAFE


def test_table_covers_every_case():
    assert len(_TABLE) == len(WmrMode) * 4


# -- control_step ---------------------------------------------------------------------------------------------


def test_first_step_starts_tracking_and_reports_the_transition():
    [(state, command, _, events)] = _run(WmrControllerConfig(), FakeTrajectory(1.0))
    assert state.mode is TRACKING
    assert events == ("mode IDLE -> TRACKING at tick 0",)
    assert command.enable


def test_standstill_before_the_trajectory_starts():
    trajectory = FakeTrajectory(1.0)
    results = _run(WmrControllerConfig(start_delay_s=0.5), trajectory, ticks=3)
    # t_s counts from -start_delay_s; the reference is held at its t = 0 sample meanwhile.
    assert [r[2].t_s for r in results] == pytest.approx([-0.5, -0.499, -0.498])
    assert trajectory.sampled == [0.0, 0.0, 0.0]


def test_at_rest_on_the_reference_the_command_is_enabled_and_near_zero():
    [(_, command, telemetry, _)] = _run(WmrControllerConfig(), FakeTrajectory(1.0))
    assert telemetry.s == (0.0, 0.0)
    assert command.enable
    assert abs(command.tau_r_nm) < 1e-12 and abs(command.tau_l_nm) < 1e-12  # G(beta, 0) = 0


def test_tracking_to_holding_when_the_trajectory_ends():
    config = WmrControllerConfig(start_delay_s=0.0)
    results = _run(config, FakeTrajectory(0.005), ticks=8)
    modes = [r[0].mode for r in results]
    # t_s = tick * dt; finished once t_s > 0.005: tick 6.
    assert modes == [TRACKING] * 6 + [HOLDING] * 2
    assert results[6][3] == ("mode TRACKING -> HOLDING at tick 6",)
    assert all(r[3] == () for r in results[1:6] + results[7:])
    assert results[7][1].enable  # holding still drives to the final posture


@pytest.mark.parametrize("fault_tick", [0, 3, 10])
def test_failsafe_on_sensor_fault_commands_zero_torque_disabled_and_braking(fault_tick):
    # Tick 0: from IDLE; tick 3: from TRACKING; tick 10: from HOLDING (the trajectory ended at tick 6).
    config = WmrControllerConfig(start_delay_s=0.0, vsc=VscGains(k=10.0))
    trajectory = FakeTrajectory(0.005, posture=(0.3, 0.1, 0.2))  # an error, so torques would be non-zero
    results = _run(config, trajectory, faults={fault_tick}, ticks=fault_tick + 5)
    before = results[fault_tick - 1][0].mode if fault_tick else IDLE
    assert before is {0: IDLE, 3: TRACKING, 10: HOLDING}[fault_tick]
    if fault_tick:
        assert results[fault_tick - 1][1].tau_r_nm != 0.0
    for state, command, telemetry, _ in results[fault_tick:]:  # latched after the fault clears
        assert state.mode is FAILSAFE
        assert command == WheelCommand(False, 0.0, 0.0, brake=True)  # the wheels brake
        assert (state.tau_r_nm, state.tau_l_nm) == (0.0, 0.0)  # the observer predicts with what was sent
        assert (telemetry.tau_r_nm, telemetry.tau_l_nm) == (0.0, 0.0)
    assert results[fault_tick][3] == (f"mode {before.name} -> FAILSAFE at tick {fault_tick}",)


@pytest.mark.parametrize("limit", [10.0, 2.5])
@pytest.mark.parametrize(("posture", "sign"), [((0.0, 1.0, 0.0), None), ((-1.0, 0.0, 0.0), -1.0)])
def test_torque_is_saturated_at_the_limit(limit, posture, sign):
    # 1 m of error with k = 10: |u| ~ 1000 and |tau| ~ 500 N m before the limit.
    config = WmrControllerConfig(vsc=VscGains(k=10.0), torque_limit_nm=limit)
    [(state, command, telemetry, _)] = _run(config, FakeTrajectory(1.0, posture=posture))
    assert command.enable
    assert max(abs(command.tau_r_nm), abs(command.tau_l_nm)) == limit
    assert abs(command.tau_r_nm) <= limit and abs(command.tau_l_nm) <= limit
    if sign is not None:  # reference 1 m behind: both wheels brake at the limit
        assert (command.tau_r_nm, command.tau_l_nm) == (sign * limit, sign * limit)
    assert (telemetry.tau_r_nm, telemetry.tau_l_nm) == (command.tau_r_nm, command.tau_l_nm)
    assert (state.tau_r_nm, state.tau_l_nm) == (command.tau_r_nm, command.tau_l_nm)


def test_reference_to_the_left_saturates_both_wheels_forward():
    config = WmrControllerConfig(vsc=VscGains(k=10.0))
    [(_, command, _, _)] = _run(config, FakeTrajectory(1.0, posture=(0.0, 1.0, 0.0)))
    # s = C (0, 1, 0) = (-100, 100): q_c_dot = (+, +): forward and left; H (1, 1) > 0 on both wheels.
    assert (command.tau_r_nm, command.tau_l_nm) == (10.0, 10.0)


def test_start_pose_is_the_estimators_initial_pose():
    config = WmrControllerConfig(start_pose=Posture(1.0, -2.0, 0.5))
    [(_, _, telemetry, _)] = _run(config, FakeTrajectory(1.0, posture=(1.0, -2.0, 0.5)))
    assert telemetry.posture == Posture(1.0, -2.0, 0.5)
    assert tuple(telemetry.p_ec) == (0.0, 0.0, 0.0)


# -- configuration -------------------------------------------------------------------------------------


def test_config_rejects_an_unknown_controller():
    with pytest.raises(ValueError, match="controller must be 'vsc' or 'kanayama', not 'pid'"):
        WmrControllerConfig(controller="pid")


def test_config_rejects_kanayama_without_gains():
    with pytest.raises(ValueError, match="kanayama controller needs KanayamaGains"):
        WmrControllerConfig(controller="kanayama")


@pytest.mark.parametrize("limit", [0.0, -1.0, math.nan, math.inf, -math.inf])
def test_config_rejects_a_non_positive_or_non_finite_torque_limit(limit):
    with pytest.raises(ValueError, match="torque limit must be positive"):
        WmrControllerConfig(torque_limit_nm=limit)


def test_config_defaults_are_valid():
    config = WmrControllerConfig()
    assert (config.controller, config.torque_limit_nm) == ("vsc", 10.0)
