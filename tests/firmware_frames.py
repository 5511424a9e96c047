"""Comparing the frames of a two-process run with a reference run of the same seed.

From its first command on, a firmware process sends the same frames as any other run of the seed, with one
exception: HB_CTRL's E2E counter is a rolling one that also counted the heartbeats the process announced
itself with before the plant joined, and how many those were depends on the wall clock (process start-up).
So commands compare byte for byte, E2E included, and heartbeats by their signals. A plant process announces
its nodes too while it waits for the firmware (boot heartbeats of their own counters): from its first
PLANT_TICK on, its frames are those of an in-process run byte for byte.
"""

from __future__ import annotations

from protocol.codec import Codec

CODEC = Codec()
COMMAND_ID = CODEC.frame("WMR_DRIVE_CMD").frame_id
HEARTBEAT_ID = CODEC.frame("HB_CTRL").frame_id
TICK_ID = CODEC.frame("PLANT_TICK").frame_id


def from_first_tick(frames: list[tuple[int, bytes]]) -> list[tuple[int, bytes]]:
    """The plant's frames of tick 0 on (the boot heartbeats before them depend on the clock): tick 0's sensor
    frames come just before its PLANT_TICK."""
    first = next(i for i, (frame_id, _) in enumerate(frames) if frame_id == TICK_ID)
    sensors = 2  # the encoders and the gyro
    return frames[first - sensors :]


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
