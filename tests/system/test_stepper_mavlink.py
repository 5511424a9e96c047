"""The stepper over MAVLink: its modes in HEARTBEAT, its traverse command (MAV_CMD_USER_1) from `vsbot gcs`."""

from __future__ import annotations

import json

import pytest

from protocol.modes import HOLD, mode_by_name
from protocol.stepper_commands import MAV_CMD_STEP_TRAVERSE
from tests.system.stack import VehicleStack, recv
from tests.system.stack import command as command_ack

MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED = 0, 2


def command(link, cmd: int, *params: float):
    """COMMAND_LONG, its ACK and the STATUSTEXTs around it (a refusal's reason follows the ACK, in 50-character
    chunks: join them)."""
    ack, texts = command_ack(link, cmd, *params)
    while (text := recv(link, ["STATUSTEXT"], timeout_s=0.5)) is not None:
        texts.append(text.text)
    return ack, texts


@pytest.fixture
def stepper(tmp_path):
    stack = VehicleStack(tmp_path / "stepper", vehicle="stepper", firmware_args=("--telemetry-rate", "0")).start()
    try:
        yield stack
    finally:
        stack.stop()


def test_refusals_name_the_reason_and_leave_the_robot_in_hold(stepper: VehicleStack) -> None:
    link = stepper.mavlink()
    heartbeat = recv(link, ["HEARTBEAT"], predicate=lambda m: m.get_srcSystem() == 1)
    assert heartbeat.custom_mode == HOLD.custom_mode and not heartbeat.base_mode & 128  # disarmed
    ack, texts = command(link, MAV_CMD_STEP_TRAVERSE, 0.75, -1)
    assert ack.result == MAV_RESULT_DENIED and "arm the robot first" in "".join(texts)
    ack, texts = command(link, MAV_CMD_STEP_TRAVERSE, 0.75, float("nan"))
    assert ack.result == MAV_RESULT_DENIED and "param2 (step height)" in "".join(texts)
    assert stepper.gcs("arm").returncode == 0
    ack, texts = command(link, MAV_CMD_STEP_TRAVERSE, 0.75, 0.4)
    assert ack.result == MAV_RESULT_DENIED and "up to 0.247 m" in "".join(texts)
    ack, texts = command(link, MAV_CMD_STEP_TRAVERSE, 0.05, -1)
    assert ack.result == MAV_RESULT_DENIED and "step face distance 0.05 m" in "".join(texts)
    result = stepper.gcs("traverse", "0.75", "--height", "0")
    assert result.returncode == 2 and "param2 (step height)" in result.stderr  # refused before sending
    heartbeat = recv(link, ["HEARTBEAT"], predicate=lambda m: m.get_srcSystem() == 1)
    assert heartbeat.custom_mode == HOLD.custom_mode


@pytest.mark.slow
def test_gcs_traverse_passes_the_step_reporting_the_running_modes(stepper: VehicleStack) -> None:
    link = stepper.mavlink()
    assert stepper.gcs("arm").returncode == 0
    result = stepper.gcs("traverse", "0.75", "--wait", "--wait-timeout", "200", timeout_s=260)
    assert result.returncode == 0, result.stderr + stepper.log("firmware")
    seen = set()
    while (msg := link.recv_match(type=["HEARTBEAT"], blocking=False)) is not None:
        if msg.get_srcSystem() == 1:
            seen.add(msg.custom_mode)
    running = {mode_by_name(n).custom_mode for n in ("FourWheel", "SwingUp", "TwoWheel", "Landing")}
    assert running <= seen, [hex(m) for m in seen]
    stepper.stop()
    firmware = json.loads((stepper.folder / "fw" / "firmware.json").read_text())
    assert firmware["phase"] == "ON_TOP" and abs(firmware["detected_height_m"] - 0.12) < 0.005
    inputs = json.loads((stepper.folder / "fw" / "inputs.json").read_text())
    assert [entry["request"] for entry in inputs][:2] == ["arm", "traverse"]
