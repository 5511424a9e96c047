"""vsbot-zenoh buses in one process: what a frame looks like on the other side, the bus API, the mesh."""

from __future__ import annotations

import threading
import time

import can
import pytest

from protocol.bus import open_bus

PEER_TIMEOUT_S = 5.0


def _open_can_bus(endpoint: str, channel: str, **kwargs) -> can.BusABC:
    return can.Bus(interface="vsbot-zenoh", channel=channel, endpoint=endpoint, **kwargs)


def _open_vsbot_bus(endpoint: str, channel: str, **kwargs) -> can.BusABC:
    return open_bus(f"zenoh:{endpoint}", channel=channel, **kwargs)


OPENERS = [pytest.param(_open_can_bus, id="can.Bus"), pytest.param(_open_vsbot_bus, id="open_bus")]


@pytest.fixture(params=OPENERS)
def opener(request, endpoint, buses):
    """``opener(channel, **kwargs)``: a bus on this test's endpoint, opened one of the two documented ways."""

    def _open(channel: str, **kwargs) -> can.BusABC:
        bus = request.param(endpoint, channel, **kwargs)
        buses.append(bus)
        return bus

    return _open


def _pair(opener, channel: str, **rx_kwargs) -> tuple[can.BusABC, can.BusABC]:
    tx = opener(channel)
    rx = opener(channel, **rx_kwargs)
    assert tx.wait_for_peers(PEER_TIMEOUT_S) and rx.wait_for_peers(PEER_TIMEOUT_S)
    return tx, rx


FRAMES = {
    "standard": dict(arbitration_id=0x123, data=b"\x01\x02\x03", is_extended_id=False),
    "standard-8": dict(arbitration_id=0x7FF, data=bytes(range(8)), is_extended_id=False),
    "empty": dict(arbitration_id=0x000, data=b"", is_extended_id=False),
    "extended": dict(arbitration_id=0x1ABCDEF0, data=b"\xaa\x55", is_extended_id=True),
    "remote": dict(arbitration_id=0x321, is_remote_frame=True, dlc=4, is_extended_id=False),
    "remote-extended": dict(arbitration_id=0x18FF00AA, is_remote_frame=True, dlc=8, is_extended_id=True),
    "fd-brs": dict(arbitration_id=0x456, data=bytes(range(64)), is_fd=True, bitrate_switch=True, is_extended_id=False),
    "fd-no-brs-12": dict(arbitration_id=0x1F000001, data=bytes(range(12)), is_fd=True, is_extended_id=True),
    "fd-esi": dict(
        arbitration_id=0x10, data=b"\x01" * 16, is_fd=True, error_state_indicator=True, is_extended_id=False
    ),
}


@pytest.mark.parametrize("kind", FRAMES)
def test_frame_arrives_with_every_field(opener, channel, kind):
    tx, rx = _pair(opener, channel)
    sent = can.Message(**FRAMES[kind])
    tx.send(sent)
    got = rx.recv(2.0)
    assert got is not None, f"{kind} frame not received"
    assert got.arbitration_id == sent.arbitration_id
    assert got.is_extended_id == sent.is_extended_id
    assert got.is_remote_frame == sent.is_remote_frame
    assert got.is_error_frame is False
    assert got.is_fd == sent.is_fd
    assert got.bitrate_switch == sent.bitrate_switch
    assert got.error_state_indicator == sent.error_state_indicator
    assert got.dlc == sent.dlc
    assert bytes(got.data) == bytes(sent.data)
    assert got.is_rx is True
    assert got.channel == channel
    assert got.timestamp == pytest.approx(time.time(), abs=5.0)
    assert rx.recv(0.1) is None, "one frame sent, more than one received"


def test_frames_keep_their_order(opener, channel):
    tx, rx = _pair(opener, channel)
    for i in range(500):
        tx.send(can.Message(arbitration_id=0x200, data=i.to_bytes(2, "little"), is_extended_id=False))
    got = []
    while len(got) < 500:
        message = rx.recv(2.0)
        assert message is not None, f"only {len(got)} of 500 frames received"
        got.append(int.from_bytes(message.data, "little"))
    assert got == list(range(500))


