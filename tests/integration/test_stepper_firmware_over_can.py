"""The stepper's firmware node against its plant over a python-can bus, in lockstep in one process.

Only CAN frames cross (vsbot.lockstep.run_lockstep, its in-process bus): the plant's
STP_MOTOR_ENC, GYRO and PLANT_TICK in, the firmware's STP_WHEEL_CMD, STP_STRUCT_CMD and HB_CTRL out. The plant's ground
truth is read for the assertions only.
"""

from __future__ import annotations

import math

import pytest

from firmware.stepper.core import controller as ctl
from firmware.stepper.core.modes import StepperMode
from firmware.stepper.core.traverse import TraversePhase
from firmware.stepper.node import StepperFirmwareNode
from firmware.stepper.vehicle import StepperVehicle
from plant_sim.stepper.model import DEFAULT_TERRAIN
from plant_sim.stepper.plant import StepperPlant, StepperPlantConfig
from protocol.codec import Codec, FrameEncoder
from tests import stepper_requirements as req
from vsbot.lockstep import run_lockstep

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
    wheels = [codec.decode(i, d).values for i, d in result.firmware_frames if codec.frame(i).name == "STP_WHEEL_CMD"]
    struct = [codec.decode(i, d).values for i, d in result.firmware_frames if codec.frame(i).name == "STP_STRUCT_CMD"]
    assert len(wheels) == len(struct) == 1000
    assert all(c["TorqueFront_Nm"] == 0.0 and c["TorqueRear_Nm"] == 0.0 for c in wheels[1:])
    assert all(c["EnableStruct"] == 1 for c in struct[1:])
    assert firmware.mode is StepperMode.FOUR_WHEEL
    assert abs(plant.truth[-1].psi_rad) < math.radians(0.1)
    assert abs(firmware.telemetry[-1].gyro_bias_radps - plant.truth[-1].gyro_bias_radps) < 0.002


def test_a_traverse_before_the_gyro_bias_is_learnt_is_refused_with_the_reason() -> None:
    _, firmware, _, refusals = _run(400, requests={300: ctl.TraverseRequest(FACE_AHEAD_M)})
    assert refusals[300] is not None and "gyro bias not learnt" in refusals[300]
    assert firmware.state.traverse is None and firmware.mode is StepperMode.FOUR_WHEEL


def test_the_vehicle_reports_calibrating_until_the_bias_is_learnt_then_one_heartbeat_and_text() -> None:
    plant, firmware = StepperPlant(StepperPlantConfig(seed=0)), StepperFirmwareNode()
    vehicle = StepperVehicle(firmware)
    seen: list[tuple[int, bool, list[str]]] = []  # (tick, calibrating, the events' kinds)

    def between(tick: int) -> None:
        events = vehicle.drain_events()
        seen.append((tick, vehicle.status().calibrating, [e.kind for e in events]))
        if any(e.kind == "text" for e in events):
            assert [e.text for e in events if e.kind == "text"] == ["stepper: gyro bias learnt, ready to traverse"]

    run_lockstep(plant, firmware, BIAS_LEARNT_TICK, between_ticks=between)
    flips = [tick for (tick, now, _), (_, before, _) in zip(seen[1:], seen[:-1], strict=True) if now != before]
    assert len(flips) == 1 and seen[0][1], "calibrating from boot, then ready once"
    ready_at = flips[0]
    assert ctl.gyro_bias_ready(firmware.state)
    assert [kinds for tick, _, kinds in seen if kinds] == [["text", "mode"]]
    assert next(tick for tick, _, kinds in seen if kinds) == ready_at


