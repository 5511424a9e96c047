"""The side view's points (firmware.stepper.core.geometry, the ``side`` stream) against the plant's ground truth
over the front half of a traverse: what the firmware believes is where the axles are.

The firmware knows no absolute position: its x is the rear axle's odometry from the start, so the truth is
compared relative to the rear axle's start. Through the front's touch-down on the step both axles agree to
a few millimetres; while the rear pair climbs the face its odometry counts the roll up the face as
forward travel (seed 0: +8.7 cm by ON_TOP), which this test does not cover.
"""

from __future__ import annotations

import math

import pytest

from firmware.stepper.core import controller as ctl
from firmware.stepper.core.traverse import TraversePhase
from firmware.stepper.node import StepperFirmwareNode
from firmware.stepper.telemetry import stepper_bodies
from plant_sim.stepper.model import DEFAULT_TERRAIN
from plant_sim.stepper.plant import StepperPlant, StepperPlantConfig
from vsbot.lockstep import run_lockstep

FACE_AHEAD_M = DEFAULT_TERRAIN.step_x_m - 0.15 - 0.10
REQUEST_TICK = 1500


@pytest.mark.slow
def test_the_believed_axles_follow_the_true_ones_until_the_rear_climbs():
    plant, node = StepperPlant(StepperPlantConfig(seed=0)), StepperFirmwareNode()

    def between(tick: int) -> None:
        if tick == REQUEST_TICK:
            assert node.request_traverse(ctl.TraverseRequest(FACE_AHEAD_M)) is None

    def rear_starts_to_climb() -> bool:  # the hand-over's length changes as the traverse is tuned: not counted
        return bool(node.telemetry) and node.telemetry[-1].phase is TraversePhase.CLIMB

    run_lockstep(plant, node, 20000, between_ticks=between, until=rear_starts_to_climb, record_frames=False)
    assert node.telemetry[-1].phase is TraversePhase.CLIMB and math.isfinite(node.telemetry[-1].height_m)
    # Regression pin, 2026-12-24 (`pytest tests/integration/test_stepper_telemetry_side.py`): 492 ticks.
    assert sum(t.phase is TraversePhase.TOUCHED_DOWN for t in node.telemetry) > 300
    truth = {t.tick: t for t in plant.truth}
    x0 = plant.truth[0].rear_axle_x_m
    worst = 0.0
    for record in node.telemetry[::50]:
        side = dict(stepper_bodies(record))["side"]
        t = truth[record.tick]
        believed = side[0:4]
        true = (t.rear_axle_x_m - x0, t.rear_axle_z_m, t.front_axle_x_m - x0, t.front_axle_z_m)
        worst = max(worst, *(abs(b - a) for b, a in zip(believed, true, strict=True)))
    assert worst < 0.005, worst  # regression pin, 2026-12-24 (the same command): 2.2 mm, seed 0
    face, height = dict(stepper_bodies(node.telemetry[-1]))["side"][12:]
    assert face == pytest.approx(DEFAULT_TERRAIN.step_x_m - x0, abs=1e-6)
    assert height == pytest.approx(DEFAULT_TERRAIN.step_height_m, abs=0.005)
