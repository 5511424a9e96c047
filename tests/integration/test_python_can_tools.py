"""python-can's own command-line tools on the vsbot-zenoh interface: can.logger and can.player.

(``python -m can.viewer`` is a curses program and is not run headless here.)
"""

from __future__ import annotations

import signal
import sys
import time

import can
import pytest

from protocol.codec import FrameEncoder

READY_TIMEOUT_S = 20.0  # a cold Python start that imports python-can and zenoh


def _frames() -> list[can.Message]:
    encoder = FrameEncoder()
    frames = [encoder.message("PLANT_TICK", {"Lockstep": 1, "Tick": tick}) for tick in range(20)]
    frames.append(can.Message(arbitration_id=0x1ABCDEF0, data=b"\xde\xad\xbe\xef", is_extended_id=True))
    frames.append(can.Message(arbitration_id=0x000, data=b"", is_extended_id=False))
    frames.append(can.Message(arbitration_id=0x7FF, data=bytes(range(8)), is_extended_id=False))
    return frames


def _key(message: can.Message) -> tuple[int, bool, bytes]:
    return message.arbitration_id, message.is_extended_id, bytes(message.data)


READERS = {".asc": can.ASCReader, ".blf": can.BLFReader}


@pytest.mark.parametrize("suffix", list(READERS))
def test_can_logger_records_the_bus(tmp_path, endpoint, channel, buses, spawn, suffix):
    bus = can.Bus(interface="vsbot-zenoh", channel=channel, endpoint=endpoint)
    buses.append(bus)
    out = tmp_path / f"run{suffix}"
    logger = spawn(
        [
            sys.executable,
            "-m",
            "can.logger",
            "-i",
            "vsbot-zenoh",
            "-c",
            channel,
            "--bus-kwargs",
            f"endpoint={endpoint}",
            "-f",
            str(out),
        ],
        "can.logger",
    )
    connected = logger.wait_for_text("Connected to", READY_TIMEOUT_S)
    assert f"vsbot-zenoh channel {channel} via {endpoint} (connected)" in connected
    assert bus.wait_for_peers(10.0), "the logger's bus never subscribed"

    frames = _frames()
    for frame in frames:
        bus.send(frame)
    time.sleep(1.0)  # the logger drains its bus within a millisecond; leave it ample time
    logger.process.send_signal(signal.SIGINT)
    assert logger.wait(15.0) == 0, f"logger failed: {logger.stderr_tail()}"

    with READERS[suffix](str(out)) as reader:
        logged = list(reader)
    assert [_key(m) for m in logged] == [_key(m) for m in frames]
    assert all(m.is_rx for m in logged)
    stamps = [m.timestamp for m in logged]
    assert stamps == sorted(stamps)


def test_can_player_plays_a_log_into_the_bus(tmp_path, endpoint, channel, buses, spawn):
    frames = _frames()
    log_file = tmp_path / "replay.asc"
    start = 1_700_000_000.0
    with can.ASCWriter(str(log_file)) as writer:
        for index, frame in enumerate(frames):
            frame.timestamp = start + index * 0.002
            writer.on_message_received(frame)

    bus = can.Bus(interface="vsbot-zenoh", channel=channel, endpoint=endpoint)
    buses.append(bus)
    # The endpoint reaches the player through the environment, which ZenohBus honours.
    player = spawn(
        [sys.executable, "-m", "can.player", "-i", "vsbot-zenoh", "-c", channel, str(log_file)],
        "can.player",
        env={"VSBOT_ZENOH_ENDPOINT": endpoint},
    )
    received = []
    deadline = time.monotonic() + READY_TIMEOUT_S + 10.0
    while len(received) < len(frames) and time.monotonic() < deadline:
        message = bus.recv(0.5)
        if message is not None:
            received.append(message)
    assert [_key(m) for m in received] == [_key(m) for m in frames]
    assert all(m.is_rx and m.channel == channel for m in received)
    assert player.wait(15.0) == 0, f"player failed: {player.stderr_tail()}"
    assert bus.recv(0.2) is None


def test_detect_available_configs():
    configs = can.detect_available_configs(interfaces=["vsbot-zenoh"])
    assert {"interface": "vsbot-zenoh", "channel": "vsbot"} in configs
    assert all(config["interface"] == "vsbot-zenoh" for config in configs)


def test_interface_is_registered_with_python_can():
    assert "vsbot-zenoh" in can.interfaces.VALID_INTERFACES
    assert can.interfaces.BACKENDS["vsbot-zenoh"] == ("protocol.zenoh_bus", "ZenohBus")
