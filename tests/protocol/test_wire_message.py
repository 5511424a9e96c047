"""FrameEncoder's messages are cheap to copy (python-can's virtual bus copies each one per receiver)."""

from __future__ import annotations

import copy

import can

from protocol.bus import open_bus
from protocol.codec import FrameDecoder, FrameEncoder, WireMessage


def _command() -> can.Message:
    values = {"Enable": 1, "Brake": 0, "TorqueRight_Nm": 1.5, "TorqueLeft_Nm": -0.25, "SampleTick": 3}
    return FrameEncoder().message("WMR_DRIVE_CMD", values, counter=3)


def test_a_copy_equals_the_message_field_for_field_and_owns_its_data() -> None:
    message = _command()
    message.timestamp, message.channel, message.is_rx = 12.5, "vcan-x", True
    twin = copy.deepcopy(message)
    assert isinstance(twin, WireMessage) and twin is not message
    assert twin.equals(message, timestamp_delta=None, check_channel=True, check_direction=True)
    assert twin.data is not message.data
    twin.data[2] ^= 0xFF
    assert message.data != twin.data


def test_it_crosses_python_cans_virtual_bus_and_decodes() -> None:
    sender = open_bus("virtual:vsbot-test-wire-message", receive_own_messages=False)
    receiver = open_bus("virtual:vsbot-test-wire-message", receive_own_messages=False)
    try:
        message = _command()
        sender.send(message)
        received = receiver.recv(1.0)
    finally:
        sender.shutdown()
        receiver.shutdown()
    assert received is not None and received is not message
    assert bytes(received.data) == bytes(message.data)
    values = FrameDecoder().decode_message(received).values
    assert (values["Enable"], values["TorqueRight_Nm"], values["TorqueLeft_Nm"]) == (1, 1.5, -0.25)


def test_classic_builds_what_the_constructor_builds() -> None:
    data = bytes(range(8))
    built = WireMessage.classic(0x123, data)
    reference = WireMessage(arbitration_id=0x123, data=data, is_extended_id=False)
    assert built.equals(reference, timestamp_delta=0.0, check_channel=True, check_direction=True)
    assert isinstance(built.data, bytearray) and built.dlc == 8 and not built.is_fd
