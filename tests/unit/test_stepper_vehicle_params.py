"""The stepper's MAVLink vehicle takes its parameters (protocol/params.py): the failsafe timing, into its node."""

from __future__ import annotations

from firmware.stepper.node import StepperFirmwareNode
from firmware.stepper.vehicle import StepperVehicle
from protocol import params


def test_a_parameter_set_reaches_the_nodes_failsafe_timing_and_is_recorded_for_replay() -> None:
    node = StepperFirmwareNode()
    vehicle = StepperVehicle(node)
    values = params.defaults("stepper") | {"FS_SENSOR_TO": 0.1, "FS_LOCK_TO": 2.0, "FS_SENSOR_TICKS": 7.0}
    vehicle.params_changed(values)
    assert (node.timing.sensor_timeout_s, node.timing.lockstep_sensor_timeout_s) == (0.1, 2.0)
    assert node.timing.sensor_fault_ticks == 7
    node.lockstep = True
    assert node.sensor_timeout_s == 2.0  # what the shell waits for in lockstep
    assert node.inputs == [(-1, "params_changed", (tuple(sorted(values.items())),))]  # as the wmr's: one argument


def test_the_defaults_are_the_nodes_own() -> None:
    """A vehicle that never had a parameter set behaves as the batch node: the table's defaults are its timing."""
    node = StepperFirmwareNode()
    before = node.timing
    StepperVehicle(node).params_changed(params.defaults("stepper"))
    assert node.timing == before


def test_home_and_mission_items_are_limited_as_the_wmr_s() -> None:
    import pytest
    from pymavlink.dialects.v20 import common as mavlink

    from firmware.common.core.mission import MissionItem, MissionItemError
    from protocol.stepper_commands import MAV_CMD_STEP_TRAVERSE

    vehicle = StepperVehicle(StepperFirmwareNode())
    vehicle.params_changed(params.defaults("stepper") | {"NAV_MAX_DIST": 100.0})
    refused = vehicle.set_home(-1e6, 0.0)
    assert refused is not None and "NAV_MAX_DIST 100 m" in refused
    assert vehicle.set_home(3.0, 0.0) is None and vehicle.status().home_x_m == 3.0
    vehicle.check_mission_item(MissionItem(0, 2, MAV_CMD_STEP_TRAVERSE, param1=0.75, param2=-1.0))
    with pytest.raises(MissionItemError) as info:
        vehicle.check_mission_item(MissionItem(0, 2, MAV_CMD_STEP_TRAVERSE, param1=1e9, param2=-1.0))
    assert info.value.result == mavlink.MAV_MISSION_INVALID_PARAM1
    with pytest.raises(MissionItemError) as info:
        vehicle.check_mission_item(MissionItem(1, 7, 16, x=200 * 10_000, y=0))
    assert info.value.result == mavlink.MAV_MISSION_INVALID_PARAM5_X
