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


def data_id_state(frame_id: int) -> int:
    """The CRC register after the data ID of ``frame_id``: where every CRC of that frame starts."""
    return _DATA_ID_STATE[frame_id] if 0 <= frame_id < 0x800 else _data_id_state(frame_id)


def frame_crc(frame_id: int, data: bytes | bytearray) -> int:
    """The E2E_CRC byte for a frame: over the data ID and ``data[1:]`` (``data[0]`` is the CRC itself)."""
    table = _TABLE
    crc = _DATA_ID_STATE[frame_id] if 0 <= frame_id < 0x800 else _data_id_state(frame_id)
    for byte in data[1:]:
        crc = table[crc ^ byte]
    return crc ^ CRC8_XOROUT


# Two bytes a lookup, for the codec's generated functions: _PAIR_TABLE[(b2 << 8) | (crc ^ b1)] is the register
# after b1 then b2. A frame's bytes 1 and 2 read as one little-endian half-word are (b2 << 8) | b1, so one XOR
# with the register and one lookup take the CRC two bytes on (65536 small ints, built once at import, ~10 ms).
_PAIR_TABLE = tuple(_TABLE[after_b1 ^ b2] for b2 in range(256) for after_b1 in _TABLE)  # after_b1: _TABLE[crc ^ b1]

# The names frame_crc_expression's source uses: the namespace it is evaluated in must hold these.
CRC_NAMESPACE = {"_CRC_TABLE": _TABLE, "_CRC_PAIR_TABLE": _PAIR_TABLE}


def frame_crc_expression(frame_id: int, dlc: int, word: str) -> str:
    """Python source of one expression equal to ``frame_crc(frame_id, data)``, where ``word`` names
    ``int.from_bytes(data, "little")`` and ``len(data) == dlc``: for code generated per frame (protocol.codec).

    No loop and no bytes: the data ID is a constant start register, bytes 1..dlc-1 go two at a time through
    ``_PAIR_TABLE`` (an odd last byte through the byte table), each read from the integer with a shift and a
    mask (none for the top chunk). For DLC 6: ``_CRC_TABLE[(w >> 40) ^ _CRC_PAIR_TABLE[((w >> 24) & 65535) ^
    _CRC_PAIR_TABLE[((w >> 8) & 65535) ^ S]]] ^ 255``, ``S`` the register after the data ID.
    """
    expression = str(data_id_state(frame_id))
    position = 1  # byte 0 is the CRC itself
    while position < dlc:
        width = 2 if position + 1 < dlc else 1
        chunk = f"{word} >> {8 * position}"
        if position + width < dlc:
            chunk = f"({chunk}) & {(1 << 8 * width) - 1}"
        table = "_CRC_PAIR_TABLE" if width == 2 else "_CRC_TABLE"
        expression = f"{table}[({chunk}) ^ {expression}]"
        position += width
    return f"{expression} ^ {CRC8_XOROUT}"
