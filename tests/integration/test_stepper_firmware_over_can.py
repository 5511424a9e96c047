"""The stepper's firmware node against its plant over a python-can bus, in lockstep in one process.

Only CAN frames cross (vsbot.wmr_lockstep.run_lockstep, python-can's virtual bus): the plant's
STP_MOTOR_ENC, GYRO and PLANT_TICK in, the firmware's STP_MOTOR_CMD and HB_CTRL out. The plant's ground
truth is read for the assertions only.
"""

from __future__ import annotations

import math

import pytest

from firmware.core import stepper_controller as ctl
from firmware.core.stepper_modes import StepperMode
from firmware.core.stepper_traverse import TraversePhase
from firmware.stepper_node import StepperFirmwareNode
from plant_sim.stepper_model import DEFAULT_TERRAIN
from plant_sim.stepper_plant import StepperPlant, StepperPlantConfig
from protocol.codec import Codec, FrameEncoder
from vsbot.wmr_lockstep import run_lockstep

# The front tyre at the start: the middle of the axles at x = 0, half the wheelbase and a radius ahead.
FACE_AHEAD_M = DEFAULT_TERRAIN.step_x_m - 0.15 - 0.10
BIAS_LEARNT_TICK = 1500  # the attitude learns the gyro bias at standstill first (~1.2 s measured)


def _run(ticks: int, seed: int = 0, requests: dict[int, ctl.TraverseRequest] | None = None):
    plant, firmware = StepperPlant(StepperPlantConfig(seed=seed)), StepperFirmwareNode()
    refusals: dict[int, str | None] = {}

    def between(tick: int) -> None:
        if requests and tick in requests:
            refusals[tick] = firmware.request_traverse(requests[tick])

    result = run_lockstep(plant, firmware, ticks, between_ticks=between)
    return plant, firmware, result, refusals


def test_same_seed_same_frames_on_both_sides_and_another_seed_differs() -> None:
    request = {300: ctl.TraverseRequest(FACE_AHEAD_M)}  # refused (bias not learnt): an input all the same
    _, _, first, _ = _run(1200, seed=4, requests=request)
    _, _, again, _ = _run(1200, seed=4, requests=request)
    _, _, other, _ = _run(1200, seed=5, requests=request)
    assert first.missed_commands == 0
    assert first.plant_frames == again.plant_frames
    assert first.firmware_frames == again.firmware_frames
    assert first.plant_frames != other.plant_frames  # the gyro's noise is seeded


def test_at_rest_the_firmware_holds_the_shear_and_coasts_the_wheels() -> None:
    plant, firmware, result, _ = _run(1000)
    codec = Codec()
    commands = [codec.decode(i, d).values for i, d in result.firmware_frames if codec.frame(i).name == "STP_MOTOR_CMD"]
    assert len(commands) == 1000
    assert all(c["TorqueFront_Nm"] == 0.0 and c["TorqueRear_Nm"] == 0.0 for c in commands[1:])
    assert all(c["EnableStruct"] == 1 for c in commands[1:])
    assert firmware.mode is StepperMode.FOUR_WHEEL
    assert abs(plant.truth[-1].psi_rad) < math.radians(0.1)
    assert abs(firmware.telemetry[-1].gyro_bias_radps - plant.truth[-1].gyro_bias_radps) < 0.002


def test_a_traverse_before_the_gyro_bias_is_learnt_is_refused_with_the_reason() -> None:
    _, firmware, _, refusals = _run(400, requests={300: ctl.TraverseRequest(FACE_AHEAD_M)})
    assert refusals[300] is not None and "gyro bias not learnt" in refusals[300]
    assert firmware.state.traverse is None and firmware.mode is StepperMode.FOUR_WHEEL


@pytest.mark.slow
def test_over_can_the_robot_lifts_its_front_and_lands_it_on_the_step_measuring_the_height() -> None:
    """The front half of the traverse (firmware.core.stepper_traverse), now behind the CAN node."""
    plant, firmware, result, refusals = _run(14000, requests={BIAS_LEARNT_TICK: ctl.TraverseRequest(FACE_AHEAD_M)})
    assert refusals[BIAS_LEARNT_TICK] is None
    assert result.missed_commands == 0
    phases = [t.phase for t in firmware.telemetry if t.phase is not None]
    order = [TraversePhase.APPROACH, TraversePhase.SWING_UP, TraversePhase.DRIVE, TraversePhase.LAND]
    seen = list(dict.fromkeys(phases))
    assert seen[: len(order)] == order, seen
    modes = list(dict.fromkeys(t.mode for t in firmware.telemetry))
    assert modes[:4] == [StepperMode.FOUR_WHEEL, StepperMode.SWING_UP, StepperMode.TWO_WHEEL, StepperMode.LANDING]
    truth = plant.truth
    assert not any(t.body_contact for t in truth)
    assert max(t.front_step_n for t in truth) > 0.0  # the front pair landed on the step's top
    assert math.degrees(max(t.pitch_rad for t in truth)) < 35.0
    height = firmware.state.traverse.height_m
    assert abs(height - DEFAULT_TERRAIN.step_height_m) < 0.005, height  # measured +2.1 mm (seed 0)


def test_frames_lost_for_twenty_ticks_latch_safe_with_the_wheels_disabled() -> None:
    plant, firmware = StepperPlant(StepperPlantConfig(seed=0)), StepperFirmwareNode()
    run_lockstep(plant, firmware, 200, record_frames=False)
    encoder = FrameEncoder()
    answers = []
    for tick in range(200, 225):  # PLANT_TICK alone: the encoder and gyro frames are missing
        answers = firmware.handle(encoder.message("PLANT_TICK", {"Lockstep": 1, "Tick": tick}, counter=tick % 16))
    assert firmware.mode is StepperMode.SAFE and firmware.state.safe_reason == "sensor frames lost"
    command = Codec().decode(answers[0].arbitration_id, answers[0].data).values
    assert command["EnableWheels"] == 0
    assert firmware.request_traverse(ctl.TraverseRequest(FACE_AHEAD_M)).startswith("the robot is in SAFE")
