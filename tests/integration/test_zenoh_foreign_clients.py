"""Foreign zenoh programs on the vsbot CAN bus, using only the layout documented in protocol.zenoh_keys.

The decoding and encoding here deliberately import nothing from vsbot: the struct format is written
from the docstring's table, so a change of the wire layout that is not a documented one fails here.
"""

from __future__ import annotations

import json
import queue
import struct
import time

import can
import pytest
import zenoh

# From the table in protocol/zenoh_keys.py: version, flags, length, reserved, arbitration id, timestamp.
HEADER = struct.Struct("<BBBBId")
assert HEADER.size == 16
EXTENDED, REMOTE, ERROR, FD, BRS, ESI = 0x01, 0x02, 0x04, 0x08, 0x10, 0x20


def foreign_session(endpoint: str, mode: str) -> zenoh.Session:
    """A plain zenoh session (default transport settings) joining the vsbot mesh at ``endpoint``."""
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    if mode == "peer":
        config.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"]))
    return zenoh.open(config)


def encode(arbitration_id: int, flags: int, data: bytes, timestamp: float | None = None) -> bytes:
    return HEADER.pack(1, flags, len(data), 0, arbitration_id, time.time() if timestamp is None else timestamp) + data


def decode(payload: bytes) -> dict:
    version, flags, length, reserved, arbitration_id, timestamp = HEADER.unpack_from(payload)
    assert version == 1 and reserved == 0
    data = payload[HEADER.size :]
    assert len(data) == length
    return {"id": arbitration_id, "flags": flags, "timestamp": timestamp, "data": data}


@pytest.fixture
def holder(endpoint, channel, buses):
    """The vsbot bus that holds this test's endpoint (started before the foreign session)."""
    bus = can.Bus(interface="vsbot-zenoh", channel=channel, endpoint=endpoint)
    buses.append(bus)
    assert bus.session_info.role == "listening"
    return bus


@pytest.fixture(params=["peer", "client"])
def foreign(request, endpoint, holder):
    """A plain zenoh session in peer or client mode, joined after ``holder`` took the endpoint."""
    session = foreign_session(endpoint, request.param)
    yield session
    session.close()


def test_foreign_subscriber_decodes_frames_a_bus_sent(holder, foreign, channel):
    samples: queue.Queue = queue.Queue()
    subscriber = foreign.declare_subscriber(
        f"vsbot/can/{channel}/*", lambda sample: samples.put((str(sample.key_expr), sample.payload.to_bytes()))
    )
    try:
        assert holder.wait_for_peers(5.0), "the foreign subscriber never matched"
        sent = [
            can.Message(arbitration_id=0x123, data=b"\x01\x02\x03", is_extended_id=False),
            can.Message(arbitration_id=0x1ABCDEF0, data=bytes(range(8)), is_extended_id=True),
            can.Message(
                arbitration_id=0x456, data=bytes(range(64)), is_fd=True, bitrate_switch=True, is_extended_id=False
            ),
            can.Message(arbitration_id=0x321, is_remote_frame=True, dlc=2, is_extended_id=False),
        ]
        before = time.time()
        for message in sent:
            holder.send(message)
        got = []
        for _ in sent:
            key, payload = samples.get(timeout=5.0)
            assert key.startswith(f"vsbot/can/{channel}/") and key.count("/") == 3
            got.append(decode(payload))
        assert [g["id"] for g in got] == [0x123, 0x1ABCDEF0, 0x456, 0x321]
        assert [g["flags"] for g in got] == [0, EXTENDED, FD | BRS, REMOTE]
        assert [g["data"] for g in got[:3]] == [b"\x01\x02\x03", bytes(range(8)), bytes(range(64))]
        assert len(got[3]["data"]) == 2  # a remote frame's length field is its DLC
        for g in got:
            assert before - 1.0 <= g["timestamp"] <= time.time() + 1.0
        assert samples.empty()
    finally:
        subscriber.undeclare()


def _foreign_publisher(session: zenoh.Session, channel: str) -> zenoh.Publisher:
    publisher = session.declare_publisher(
        f"vsbot/can/{channel}/foreign",
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
    )
    deadline = time.monotonic() + 5.0
    while not publisher.matching_status.matching:
        assert time.monotonic() < deadline, "the vsbot bus never matched the foreign publisher"
        time.sleep(0.01)
    return publisher


def test_bus_receives_a_foreign_publisher_frame(holder, foreign, channel):
    publisher = _foreign_publisher(foreign, channel)
    try:
        publisher.put(encode(0x18DAF110, EXTENDED, b"\x02\x10\x03", timestamp=1234.5))
        publisher.put(encode(0x7E0, FD | BRS | ESI, bytes(range(20))))
        first = holder.recv(5.0)
        assert first is not None
        assert (first.arbitration_id, first.is_extended_id, bytes(first.data), first.dlc) == (
            0x18DAF110,
            True,
            b"\x02\x10\x03",
            3,
        )
        assert first.timestamp == 1234.5
        assert (first.is_rx, first.channel, first.is_fd, first.is_remote_frame) == (True, channel, False, False)
        second = holder.recv(5.0)
        assert second is not None
        assert (second.arbitration_id, second.is_fd, second.bitrate_switch, second.error_state_indicator) == (
            0x7E0,
            True,
            True,
            True,
        )
        assert bytes(second.data) == bytes(range(20))
        assert holder.malformed_count == 0
    finally:
        publisher.undeclare()


def test_malformed_payloads_are_dropped_and_counted(holder, foreign, channel):
    publisher = _foreign_publisher(foreign, channel)
    valid = encode(0x100, 0, b"\xaa\xbb")
    malformed = {
        "too short": valid[:5],
        "header only, cut": valid[:15],
        "wrong version": bytes([2]) + valid[1:],
        "length says more": valid[:2] + bytes([5]) + valid[3:],
        "length says less": valid[:2] + bytes([1]) + valid[3:],
        "empty": b"",
    }
    try:
        for payload in malformed.values():
            publisher.put(payload)
        publisher.put(valid)
        got = holder.recv(5.0)
        assert got is not None, "the valid frame after the malformed ones was not received"
        assert (got.arbitration_id, bytes(got.data)) == (0x100, b"\xaa\xbb")
        assert holder.malformed_count == len(malformed)
        assert holder.recv(0.2) is None
    finally:
        publisher.undeclare()
