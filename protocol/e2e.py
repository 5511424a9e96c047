"""E2E protection of vsbot CAN frames: CRC-8/SAE-J1850 over data ID and payload, rolling counter.

The layout is the same in every frame (and stated in vsbot.dbc's file comment):

- byte 0: ``E2E_CRC``, CRC-8/SAE-J1850 — polynomial 0x1D, initial value 0xFF, final XOR 0xFF, not
  reflected (check value 0x4B for ASCII ``123456789``), as in AUTOSAR E2E Profile 1 — computed over
  the *data ID* (the 11-bit CAN identifier as two bytes, low byte first) followed by data bytes
  1..DLC-1. Folding the identifier in makes a payload that arrives under the wrong identifier fail.
- low nibble of byte 1: ``E2E_Counter``, incremented by one (mod 16) with every transmission.
"""

from __future__ import annotations

CRC8_POLY = 0x1D
CRC8_INIT = 0xFF
CRC8_XOROUT = 0xFF
COUNTER_MODULO = 16


def _make_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_TABLE = _make_table(CRC8_POLY)


def crc8_sae_j1850(data: bytes | bytearray) -> int:
    """CRC-8/SAE-J1850 of ``data`` (0..255)."""
    crc = CRC8_INIT
    table = _TABLE
    for byte in data:
        crc = table[crc ^ byte]
    return crc ^ CRC8_XOROUT


def _data_id_state(frame_id: int) -> int:
    """The CRC register after the data ID's two bytes (low byte first)."""
    crc = _TABLE[CRC8_INIT ^ (frame_id & 0xFF)]
    return _TABLE[crc ^ ((frame_id >> 8) & 0xFF)]


# Every 11-bit identifier's register after its data ID, so a frame's CRC starts from there: the CRC runs ~8 times
# a lockstep tick, and this with iterating the payload's bytes directly takes it from ~1.7 to ~0.6 us.
_DATA_ID_STATE = tuple(_data_id_state(frame_id) for frame_id in range(0x800))


def frame_crc(frame_id: int, data: bytes | bytearray) -> int:
    """The E2E_CRC byte for a frame: over the data ID and ``data[1:]`` (``data[0]`` is the CRC itself)."""
    table = _TABLE
    crc = _DATA_ID_STATE[frame_id] if 0 <= frame_id < 0x800 else _data_id_state(frame_id)
    for byte in data[1:]:
        crc = table[crc ^ byte]
    return crc ^ CRC8_XOROUT
