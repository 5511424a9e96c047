"""A python-can message that is cheap to build and to copy: the frames of the 1 kHz loops (protocol.codec's
encoder, protocol.zenoh_bus's receiver)."""

from __future__ import annotations

import can


class WireMessage(can.Message):
    """A python-can message that is cheap to copy.

    python-can's virtual bus deep-copies every message for every receiver, through ``copy.deepcopy`` and
    ``Message.__init__``: about half of what a frame costs on an in-process lockstep bus. The copy here
    is the same field for field (its data a new bytearray), built without either.
    """

    __slots__ = ()

    @classmethod
    def classic(cls, arbitration_id: int, data: bytes | bytearray) -> WireMessage:
        """A classic CAN 2.0A data frame: what ``WireMessage(arbitration_id=..., data=..., is_extended_id=False)``
        builds, field for field, without ``Message.__init__``'s keyword handling (a frame is built per
        signal frame per tick)."""
        message = object.__new__(cls)
        message.timestamp = 0.0
        message.arbitration_id = arbitration_id
        message.is_extended_id = False
        message.is_remote_frame = False
        message.is_error_frame = False
        message.channel = None
        message.dlc = len(data)
        message.data = bytearray(data)
        message.is_fd = False
        message.is_rx = True
        message.bitrate_switch = False
        message.error_state_indicator = False
        return message

    def __deepcopy__(self, memo: dict | None) -> WireMessage:
        twin = object.__new__(WireMessage)
        twin.timestamp = self.timestamp
        twin.arbitration_id = self.arbitration_id
        twin.is_extended_id = self.is_extended_id
        twin.is_remote_frame = self.is_remote_frame
        twin.is_error_frame = self.is_error_frame
        twin.channel = self.channel
        twin.dlc = self.dlc
        twin.data = bytearray(self.data)
        twin.is_fd = self.is_fd
        twin.is_rx = self.is_rx
        twin.bitrate_switch = self.bitrate_switch
        twin.error_state_indicator = self.error_state_indicator
        return twin