@pytest.mark.slow
def test_over_can_the_robot_lifts_its_front_and_lands_it_on_the_step_measuring_the_height() -> None:
    """The front half of the traverse (firmware.stepper.core.traverse), now behind the CAN node."""
    plant, firmware, result, refusals = _run(14000, requests={BIAS_LEARNT_TICK: ctl.TraverseRequest(FACE_AHEAD_M)})
    assert refusals[BIAS_LEARNT_TICK] is None
    assert result.missed_commands == 0
    phases = [t.phase for t in firmware.telemetry if t.phase is not None]
    # DRIVE may be skipped: a rise that drives there lands at once.
    order = [TraversePhase.APPROACH, TraversePhase.SWING_UP, TraversePhase.LAND, TraversePhase.TOUCHED_DOWN]
    seen = [p for p in dict.fromkeys(phases) if p is not TraversePhase.DRIVE]
    assert seen[: len(order)] == order, seen
    # The supervisor's modes, as it ran them: every transition of the mode table's path, never SAFE.
    modes = [
        m for i, m in enumerate(t.mode for t in firmware.telemetry) if i == 0 or m is not firmware.telemetry[i - 1].mode
    ]
    four, swing, two, landing = StepperMode.FOUR_WHEEL, StepperMode.SWING_UP, StepperMode.TWO_WHEEL, StepperMode.LANDING
    assert modes == [four, swing, two, landing, four], modes
    transitions = [e.split(" at tick")[0] for e in firmware.events if e.startswith("mode ")]
    assert transitions == [
        "mode FOUR_WHEEL -> SWING_UP: lift on the rear wheels",
        "mode SWING_UP -> TWO_WHEEL: caught at the balance pitch",
        "mode TWO_WHEEL -> LANDING: landing",
        "mode LANDING -> FOUR_WHEEL: touch-down",
    ]
    # The lift is asked for at the swing-up's hand-over, the landing as the traverse enters LAND.
    by_tick = {t.tick: t for t in firmware.telemetry}
    lift = next(e for e in firmware.events if e.startswith("mode FOUR_WHEEL -> SWING_UP"))
    assert by_tick[int(lift.rsplit(" ", 1)[1])].phase is TraversePhase.SWING_UP
    truth = plant.truth
    assert not any(t.body_contact for t in truth)
    assert max(t.front_step_n for t in truth) > 0.0  # the front pair landed on the step's top
    assert math.degrees(max(t.pitch_rad for t in truth)) < 35.0
    height, reached = firmware.state.traverse.height_m, firmware.state.traverse.phase.name
    assert abs(height - DEFAULT_TERRAIN.step_height_m) < req.MAX_HEIGHT_ERROR_M, height  # the requirement
    # The plant stopped first (as at the end of a run): SAFE ends the traverse, its records keep how far it got.
    firmware.sensors_lost()
    assert firmware.state.safe and firmware.state.traverse is None
    assert firmware.traverse_summary() == {"phase": reached, "detected_height_m": height}


def test_the_records_keep_the_phase_a_traverse_reached_once_safe_has_ended_it() -> None:
    _, firmware, _, refusals = _run(
        BIAS_LEARNT_TICK + 300, requests={BIAS_LEARNT_TICK: ctl.TraverseRequest(FACE_AHEAD_M)}
    )
    assert refusals[BIAS_LEARNT_TICK] is None
    assert firmware.traverse_summary() == {"phase": "APPROACH", "detected_height_m": None}
    firmware.sensors_lost()  # the plant's frames stopped (it was stopped first, or died)
    assert firmware.state.traverse is None and firmware.state.safe_reason == "sensor frames lost"
    assert firmware.traverse_summary() == {"phase": "APPROACH", "detected_height_m": None}
    assert StepperFirmwareNode().traverse_summary() == {"phase": None, "detected_height_m": None}


def test_frames_lost_for_twenty_ticks_latch_safe_with_the_wheels_disabled() -> None:
    plant, firmware = StepperPlant(StepperPlantConfig(seed=0)), StepperFirmwareNode()
    run_lockstep(plant, firmware, 200, record_frames=False)
    encoder = FrameEncoder()
    answers = []
    for tick in range(200, 225):  # PLANT_TICK alone: the encoder and gyro frames are missing
        answers = firmware.handle(encoder.message("PLANT_TICK", {"Lockstep": 1, "Tick": tick}, counter=tick % 16))
    assert firmware.mode is StepperMode.SAFE
    assert firmware.state.safe_reason == "STP_MOTOR_ENC E2E invalid: no valid frame in the last 20 ticks"
    command = Codec().decode(answers[0].arbitration_id, answers[0].data).values
    assert command["EnableWheels"] == 0
    assert firmware.request_traverse(ctl.TraverseRequest(FACE_AHEAD_M)).startswith("the robot is in SAFE")


