"""MAVLink frames out of a byte stream: the one framer of the vehicle's links and the ground station's socket.

pymavlink's own parser (``MAVLink.parse_buffer``, also behind mavutil), on a byte that looks like a start
marker, takes the length in the bogus header after it and discards that many bytes when the CRC fails, so
noise before a valid frame can swallow the frame. Here a frame that does not decode costs one byte: the
search for the next start marker goes on from the byte after the false one, which may lie inside it.

Used by firmware.common.mavlink.link (every ground station's TCP and UDP peer) and groundstation.mavlink_socket.
"""

from __future__ import annotations

from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink2

MARKER_V1, MARKER_V2 = 0xFE, 0xFD
SIGNATURE_LEN = 13
_HEADER_V1, _HEADER_V2, _CRC_LEN = 6, 10, 2


class FrameCounts(Protocol):
    """Where :func:`take_frames` counts what it could not deliver (firmware.common.mavlink.link.LinkStats is one)."""

    bad_packets: int  # frames that failed to decode, runs of bytes between frames
    unknown_messages: int  # well-framed but not in the common dialect
    signing_refused: int  # well-formed frames the signing policy refused


class Counts:
    """A plain :class:`FrameCounts`."""

    def __init__(self) -> None:
        self.bad_packets = self.unknown_messages = self.signing_refused = 0


def take_frames(buf: bytearray, mav: mavlink2.MAVLink, counts: FrameCounts) -> list[mavlink2.MAVLink_message]:
    """Decode the complete frames at the front of ``buf`` with ``mav`` (its signing state applies) and remove
    the bytes they and any noise took; an incomplete frame at the end stays for the next bytes.

    Never raises on what the bytes hold: a frame that fails to decode, noise, a message id the common dialect
    lacks are counted in ``counts`` and skipped.
    """
    messages = []
    n = len(buf)
    i = 0
    while i < n:
        byte = buf[i]
        if byte != MARKER_V2 and byte != MARKER_V1:
            # Skip to the next start byte; a run of junk counts as one bad packet.
            j2, j1 = buf.find(b"\xfd", i), buf.find(b"\xfe", i)
            j = min(j for j in (j1, j2, n) if j >= 0)
            counts.bad_packets += 1
            i = j
            continue
        if n - i < 3:
            break
        length = buf[i + 1]
        if byte == MARKER_V2:
            flags = buf[i + 2]
            if flags & ~mavlink2.MAVLINK_IFLAG_SIGNED:
                counts.bad_packets += 1
                i += 1
                continue
            signature = SIGNATURE_LEN if flags & mavlink2.MAVLINK_IFLAG_SIGNED else 0
            total = _HEADER_V2 + length + _CRC_LEN + signature
        else:
            total = _HEADER_V1 + length + _CRC_LEN
        if n - i < total:
            break
        msg_id = buf[i + 7] | buf[i + 8] << 8 | buf[i + 9] << 16 if byte == MARKER_V2 else buf[i + 5]
        if msg_id not in mavlink2.mavlink_map:
            # Its CRC cannot be checked (no CRC extra), so it may be noise that looks like a header:
            # never let it swallow the bytes after it.
            counts.unknown_messages += 1
            i += 1
            continue
        try:
            msg = mav.decode(buf[i : i + total])
        except mavlink2.MAVError as exc:
            if "signature" in str(exc).lower():
                # A well-formed frame refused by signing policy: skip it whole.
                counts.signing_refused += 1
                i += total
            else:
                counts.bad_packets += 1
                i += 1  # resynchronise on the next start byte, which may be inside this frame
            continue
        except Exception:  # pymavlink raises more than MAVError on hostile payloads; never die here
            counts.bad_packets += 1
            i += 1
            continue
        i += total
        messages.append(msg)
    del buf[:i]
    return messages
