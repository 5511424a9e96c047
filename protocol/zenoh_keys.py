"""zenoh key expressions and payload layouts used by vsbot, versioned; any zenoh client can use them.

Every vsbot process opens a zenoh peer session with multicast scouting off and meets the others at
:data:`DEFAULT_ENDPOINT` (the first to start listens there, the others connect and zenoh's gossip makes a
full mesh), so no process relays another's traffic and any may stop or restart. CAN frames go on
``vsbot/can/<channel>/<sender>`` (one publisher per bus instance keeps each sender's order) with a 16-byte
little-endian header per frame, wire version :data:`CAN_WIRE_VERSION`; telemetry keys are in
:mod:`protocol.telemetry`. The meeting rules, keys and byte layouts: docs/architecture.md, "zenoh keys and
payloads".
"""

from __future__ import annotations

import re
import struct
from typing import NamedTuple

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_CAN_CHANNEL = "vsbot"
CAN_ROOT = "vsbot/can"
CAN_WIRE_VERSION = 1

CAN_HEADER = struct.Struct("<BBBxId")
FLAG_EXTENDED = 0x01
FLAG_REMOTE = 0x02
FLAG_ERROR = 0x04
FLAG_FD = 0x08
FLAG_BRS = 0x10
FLAG_ESI = 0x20

_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]+$")


def check_chunk(name: str, what: str) -> str:
    """``name`` if it can stand as one zenoh key chunk (letters, digits, ``_ . -``), else ValueError."""
    if not isinstance(name, str) or not _CHUNK.match(name):
        raise ValueError(f"{what} {name!r} is not usable in a zenoh key: use letters, digits, '_', '.', '-'")
    return name


def can_bus_key(channel: str) -> str:
    """Key expression matching every sender on CAN channel ``channel``."""
    return f"{CAN_ROOT}/{check_chunk(channel, 'CAN channel')}/*"


def can_sender_key(channel: str, sender: str) -> str:
    """Key one bus instance publishes its frames on."""
    return f"{CAN_ROOT}/{check_chunk(channel, 'CAN channel')}/{check_chunk(sender, 'sender id')}"


class CanWireFrame(NamedTuple):
    arbitration_id: int
    flags: int
    timestamp: float
    data: bytes


def pack_can_frame(arbitration_id: int, flags: int, timestamp: float, data: bytes | bytearray) -> bytes:
    """One frame as the payload of a zenoh sample (layout in the module docstring)."""
    return CAN_HEADER.pack(CAN_WIRE_VERSION, flags, len(data), arbitration_id, timestamp) + bytes(data)


def unpack_can_frames(payload: bytes) -> list[CanWireFrame]:
    """Every frame in a sample's payload, in order; ValueError (and no frame) if any part is malformed."""
    frames = []
    offset = 0
    size = CAN_HEADER.size
    while offset < len(payload) or not frames:
        if len(payload) - offset < size:
            raise ValueError(
                f"{len(payload) - offset} bytes at offset {offset} are shorter than the {size}-byte header"
            )
        version, flags, length, arbitration_id, timestamp = CAN_HEADER.unpack_from(payload, offset)
        if version != CAN_WIRE_VERSION:
            raise ValueError(f"wire version {version}, this vsbot speaks {CAN_WIRE_VERSION}")
        end = offset + size + length
        if end > len(payload):
            raise ValueError(f"header says {length} data bytes, payload carries {len(payload) - offset - size}")
        frames.append(CanWireFrame(arbitration_id, flags, timestamp, payload[offset + size : end]))
        offset = end
    return frames


def unpack_can_frame(payload: bytes) -> CanWireFrame:
    """The one frame in a sample's payload; ValueError when it is malformed or holds several."""
    frames = unpack_can_frames(payload)
    if len(frames) != 1:
        raise ValueError(f"payload holds {len(frames)} frames, expected one")
    return frames[0]
