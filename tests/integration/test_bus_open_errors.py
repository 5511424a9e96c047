"""Opening a bus that cannot be opened: bounded time, and one line that says what to do."""

from __future__ import annotations

import os
import socket
import threading
import time

import can
import pytest

from protocol.bus import BusOpenError, BusSpecError, open_bus


@pytest.fixture
def mute_tcp_server():
    """A plain TCP server on a free loopback port that accepts connections and never answers."""
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(("127.0.0.1", 0))
    server.listen(16)
    server.settimeout(0.2)
    accepted: list[socket.socket] = []
    stop = threading.Event()

    def accept() -> None:
        while not stop.is_set():
            try:
                connection, _ = server.accept()
            except (TimeoutError, OSError):
                continue
            accepted.append(connection)

    thread = threading.Thread(target=accept, name="mute-tcp-server", daemon=True)
    thread.start()
    yield server.getsockname()[1]
    stop.set()
    thread.join(2.0)
    server.close()
    for connection in accepted:
        connection.close()


def _one_line(error: BaseException) -> str:
    text = str(error)
    assert text and "\n" not in text, f"not one line: {text!r}"
    return text


def test_endpoint_held_by_a_non_zenoh_server_fails_in_bounded_time(mute_tcp_server):
    endpoint = f"tcp/127.0.0.1:{mute_tcp_server}"
    start = time.monotonic()
    with pytest.raises(BusOpenError) as raised:
        open_bus(f"zenoh:{endpoint}", channel="x", connect_timeout=1)
    elapsed = time.monotonic() - start
    assert elapsed < 5.0, f"open_bus took {elapsed:.1f} s with connect_timeout=1"
    message = _one_line(raised.value)
    assert endpoint in message
    assert "pass another endpoint" in message or "start a vsbot process" in message


def test_direct_can_bus_on_a_non_zenoh_server_raises_can_initialization_error(mute_tcp_server):
    with pytest.raises(can.CanInitializationError):
        can.Bus(interface="vsbot-zenoh", channel="x", endpoint=f"tcp/127.0.0.1:{mute_tcp_server}", connect_timeout=1)


@pytest.mark.parametrize(
    ("spec", "advice"),
    [
        ("zenoh:tcp/127.0.0.1:notaport", "tcp/127.0.0.1:7447"),
        ("zenoh:tcp/127.0.0.1:0", "1..65535"),
        ("zenoh:tcp/127.0.0.1:70000", "1..65535"),
        ("zenoh:", "tcp/127.0.0.1:7447"),
        ("nonsense:x", "socketcan:CHANNEL"),
        ("", "use zenoh"),
        ("   ", "use zenoh"),
        ("socketcan", "socketcan:CHANNEL"),
        ("virtual", "virtual:CHANNEL"),
    ],
)
def test_bad_bus_specs(spec, advice):
    start = time.monotonic()
    with pytest.raises(BusSpecError) as raised:
        open_bus(spec)
    assert time.monotonic() - start < 1.0  # refused before any network I/O
    message = _one_line(raised.value)
    assert advice in message
    if spec.strip():
        assert repr(spec.strip()) in message or spec.strip() in message


@pytest.mark.parametrize("bad_channel", ["a/b", "x*", "a b", "**", "$star", "ü"])
def test_bad_channel_name(endpoint, bad_channel):
    with pytest.raises(can.CanInitializationError) as raised:
        can.Bus(interface="vsbot-zenoh", channel=bad_channel, endpoint=endpoint)
    assert repr(bad_channel) in _one_line(raised.value)


def test_bad_channel_name_through_open_bus(endpoint):
    with pytest.raises(BusOpenError) as raised:
        open_bus(f"zenoh:{endpoint}", channel="a/b")
    assert "'a/b'" in _one_line(raised.value)


VCAN0 = "/sys/class/net/vcan0"


def test_socketcan_vcan0_round_trip():
    if not os.path.exists(VCAN0):
        pytest.skip(
            "no vcan0 here: needs the vcan kernel module and 'ip link add dev vcan0 type vcan && ip link set up vcan0'"
        )
    with open_bus("socketcan:vcan0") as tx, open_bus("socketcan:vcan0") as rx:
        sent = can.Message(arbitration_id=0x123, data=b"\x01\x02\x03", is_extended_id=False)
        tx.send(sent)
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            got = rx.recv(0.5)
            if got is not None and got.arbitration_id == 0x123:
                break
        else:
            pytest.fail("frame not received on vcan0")
        assert (bytes(got.data), got.is_extended_id) == (b"\x01\x02\x03", False)


def test_socketcan_missing_interface_says_how_to_create_it():
    assert not os.path.exists("/sys/class/net/vsbotnone0")
    with pytest.raises(BusOpenError) as raised:
        open_bus("socketcan:vsbotnone0")
    message = _one_line(raised.value)
    assert "ip link add" in message and "vsbotnone0" in message
