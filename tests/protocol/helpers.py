"""Shared helpers for the protocol tests: the frames to parametrize over and raw-bit surgery on payloads.

Parametrization needs the frames at collection time, so they are built here at import (the DBC is
parsed once, ``load_database`` is cached) rather than in a fixture.
"""

from __future__ import annotations

from protocol.codec import Codec, FrameSpec, SignalSpec
from protocol.e2e import frame_crc

FRAMES: tuple[FrameSpec, ...] = Codec().frames
FRAME_NAMES: tuple[str, ...] = tuple(f.name for f in FRAMES)
# The frames that may be sent (FrameEncoder refuses a retired one): what the tests of the stateful encoder take.
LIVE_FRAMES: tuple[FrameSpec, ...] = tuple(f for f in FRAMES if not f.retired)


def physical(signal: SignalSpec, raw: int) -> float | int:
    """The physical value of ``raw`` as the codec returns it: the integer itself for identity signals."""
    return raw if signal.is_identity else raw * signal.scale + signal.offset


def values_at(frame: FrameSpec, which: str) -> dict[str, float | int]:
    """Every payload signal at its raw minimum (``"min"``), maximum (``"max"``) or the middle (``"mid"``)."""
    out: dict[str, float | int] = {}
    for s in frame.payload:
        raw = {"min": s.raw_min, "max": s.raw_max, "mid": (s.raw_min + s.raw_max) // 2}[which]
        out[s.name] = physical(s, raw)
    return out


def with_raw(frame: FrameSpec, data: bytes, signal_name: str, raw: int) -> bytes:
    """``data`` with ``signal_name``'s bits replaced by ``raw`` (two's complement) and a fresh, valid CRC.

    This forges a frame the codec's encoder would refuse to build, to test the decoder's own checks
    behind the CRC.
    """
    spec = frame.signal(signal_name)
    mask = (1 << spec.length) - 1
    word = int.from_bytes(data, "little")
    word = (word & ~(mask << spec.start)) | ((raw & mask) << spec.start)
    forged = bytearray(word.to_bytes(len(data), "little"))
    forged[0] = frame_crc(frame.frame_id, forged)
    return bytes(forged)
