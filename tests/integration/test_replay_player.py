"""python-can's ``can.player`` plays a golden log's plant frames into a running ``vsbot firmware`` process, and
the firmware commands exactly what the golden recorded: a recorded run drives the real process too.
"""

from __future__ import annotations

import json
import signal
import sys
import time

import pytest

from protocol.codec import Codec
from tests.conftest import REPO_ROOT, run_vsbot
from tests.firmware_frames import comparable, from_first_command
from vsbot import replay, run_folder

GOLDEN = REPO_ROOT / "tests" / "logs" / "vsc_no_disturbance"
TICKS = 2500  # the golden's
LEAD_IN_S = 1.5  # before the first plant frame: the player's zenoh routes are up before it matters
READY_TIMEOUT_S = 30.0
CODEC = Codec()
FIRMWARE_IDS = {f.frame_id for f in CODEC.frames if "CTRL" in f.senders}
CMD = CODEC.frame("WMR_WHEEL_CMD").frame_id


@pytest.mark.slow
def test_can_player_drives_the_firmware_process_as_recorded(tmp_path, endpoint, channel, spawn):
    golden = replay.read_can_log(GOLDEN / "can.blf")
    # can.player plays everything in a file: a temporary log with the plant's frames only, after a lead-in
    # frame the firmware refuses (an identifier not in the DBC: it neither starts the firmware nor matters if
    # lost), since the player starts sending before its zenoh routes to the firmware are declared.
    plant_log = tmp_path / "plant_frames.asc"
    lead_in = run_folder.LoggedFrame(0.0, 0x7FF, b"\x00", True)
    plant = [
        run_folder.LoggedFrame(LEAD_IN_S + m.timestamp, m.arbitration_id, bytes(m.data), True)
        for m in golden
        if m.arbitration_id not in FIRMWARE_IDS
    ]
    run_folder.write_can_log(plant_log, [lead_in, *plant], channel=channel)

    out = tmp_path / "firmware"
    firmware = spawn(
        [
            sys.executable, "-m", "vsbot", "firmware", "--vehicle", "wmr", "--scenario", "paper", "--no-mavlink",
            "--bus", f"zenoh:{endpoint}", "--channel", channel, "--ticks", str(TICKS), "--out", str(out),
        ],
        "firmware",
    )  # fmt: skip
    firmware.wait_for_text("firmware wmr (", READY_TIMEOUT_S)
    player = spawn(
        [sys.executable, "-m", "can.player", "-i", "vsbot-zenoh", "-c", channel, str(plant_log)],
        "can.player",
        env={"VSBOT_ZENOH_ENDPOINT": endpoint},
    )
    assert player.wait(READY_TIMEOUT_S + LEAD_IN_S + 30) == 0, f"player failed: {player.stderr_tail()}"
    assert firmware.wait(30) == 0, f"firmware failed: {firmware.stderr_tail()}"

    recorded = replay.read_can_log(out / "can.blf")
    sent = from_first_command([(m.arbitration_id, bytes(m.data)) for m in recorded if not m.is_rx])
    golden_sent = [(m.arbitration_id, bytes(m.data)) for m in golden if m.arbitration_id in FIRMWARE_IDS]
    expected = from_first_command(golden_sent)
    commands = [frame for frame in sent if frame[0] == CMD]
    assert len(commands) == TICKS
    assert commands == [frame for frame in expected if frame[0] == CMD]  # byte for byte, E2E included
    assert comparable(sent) == comparable(expected)

    # and the process's own records replay, announce heartbeats (wall clock) and all
    result = run_vsbot("replay", str(out))
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.startswith(f"OK: {len(expected)} firmware frames")


@pytest.mark.slow
def test_a_foreign_logger_beside_plant_and_firmware_processes_replays_ok(tmp_path, endpoint, channel, spawn):
    """``python -m can.logger`` records a lockstep run of the two processes from its start: the bare log (no
    firmware_config.json, every frame 'received', wall-clock stamps) replays with the default firmware."""
    log = tmp_path / "foreign.blf"
    logger = spawn(
        [sys.executable, "-m", "can.logger", "-i", "vsbot-zenoh", "-c", channel,
         "--bus-kwargs", f"endpoint={endpoint}", "-f", str(log)],
        "can.logger",
    )  # fmt: skip
    logger.wait_for_text("Connected to", READY_TIMEOUT_S)
    common = ["--vehicle", "wmr", "--scenario", "paper", "--bus", f"zenoh:{endpoint}", "--channel", channel]
    common += ["--ticks", str(TICKS)]
    firmware = spawn([sys.executable, "-m", "vsbot", "firmware", *common, "--no-mavlink"], "firmware")
    plant = spawn([sys.executable, "-m", "vsbot", "plant", "--lockstep", *common], "plant")
    assert plant.wait(120) == 0, f"plant failed: {plant.stderr_tail()}"
    assert firmware.wait(30) == 0, f"firmware failed: {firmware.stderr_tail()}"
    time.sleep(0.5)  # the logger drains its bus within milliseconds
    logger.process.send_signal(signal.SIGINT)
    assert logger.wait(15.0) == 0, f"logger failed: {logger.stderr_tail()}"

    result = run_vsbot("replay", str(log), "--json")
    report = json.loads(result.stdout)
    assert result.returncode == 0 and report["ok"], result.stdout + result.stderr
    assert report["foreign"] and report["first_tick"] == 0 and report["ticks"] == TICKS
    assert report["frames_compared"] >= TICKS
    assert any("no DBC hash" in note for note in report["notes"])


STEPPER_TICKS = 1500  # the gyro bias is learnt at about tick 1200 here: the launch's traverse is taken by then


@pytest.mark.slow
def test_a_stepper_lockstep_run_of_two_processes_replays_bit_exact(tmp_path, endpoint, channel, spawn):
    """``vsbot plant`` and ``vsbot firmware --vehicle stepper --traverse`` as two processes in lockstep: the
    firmware's run folder (firmware_config.json, inputs.json with the traverse at its tick, can.blf) replays
    frame for frame, the announce heartbeats (wall clock) and the traverse request included."""
    out = tmp_path / "run"
    common = ["--vehicle", "stepper", "--bus", f"zenoh:{endpoint}", "--channel", channel]
    common += ["--ticks", str(STEPPER_TICKS)]
    firmware = spawn(
        [sys.executable, "-m", "vsbot", "firmware", *common, "--no-mavlink", "--traverse", "0.75",
         "--telemetry-rate", "0", "--out", str(out)],
        "firmware",
    )  # fmt: skip
    plant = spawn([sys.executable, "-m", "vsbot", "plant", "--lockstep", *common], "plant")
    assert firmware.wait(120) == 0, f"firmware failed: {firmware.stderr_tail()}"
    plant.wait(30)
    inputs = json.loads((out / "inputs.json").read_text())
    assert [row["request"] for row in inputs] == ["traverse"], inputs
    result = run_vsbot("replay", str(out), "--json")
    report = json.loads(result.stdout)
    assert result.returncode == 0 and report["ok"], result.stdout + result.stderr
    assert report["ticks"] == STEPPER_TICKS and report["inputs_applied"] == 1
    assert report["frames_compared"] >= STEPPER_TICKS
