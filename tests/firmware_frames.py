"""Comparing the firmware's frames of a two-process run with a reference run of the same seed.

From its first command on, a firmware process sends the same frames as any other run of the seed, with one
exception: HB_CTRL's E2E counter is a rolling one that also counted the heartbeats the process announced
itself with before the plant joined, and how many those were depends on the wall clock (process start-up).
So commands compare byte for byte, E2E included, and heartbeats by their signals.
"""

from __future__ import annotations

from protocol.codec import Codec

CODEC = Codec()
COMMAND_ID = CODEC.frame("WMR_WHEEL_CMD").frame_id
HEARTBEAT_ID = CODEC.frame("HB_CTRL").frame_id


def from_first_command(frames: list[tuple[int, bytes]]) -> list[tuple[int, bytes]]:
    """The frames from the first command on (the announce heartbeats before it depend on the clock)."""
    first = next(i for i, (frame_id, _) in enumerate(frames) if frame_id == COMMAND_ID)
    return frames[first:]


def comparable(frames: list[tuple[int, bytes]]) -> list[tuple]:
    """``from_first_command``, with each heartbeat as its signal values (no E2E counter and CRC)."""
    return [
        (frame_id, tuple(sorted(CODEC.decode(frame_id, data).values.items())))
        if frame_id == HEARTBEAT_ID
        else (frame_id, data)
        for frame_id, data in from_first_command(frames)
    ]
