"""The stepper as two OS processes over the default bus (vsbot-zenoh), as a user starts them."""

from __future__ import annotations

import json

import pytest

from tests import stepper_requirements as req
from tests.conftest import run_vsbot
from vsbot.bench.bus_bench import free_port


@pytest.mark.slow
def test_up_passes_the_step_as_two_processes_and_stops_both(tmp_path) -> None:
    bus = f"zenoh:tcp/127.0.0.1:{free_port()}"
    result = run_vsbot("up", "--vehicle", "stepper", "--bus", bus, "--runs", str(tmp_path), timeout=280)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    (run_dir,) = tmp_path.iterdir()
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["result"] == "on top" and metrics["phase"] == "ON_TOP"
    assert abs(metrics["detected_height_m"] - 0.12) < req.MAX_HEIGHT_ERROR_M  # the requirement
    assert (metrics["firmware_exit"], metrics["plant_exit"]) == (0, 0)
    firmware = json.loads((run_dir / "firmware.json").read_text())
    assert firmware["e2e_errors"] == firmware["counter_jumps"] == firmware["missing_sensor_ticks"] == 0
    assert (run_dir / "can.blf").stat().st_size > 0
    assert json.loads((run_dir / "run.json").read_text())["result"] == "on top"
    # what a user keeps as a replay test: the run folder replays bit for bit (~15,000 ticks, ~5 s)
    replayed = run_vsbot("replay", str(run_dir), "--json")
    assert replayed.returncode == 0, replayed.stdout[-2000:] + replayed.stderr[-2000:]
    assert json.loads(replayed.stdout)["ok"] is True


@pytest.mark.slow
def test_up_ends_a_run_the_robot_spends_in_safe_with_the_reason(tmp_path) -> None:
    # The step's face 0.15 m nearer than the traverse was told: the robot meets it while approaching on four
    # wheels, its pitch leaves the floor's and the supervisor goes to SAFE (measured at tick 4634). Before,
    # vsbot up waited its 600 s for a firmware that kept running in SAFE.
    bus = f"zenoh:tcp/127.0.0.1:{free_port()}"
    result = run_vsbot(
        "up", "--vehicle", "stepper", "--no-mavlink", "--step-x", "0.6", "--bus", bus, "--runs", str(tmp_path),
        timeout=120,
    )  # fmt: skip
    assert result.returncode == 2, result.stdout[-2000:] + result.stderr[-2000:]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "did not end on top of the step (SAFE: pitch off the ground's" in lines[0]
    (run_dir,) = tmp_path.iterdir()
    firmware = json.loads((run_dir / "firmware.json").read_text())
    assert firmware["stopped_by"] == "safe" and firmware["mode"] == "SAFE"
    assert json.loads((run_dir / "metrics.json").read_text())["result"] == "failed"
    assert json.loads((run_dir / "run.json").read_text())["result"] == "failed"


@pytest.mark.parametrize(
    ("traverse", "reason"),
    [("0.75,0", "step height 0 m"), ("0.75,nan", "step height nan m"),
     ("0.75,0.4", "passes steps from 0.100 up to 0.140 m"),
     ("0.1", "step face distance 0.1 m"), ("far", "give FACE_M or FACE_M,HEIGHT_M")],
)  # fmt: skip
def test_a_traverse_the_robot_cannot_do_is_refused_before_anything_starts(traverse: str, reason: str, tmp_path) -> None:
    result = run_vsbot("up", "--vehicle", "stepper", "--traverse", traverse, "--runs", str(tmp_path))
    assert result.returncode == 2
    assert reason in result.stderr and "Traceback" not in result.stderr
    assert not tmp_path.exists() or not any(tmp_path.iterdir())
