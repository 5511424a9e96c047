"""A stepper run's records to a Rerun ``.rrd`` (groundstation.rerun_view.write_stepper_rrd), read back with
rerun's own reader: every stepper entity path has rows, the blueprint is in it."""

from __future__ import annotations

from collections import Counter

from rerun.chunk import RrdReader

from firmware.core import stepper_controller as ctl
from firmware.stepper_node import StepperFirmwareNode
from firmware.telemetry import stepper_rows
from groundstation import rerun_view
from plant_sim.stepper_model import DEFAULT_TERRAIN
from plant_sim.stepper_plant import StepperPlant, StepperPlantConfig
from protocol import telemetry as tm
from vsbot.wmr_lockstep import run_lockstep

FACE_AHEAD_M = DEFAULT_TERRAIN.step_x_m - 0.15 - 0.10
REQUEST_TICK = 1500  # the gyro bias is learnt by then
TICKS = 2000


def rows_per_entity(path) -> Counter:
    rows: Counter = Counter()
    for chunk in RrdReader(path).stream().collect().stream():
        if not chunk.is_static:  # the series' static styles are not rows of the stream
            rows[chunk.entity_path.lstrip("/")] += chunk.num_rows
    return rows


def test_a_stepper_runs_records_make_an_rrd_with_the_live_entity_paths(tmp_path):
    plant, node = StepperPlant(StepperPlantConfig(seed=0)), StepperFirmwareNode()

    def between(tick: int) -> None:
        if tick == REQUEST_TICK:
            assert node.request_traverse(ctl.TraverseRequest(FACE_AHEAD_M)) is None

    run_lockstep(plant, node, TICKS, between_ticks=between, record_frames=False)
    rows = stepper_rows(node.telemetry)
    path = tmp_path / "stepper.rrd"
    rerun_view.write_stepper_rrd(path, rows, tm.STEPPER_COLUMNS, 0.001, "stepper-unit")
    counts = rows_per_entity(path)
    assert len(node.telemetry) >= TICKS - 5
    for entity in tm.STEPPER_SERIES_ENTITIES.values():
        assert counts[entity] == len(node.telemetry), (entity, counts)
    snapshots = len(node.telemetry) // round(rerun_view.SIDE_SNAPSHOT_S / 0.001)
    for entity in (tm.ENTITY_SIDE_ROBOT, tm.ENTITY_SIDE_WHEELS):
        assert counts[entity] >= snapshots, (entity, counts)
    # The floor alone, then the step's face once the traverse knows it (its height comes at the touch-down).
    assert counts[tm.ENTITY_SIDE_TERRAIN] == 2, counts
    # FOUR_WHEEL without a traverse, then with it in APPROACH: two states in the panel and the log.
    assert counts[tm.ENTITY_STATE_SUMMARY] >= 2 and counts[tm.ENTITY_STATE_LOG] >= 2, counts
    assert len(RrdReader(path).blueprints()) == 1
