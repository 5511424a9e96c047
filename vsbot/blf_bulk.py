"""A run's CAN log written as BLF from arrays of frames, through python-can's public writer API.

A process writes its CAN log when it stops, from the frames its spool kept (vsbot.frame_spool). The
writer is python-can's ``can.BLFWriter``, a ``can.Listener``: each frame goes to its
``on_message_received`` as a ``can.Message``. One message object is refilled for every frame (its public
attributes; the writer packs a message into its buffer at once and keeps no reference to it) and the
channel is the writer's, which saves building a message and parsing its channel a frame. The file is
the one python-can writes, whatever its BLF internals (tests/unit/test_blf_bulk.py compares them byte for
byte); `.venv/bin/python tools/time_can_log_write.py` measures the cost.

Frames come as arrays of :data:`FRAME_RECORD` (vsbot.frame_spool keeps its records so).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import can
import numpy as np

# A frame as the writer takes it: wall or simulated time [s], identifier, received (1) or sent (0),
# DLC, the data bytes (zero-padded to 8).
FRAME_RECORD = np.dtype(
    [("timestamp_s", "<f8"), ("arbitration_id", "<u4"), ("is_rx", "u1"), ("dlc", "u1"), ("data", "S8")]
)


def blf_channel(channel: str | int | None) -> int:
    """The BLF channel number python-can's writer gives frames of ``channel`` ("vcan0" -> 1; "vsbot" -> 1)."""
    number = can.util.channel2int(channel)
    return 1 if number is None else number + 1


def write_blf(path: Path, chunks: Iterable[np.ndarray], channel: str | int | None = "vsbot") -> int:
    """Write the frames of ``chunks`` (arrays of :data:`FRAME_RECORD`, in order) to the BLF file ``path``, as
    python-can's BLFWriter writes them on channel ``channel``; returns the number of frames."""
    # The channel named once: a message without one is logged on the writer's (python-can parses a name per frame).
    message = can.Message(is_extended_id=False, channel=None)
    count = 0
    with can.BLFWriter(path, channel=blf_channel(channel)) as writer:
        for chunk in chunks:
            # numpy's S8 drops trailing zero bytes; the writer pads the data to 8 again, so the bytes match
            for timestamp, arbitration_id, is_rx, dlc, data in chunk.tolist():
                message.timestamp = timestamp
                message.arbitration_id = arbitration_id
                message.is_rx = bool(is_rx)
                message.dlc = dlc
                message.data = data
                writer.on_message_received(message)
            count += len(chunk)
    return count