def _run_with_abort(abort_when, reset_after_ticks: int, ticks: int = 20000):
    """A traverse from BIAS_LEARNT_TICK, the operator's abort (the node's request_abort, as MAVLink's
    DO_SET_MODE Safe makes it) once ``abort_when(firmware)``, a reset asked for ``reset_after_ticks`` later."""
    plant, firmware = StepperPlant(StepperPlantConfig(seed=0)), StepperFirmwareNode()
    aborted: list[int] = []
    reset: list[str | None] = []

    def between(tick: int) -> None:
        if tick == BIAS_LEARNT_TICK:
            assert firmware.request_traverse(ctl.TraverseRequest(FACE_AHEAD_M)) is None
        if tick > BIAS_LEARNT_TICK and not aborted and abort_when(firmware):
            firmware.request_abort()
            aborted.append(tick)
        if aborted and tick == aborted[0] + reset_after_ticks:
            reset.append(firmware.request_reset())

    def until() -> bool:
        return bool(reset) and firmware.last_tick >= aborted[0] + reset_after_ticks + 10

    run_lockstep(plant, firmware, ticks, between_ticks=between, until=until, record_frames=False)
    assert aborted and reset, "the abort or the reset never came"
    return plant, firmware, aborted[0], reset[0]


@pytest.mark.slow
def test_the_operator_aborts_on_the_way_to_the_step_and_a_reset_brings_the_robot_back() -> None:
    """ABORT while driving to the step on four wheels: SAFE holds both axles and the shear where they were
    (the robot brakes to a stop); once four wheels are down and still, RESET is accepted and the robot holds
    on four wheels again, ready for a new traverse."""
    plant, firmware, aborted, reset = _run_with_abort(
        lambda fw: fw.state.traverse is not None and fw.state.traverse.tick > 500, reset_after_ticks=3000
    )
    assert any(e.startswith("mode FOUR_WHEEL -> SAFE: abort requested") for e in firmware.events)
    assert any(e.startswith("traverse ended in APPROACH: SAFE (abort requested)") for e in firmware.events)
    truth = plant.truth[aborted : aborted + 3000]
    # The stop is hard (one pair unloaded for ~30 ms at 0.18 m/s, the pitch within 0.1 deg), then four down.
    assert all(t.front_floor_n > 0.0 and t.rear_floor_n > 0.0 for t in truth[100:])
    assert max(abs(t.pitch_rad) for t in truth) < math.radians(0.5)
    assert not any(t.body_contact for t in truth)
    assert abs(truth[-1].rear_axle_x_m - truth[-200].rear_axle_x_m) < 1e-3  # stopped
    assert reset is None
    assert firmware.mode is StepperMode.FOUR_WHEEL and not firmware.state.safe
    assert any(e.startswith("mode SAFE -> FOUR_WHEEL: reset") for e in firmware.events)
    assert firmware.state.traverse is None  # a new traverse may be commanded


@pytest.mark.slow
@pytest.mark.parametrize("when", [StepperMode.TWO_WHEEL, StepperMode.LANDING])
def test_the_operator_aborts_on_two_wheels_and_the_robot_comes_down_onto_four(when: StepperMode) -> None:
    """ABORT just caught on two wheels, or landing: no coasting (an inverted pendulum falls), SAFE's descent
    (the traverse's LAND and hand-over) sets the front pair down and SAFE holds the robot astride the edge.
    There, with the traverse ended, the supervisor does not know the ground's pitch: the reset is refused."""
    plant, firmware, aborted, reset = _run_with_abort(lambda fw: fw.mode is when, reset_after_ticks=6000)
    assert any(e.startswith(f"mode {when.name} -> SAFE: abort requested") for e in firmware.events)
    assert any(e.startswith("SAFE descent down: held on four wheels") for e in firmware.events), firmware.events
    truth = plant.truth[aborted : aborted + 6000]
    assert not any(t.body_contact for t in truth)
    static = plant.config.body.static_wheel_load_n
    # A regression pin, not a requirement (the trials' <= 2 x is for the traverse): what an abort does today
    # (`pytest tests/integration/test_stepper_firmware_over_can.py`: 2.5 x landing; 4.2 x just after the catch
    # since the rise drives towards the step, up to 0.4 m/s at the abort). A softer abort landing is open work.
    assert max(t.front_step_n for t in truth) < 5.0 * static
    assert truth[-1].front_step_n > 0.0 and truth[-1].rear_floor_n > 0.0
    assert abs(truth[-1].rear_axle_x_m - truth[-200].rear_axle_x_m) < 1e-3  # held
    assert reset == "reset refused: four wheels not down and at rest"
    assert firmware.state.safe
