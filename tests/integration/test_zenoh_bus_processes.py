"""The vsbot-zenoh bus between processes: volume both ways at once, and peers that restart."""

from __future__ import annotations

import struct
import threading
import time

import can
import pytest

from protocol.codec import Codec, FrameEncoder

FRAMES_EACH_WAY = 20_000
STREAM_ID = 0x301  # child_bus.py's stream role
READY_TIMEOUT_S = 15.0
RECONNECT_DEADLINE_S = 10.0


def _receive_ticks(bus: can.BusABC, count: int, out: dict, timeout_s: float) -> None:
    codec = Codec()
    tick_id = codec.frame("PLANT_TICK").frame_id
    ticks: list[int] = []
    deadline = time.monotonic() + timeout_s
    while len(ticks) < count and time.monotonic() < deadline:
        message = bus.recv(1.0)
        if message is None or message.arbitration_id != tick_id:
            continue
        ticks.append(codec.decode(tick_id, bytes(message.data)).values["Tick"])
    out["ticks"] = ticks


@pytest.mark.slow
def test_20000_frames_each_way_at_once_none_lost_none_reordered(endpoint, channel, buses, child_bus):
    bus = can.Bus(interface="vsbot-zenoh", channel=channel, endpoint=endpoint)
    buses.append(bus)
    assert bus.session_info.role == "listening"
    child = child_bus("exchange", endpoint, channel, FRAMES_EACH_WAY)
    assert child.json(READY_TIMEOUT_S) == {"ready": True, "role": "connected"}
    encoder = FrameEncoder()
    frames = [encoder.message("PLANT_TICK", {"Lockstep": 1, "Tick": tick}) for tick in range(FRAMES_EACH_WAY)]
    assert bus.wait_for_peers(10.0), "the child's bus never subscribed"

    received: dict = {}
    receiver = threading.Thread(target=_receive_ticks, args=(bus, FRAMES_EACH_WAY, received, 25.0), daemon=True)
    receiver.start()
    for frame in frames:
        bus.send(frame)
    receiver.join(30.0)
    assert not receiver.is_alive(), "the parent's receiver did not finish"

    ticks = received["ticks"]
    assert len(ticks) == FRAMES_EACH_WAY, f"parent received {len(ticks)} of {FRAMES_EACH_WAY} frames"
    first_bad = next((i for i, t in enumerate(ticks) if t != i), None)
    assert first_bad is None, f"parent: frame {first_bad} has Tick {ticks[first_bad]}"

    report = child.json(30.0)
    child.close_stdin()
    assert report["sent"] == FRAMES_EACH_WAY
    assert report["received"] == FRAMES_EACH_WAY, f"child received {report['received']} of {FRAMES_EACH_WAY}"
    assert report["exact"], f"child: first out-of-order frame at index {report['first_bad']}"
    assert child.wait(10.0) == 0


def _stream_frames_from(bus: can.BusABC, tag: int, wanted: int, deadline_s: float) -> list[int]:
    """Counters of ``wanted`` consecutive stream frames with ``tag`` (frames of other tags are skipped)."""
    counters: list[int] = []
    deadline = time.monotonic() + deadline_s
    while len(counters) < wanted:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            break
        message = bus.recv(min(remaining, 0.5))
        if message is None or message.arbitration_id != STREAM_ID:
            continue
        got_tag, counter = struct.unpack("<BI", bytes(message.data))
        if got_tag == tag:
            counters.append(counter)
    return counters


def _assert_consecutive(counters: list[int], wanted: int, who: str) -> None:
    assert len(counters) == wanted, f"only {len(counters)} of {wanted} frames from {who} in time"
    assert counters == list(range(counters[0], counters[0] + wanted)), f"frames from {who} lost or reordered"


@pytest.mark.slow
def test_non_holder_restart_is_received_again(endpoint, channel, buses, child_bus):
    holder = can.Bus(interface="vsbot-zenoh", channel=channel, endpoint=endpoint)
    buses.append(holder)
    assert holder.session_info.role == "listening"

    first = child_bus("stream", endpoint, channel, 1)
    assert first.json(READY_TIMEOUT_S) == {"ready": True, "role": "connected"}
    _assert_consecutive(_stream_frames_from(holder, 1, 20, RECONNECT_DEADLINE_S), 20, "the first child")
    first.kill()

    second = child_bus("stream", endpoint, channel, 2)
    assert second.json(READY_TIMEOUT_S) == {"ready": True, "role": "connected"}
    _assert_consecutive(_stream_frames_from(holder, 2, 20, RECONNECT_DEADLINE_S), 20, "the restarted child")


@pytest.mark.slow
def test_holder_restart_is_reconnected(endpoint, channel, buses, child_bus):
    first = child_bus("stream", endpoint, channel, 1)
    assert first.json(READY_TIMEOUT_S) == {"ready": True, "role": "listening"}
    bus = can.Bus(interface="vsbot-zenoh", channel=channel, endpoint=endpoint)
    buses.append(bus)
    assert bus.session_info.role == "connected"
    _assert_consecutive(_stream_frames_from(bus, 1, 20, RECONNECT_DEADLINE_S), 20, "the holder")

    first.kill()
    killed_at = time.monotonic()
    second = child_bus("stream", endpoint, channel, 2)
    # The endpoint is free again: the new process takes it (our bus only ever connected to it).
    assert second.json(READY_TIMEOUT_S) == {"ready": True, "role": "listening"}
    # Our session retries its connection to the endpoint and so meets the new holder.
    _assert_consecutive(_stream_frames_from(bus, 2, 20, RECONNECT_DEADLINE_S), 20, "the restarted holder")
    assert time.monotonic() - killed_at < RECONNECT_DEADLINE_S + READY_TIMEOUT_S


@pytest.mark.slow
def test_three_processes_non_holders_hear_each_other(endpoint, channel, buses, child_bus):
    # Our bus and child B both only connect to the holder H; B's frames reach us over the link that
    # gossip makes between B and us (peers do not relay).
    holder = child_bus("stream", endpoint, channel, 1)
    assert holder.json(READY_TIMEOUT_S) == {"ready": True, "role": "listening"}
    other = child_bus("stream", endpoint, channel, 2)
    assert other.json(READY_TIMEOUT_S) == {"ready": True, "role": "connected"}
    bus = can.Bus(interface="vsbot-zenoh", channel=channel, endpoint=endpoint)
    buses.append(bus)
    assert bus.session_info.role == "connected"
    _assert_consecutive(_stream_frames_from(bus, 1, 20, RECONNECT_DEADLINE_S), 20, "the holder")
    _assert_consecutive(_stream_frames_from(bus, 2, 20, RECONNECT_DEADLINE_S), 20, "the other non-holder")
