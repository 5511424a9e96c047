"""The stepper's MAVLink vehicle takes its parameters (protocol/params.py): the failsafe timing, into its node."""

from __future__ import annotations

from firmware.stepper_node import StepperFirmwareNode
from firmware.stepper_vehicle import StepperVehicle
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
