"""The lockstep loop's in-process bus behaves, for its nodes, as python-can's virtual bus does."""

from __future__ import annotations

import can
import pytest

from protocol.codec import FrameDecoder, FrameEncoder
from protocol.lockstep_bus import LockstepBus


def _frames(count: int) -> list[can.Message]:
    encoder = FrameEncoder()
    return [encoder.message("PLANT_TICK", {"Lockstep": 1, "Tick": tick}, counter=tick) for tick in range(count)]


@pytest.fixture
def ends():
    plant, firmware = LockstepBus.pair("test")
    yield plant, firmware
    plant.shutdown()
    firmware.shutdown()


def test_frames_reach_the_other_end_in_order_as_copies(ends) -> None:
    plant, firmware = ends
    sent = _frames(3)
    for message in sent:
        plant.send(message)
    assert plant.recv(0) is None  # no own frames
    received = [firmware.recv(0) for _ in sent]
    assert firmware.recv(0) is None
    decoder = FrameDecoder()
    assert [decoder.decode_message(m).values["Tick"] for m in received] == [0, 1, 2]
    for original, copy in zip(sent, received, strict=True):
        assert copy is not original and copy.data is not original.data and copy.is_rx
        assert copy.equals(original, timestamp_delta=0.0, check_channel=False)


def test_filters_apply(ends) -> None:
    plant, firmware = ends
    firmware.set_filters([{"can_id": 0x7FF, "can_mask": 0x7FF}])
    plant.send(_frames(1)[0])
    assert firmware.recv(0) is None


def test_a_wait_that_could_never_end_raises_and_a_closed_bus_refuses(ends) -> None:
    plant, firmware = ends
    assert firmware.recv(0.001) is None
    with pytest.raises(can.CanOperationError):
        firmware.recv()
    firmware.shutdown()
    plant.send(_frames(1)[0])  # nobody listens: like a virtual bus with no other end
    with pytest.raises(can.CanOperationError):
        firmware.send(_frames(1)[0])