def test_receive_own_messages_true_returns_own_frames_as_tx(opener, channel):
    own = opener(channel, receive_own_messages=True)
    other = opener(channel)
    assert own.wait_for_peers(PEER_TIMEOUT_S) and other.wait_for_peers(PEER_TIMEOUT_S)
    own.send(can.Message(arbitration_id=0x111, data=b"\x11", is_extended_id=False))
    echoed = own.recv(1.0)
    assert echoed is not None
    assert (echoed.arbitration_id, bytes(echoed.data), echoed.is_rx, echoed.channel) == (0x111, b"\x11", False, channel)
    assert own.recv(0.2) is None, "own frame came back twice"
    arrived = other.recv(1.0)
    assert arrived is not None and arrived.is_rx is True
    # A frame from the other bus is still received, as rx.
    other.send(can.Message(arbitration_id=0x222, data=b"\x22", is_extended_id=False))
    from_other = own.recv(1.0)
    assert from_other is not None and (from_other.arbitration_id, from_other.is_rx) == (0x222, True)


def test_receive_own_messages_false_does_not(opener, channel):
    tx, rx = _pair(opener, channel)
    tx.send(can.Message(arbitration_id=0x111, data=b"\x11", is_extended_id=False))
    assert rx.recv(1.0) is not None
    assert tx.recv(0.3) is None, "a bus without receive_own_messages received its own frame"


def test_receive_own_messages_as_string_option(opener, channel):
    # python-can's config files and --bus-kwargs pass options as strings.
    bus = opener(channel, receive_own_messages="false")
    bus.send(can.Message(arbitration_id=0x1, data=b"", is_extended_id=False))
    assert bus.recv(0.2) is None
    bus_on = opener(channel, receive_own_messages="True")
    bus_on.send(can.Message(arbitration_id=0x2, data=b"", is_extended_id=False))
    echoed = bus_on.recv(0.5)
    assert echoed is not None and echoed.arbitration_id == 0x2


def test_channels_are_separate(opener, channel):
    a = opener(channel + "-a")
    b = opener(channel + "-b")
    a_twin = opener(channel + "-a")
    assert a.wait_for_peers(PEER_TIMEOUT_S)  # a_twin subscribed: the mesh itself is up
    assert not b.wait_for_peers(0.3), "a bus on channel -b matched subscribers of another channel"
    a.send(can.Message(arbitration_id=0x100, data=b"a", is_extended_id=False))
    b.send(can.Message(arbitration_id=0x200, data=b"b", is_extended_id=False))
    got = a_twin.recv(1.0)
    assert got is not None and got.arbitration_id == 0x100
    assert a_twin.recv(0.3) is None
    assert b.recv(0.3) is None


def test_software_filters(opener, channel):
    tx = opener(channel)
    rx = opener(channel, can_filters=[{"can_id": 0x100, "can_mask": 0x7F0}])
    assert tx.wait_for_peers(PEER_TIMEOUT_S)
    for can_id in (0x100, 0x205, 0x10F, 0x110, 0x101):
        tx.send(can.Message(arbitration_id=can_id, data=b"\x00", is_extended_id=False))
    got = []
    while (message := rx.recv(0.5)) is not None:
        got.append(message.arbitration_id)
    assert got == [0x100, 0x10F, 0x101]
    # Filters can be changed on an open bus.
    rx.set_filters([{"can_id": 0x205, "can_mask": 0x7FF, "extended": False}])
    tx.send(can.Message(arbitration_id=0x100, data=b"", is_extended_id=False))
    tx.send(can.Message(arbitration_id=0x205, data=b"", is_extended_id=False))
    tx.send(can.Message(arbitration_id=0x205, data=b"", is_extended_id=True))
    got = []
    while (message := rx.recv(0.5)) is not None:
        got.append((message.arbitration_id, message.is_extended_id))
    assert got == [(0x205, False)]


