"""groundstation.mavlink_socket over real loopback sockets: the ground station's link without mavutil.

The far end is a plain socket packing with pymavlink's codec, so what is checked is the transport: framing
across reads, bad bytes, a closed connection, and where UDP answers go.
"""

from __future__ import annotations

import socket
import sys

import pytest

from groundstation.mavlink_socket import mavlink, open_mavlink, split_url

VEHICLE = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
IDS = {"source_system": 255, "source_component": 190}


def _packet(msg) -> bytes:
    return msg.pack(VEHICLE)


def _heartbeat(custom_mode: int = 0) -> bytes:
    return _packet(
        mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_GROUND_ROVER, mavlink.MAV_AUTOPILOT_GENERIC, 0, custom_mode, mavlink.MAV_STATE_STANDBY, 3
        )
    )


def _recv_real(link, timeout_s: float = 2.0):
    """The next message (skipped bytes never come back as messages)."""
    msg = link.recv(timeout_s)
    while msg is None and timeout_s > 0:  # a read may hold only part of a frame
        msg, timeout_s = link.recv(0.1), timeout_s - 0.1
    return msg


@pytest.fixture
def tcp_server():
    server = socket.create_server(("127.0.0.1", 0))
    yield server
    server.close()


def test_connection_strings_are_checked_with_the_reason() -> None:
    assert split_url("tcp:127.0.0.1:5760") == ("tcp", "127.0.0.1", 5760)
    assert split_url("udp:0.0.0.0:14550") == ("udp", "0.0.0.0", 14550)
    for bad, why in (
        ("serial:/dev/ttyUSB0:57600", "scheme 'serial'"),
        ("tcp:5760", "HOST:PORT"),
        ("udpin:127.0.0.1:0", "HOST:PORT"),
        ("udpout:127.0.0.1:70000", "HOST:PORT"),
    ):
        with pytest.raises(ValueError, match=why):
            split_url(bad)


def test_tcp_messages_split_across_reads_and_bad_bytes_between_them_arrive_whole(tcp_server) -> None:
    link = open_mavlink(f"tcp:127.0.0.1:{tcp_server.getsockname()[1]}", **IDS)
    vehicle, _ = tcp_server.accept()
    try:
        first, second = _heartbeat(0x03040000), _heartbeat(0x04040000)
        vehicle.sendall(first[:5])
        assert link.recv(0.2) is None  # half a frame: nothing yet, and no exception
        vehicle.sendall(first[5:] + b"line noise" + second)  # bytes with no start marker: skipped
        assert _recv_real(link).custom_mode == 0x03040000
        assert _recv_real(link).custom_mode == 0x04040000
        # and what the ground station sends is MAVLink 2 with its own ids
        link.mav.send(link.mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        data = vehicle.recv(1024)
        assert data[0] == 0xFD
        parsed = mavlink.MAVLink(None).parse_buffer(data)
        assert [(m.get_type(), m.get_srcSystem(), m.get_srcComponent()) for m in parsed] == [("COMMAND_LONG", 255, 190)]
    finally:
        vehicle.close()
        link.close()


def test_noise_that_looks_like_a_frame_header_does_not_swallow_the_frame_after_it(tcp_server) -> None:
    # A false start byte whose header declares 32 bytes of payload (44 with header and CRC): pymavlink's parser
    # takes that length, fails the CRC and discards those bytes, the two valid heartbeats they cover with them.
    noise = bytes([0xFD, 32, 0, 0, 0, 1, 1, 0, 0, 0])
    data = noise + _heartbeat(1) + _heartbeat(2) + _heartbeat(3)
    pymavlink = mavlink.MAVLink(None)
    pymavlink.robust_parsing = True
    assert [m.custom_mode for m in pymavlink.parse_buffer(data) if m.get_type() == "HEARTBEAT"] == [3]
    link = open_mavlink(f"tcp:127.0.0.1:{tcp_server.getsockname()[1]}", **IDS)
    vehicle, _ = tcp_server.accept()
    try:
        vehicle.sendall(data)
        assert [_recv_real(link).custom_mode for _ in range(3)] == [1, 2, 3]
        assert link.counts.bad_packets >= 1
    finally:
        vehicle.close()
        link.close()


def test_a_vehicle_closing_tcp_is_a_connection_error_not_silence(tcp_server) -> None:
    link = open_mavlink(f"tcp:127.0.0.1:{tcp_server.getsockname()[1]}", **IDS)
    vehicle, _ = tcp_server.accept()
    vehicle.close()
    try:
        with pytest.raises(ConnectionError, match="closed the connection"):
            link.recv(2.0)
    finally:
        link.close()


def test_tcp_to_a_port_nobody_listens_on_is_refused() -> None:
    with socket.create_server(("127.0.0.1", 0)) as probe:
        port = probe.getsockname()[1]
    with pytest.raises(OSError):
        open_mavlink(f"tcp:127.0.0.1:{port}", **IDS)


def test_udpin_answers_whoever_sent_last() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    link = open_mavlink(f"udpin:127.0.0.1:{port}", **IDS)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(2.0)
    try:
        link.mav.send(link.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        vehicle.sendto(_heartbeat(), ("127.0.0.1", port))  # nobody heard before this: the send above is dropped
        assert _recv_real(link).get_type() == "HEARTBEAT"
        link.mav.send(link.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        data, _ = vehicle.recvfrom(1024)
        assert [m.get_type() for m in mavlink.MAVLink(None).parse_buffer(data)] == ["HEARTBEAT"]
    finally:
        vehicle.close()
        link.close()


def test_udpout_sends_to_its_address_and_reads_the_answers() -> None:
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(2.0)
    link = open_mavlink(f"udpout:127.0.0.1:{vehicle.getsockname()[1]}", **IDS)
    try:
        link.mav.send(link.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        data, gcs_address = vehicle.recvfrom(1024)
        assert mavlink.MAVLink(None).parse_buffer(data)[0].get_srcSystem() == 255
        vehicle.sendto(_heartbeat(7), gcs_address)
        assert _recv_real(link).custom_mode == 7
    finally:
        vehicle.close()
        link.close()


def test_the_ground_station_link_does_not_import_mavutil() -> None:
    """What the transport is for: a `vsbot gcs` command starts without mavutil (and numpy) loaded."""
    import subprocess

    code = "import groundstation.connection, sys; print('pymavlink.mavutil' in sys.modules, 'numpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]