@pytest.mark.parametrize("timeout_s", [0.0, 0.05, 0.2])
def test_recv_on_a_silent_bus_times_out(opener, channel, timeout_s):
    bus = opener(channel)
    opener(channel)  # a silent peer
    start = time.monotonic()
    assert bus.recv(timeout=timeout_s) is None
    elapsed = time.monotonic() - start
    assert timeout_s - 0.01 <= elapsed < timeout_s + 0.5


def test_recv_timeout_after_frames(opener, channel):
    # A timeout that follows received frames still ends on time (stale wakes must not end it early,
    # and a frame-ended wait must not leave the waker armed).
    tx, rx = _pair(opener, channel)
    for _ in range(3):
        tx.send(can.Message(arbitration_id=0x1, data=b"", is_extended_id=False))
        assert rx.recv(1.0) is not None
        start = time.monotonic()
        assert rx.recv(0.15) is None
        assert 0.14 <= time.monotonic() - start < 0.6


def test_receive_spin_hands_over_what_arrives_while_polling(opener, channel):
    # The lockstep processes poll before they block (ZenohBus.set_receive_spin): a frame (here a batch of
    # three) sent while the receiver polls is received, in order, none lost between the poll and the queue.
    tx, rx = _pair(opener, channel, receive_spin_us="1000000")
    frames = [can.Message(arbitration_id=0x100 + i, data=bytes([i]), is_extended_id=False) for i in range(3)]
    sender = threading.Timer(0.05, tx.send_batch, args=(frames,))
    sender.start()
    try:
        got = [rx.recv(5.0) for _ in frames]
    finally:
        sender.join()
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(0x100 + i, bytes([i])) for i in range(3)]


@pytest.mark.parametrize("timeout_s", [0.0, 0.002, 0.1])
def test_receive_spin_keeps_the_timeout(opener, channel, timeout_s):
    bus = opener(channel)
    opener(channel)  # a silent peer
    bus.set_receive_spin(0.05)
    start = time.monotonic()
    assert bus.recv(timeout=timeout_s) is None
    elapsed = time.monotonic() - start
    assert timeout_s - 0.001 <= elapsed < timeout_s + 0.5


@pytest.mark.parametrize("seconds", [-0.001, float("nan"), float("inf")])
def test_receive_spin_refuses_what_is_not_a_duration(opener, channel, seconds):
    bus = opener(channel)
    with pytest.raises(ValueError, match="receive spin must be a finite number of seconds >= 0"):
        bus.set_receive_spin(seconds)


def test_shutdown(opener, channel):
    bus = opener(channel)
    bus.shutdown()
    with pytest.raises(can.CanOperationError):
        bus.send(can.Message(arbitration_id=0x1, data=b"", is_extended_id=False))
    with pytest.raises(can.CanOperationError):
        bus.recv(0.1)
    with pytest.raises(can.CanOperationError):
        bus.recv(0)
    bus.shutdown()  # harmless


def test_shutdown_frees_the_endpoint_for_the_next_bus(opener, channel):
    first = opener(channel)
    assert first.session_info.role == "listening"
    first.shutdown()
    second = opener(channel)
    assert second.session_info.role == "listening"


def test_context_manager_shuts_down(endpoint, channel):
    with can.Bus(interface="vsbot-zenoh", channel=channel, endpoint=endpoint) as bus:
        assert bus.recv(0) is None
    with pytest.raises(can.CanOperationError):
        bus.recv(0)


def test_wait_for_peers(opener, channel):
    alone = opener(channel)
    start = time.monotonic()
    assert alone.wait_for_peers(0.3) is False
    assert 0.29 <= time.monotonic() - start < 1.0
    peer = opener(channel)
    assert alone.wait_for_peers(PEER_TIMEOUT_S) is True
    assert peer.wait_for_peers(PEER_TIMEOUT_S) is True
    peer.shutdown()
    deadline = time.monotonic() + PEER_TIMEOUT_S
    while alone.wait_for_peers(0) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert alone.wait_for_peers(0) is False, "the peer left but is still matched"


def test_roles_and_channel_info(opener, endpoint, channel):
    first = opener(channel)
    second = opener(channel)
    assert first.session_info.role == "listening" and first.session_info.endpoint == endpoint
    assert second.session_info.role == "connected" and second.session_info.endpoint == endpoint
    assert second.session_info.listen_endpoint.startswith("tcp/127.0.0.1:")
    assert channel in first.channel_info and endpoint in first.channel_info
    assert first.channel_info == f"vsbot-zenoh channel {channel} via {endpoint} (listening)"


MESH_TRIALS = 25


def _link_works(sender: can.BusABC, receiver: can.BusABC, deadline_s: float) -> bool:
    """Probe until a frame of ``sender`` reaches ``receiver`` (True) or ``deadline_s`` passes (False)."""
    probe = can.Message(arbitration_id=0x7FF, data=b"probe", is_extended_id=False)
    deadline = time.monotonic() + deadline_s
    while time.monotonic() < deadline:
        sender.send(probe)
        if receiver.recv(0.01) is not None:
            return True
    return False


@pytest.mark.slow
def test_three_buses_form_a_mesh_that_stays_up(endpoint, channel):
    """Two non-holders meet directly (gossip) and keep their link: peers do not relay for each other.

    ``wait_for_peers`` returns once *a* peer is subscribed; the gossiped link between the two later
    buses follows within milliseconds. Each trial probes every ordered pair until a frame gets through,
    lets the mesh settle, then checks that one frame of every bus reaches both others exactly once.
    Repeated because the failure it guards against (both non-holders opening their link to each other
    at once, which lost that link for good) hit about one trial in eight.
    """
    for trial in range(MESH_TRIALS):
        buses = [can.Bus(interface="vsbot-zenoh", channel=channel, endpoint=endpoint) for _ in range(3)]
        try:
            assert [b.session_info.role for b in buses] == ["listening", "connected", "connected"]
            for s, sender in enumerate(buses):
                for r, receiver in enumerate(buses):
                    if s != r:
                        assert _link_works(sender, receiver, PEER_TIMEOUT_S), f"trial {trial}: no link {s} -> {r}"
            time.sleep(0.15)
            for bus in buses:
                while bus.recv(0) is not None:
                    pass
            for index, sender in enumerate(buses):
                sender.send(can.Message(arbitration_id=0x100 + index, data=b"", is_extended_id=False))
            for r, receiver in enumerate(buses):
                got = [m.arbitration_id for m in (receiver.recv(1.0), receiver.recv(1.0)) if m is not None]
                assert sorted(got) == [0x100 + i for i in range(3) if i != r], f"trial {trial}: bus {r} got {got}"
            for receiver in buses:
                assert receiver.recv(0.02) is None, f"trial {trial}: a frame arrived twice"
        finally:
            for bus in buses:
                bus.shutdown()


def test_passive_state_is_listen_only(opener, channel):
    # python-can's logger sets bus.state for --active / --passive; PASSIVE means listen only.
    tx, rx = _pair(opener, channel)
    frame = can.Message(arbitration_id=0x42, data=b"\x01", is_extended_id=False)
    tx.state = can.BusState.PASSIVE
    assert tx.state is can.BusState.PASSIVE
    with pytest.raises(can.CanOperationError, match="listen-only"):
        tx.send(frame)
    tx.state = can.BusState.ACTIVE
    tx.send(frame)
    received = rx.recv(PEER_TIMEOUT_S)
    assert received is not None and received.arbitration_id == 0x42
    with pytest.raises(ValueError, match="ACTIVE or PASSIVE"):
        tx.state = can.BusState.ERROR
