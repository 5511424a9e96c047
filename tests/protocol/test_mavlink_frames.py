"""protocol.mavlink_frames: the framer both MAVLink ends use, on a stream cut anywhere and on noise."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

from protocol.mavlink_frames import Counts, take_frames

SENDER = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)


def heartbeat(custom_mode: int) -> bytes:
    return mavlink2.MAVLink_heartbeat_message(10, 8, 0, custom_mode, 3, 3).pack(SENDER)


def test_frames_cut_at_every_byte_come_out_whole_once() -> None:
    stream = b"junk" + heartbeat(1) + bytes([0xFD, 40, 0, 0, 0, 9, 9, 0, 0, 0]) + heartbeat(2) + heartbeat(3)
    for cut in range(1, len(stream)):
        buf, counts, modes = bytearray(), Counts(), []
        for part in (stream[:cut], stream[cut:]):
            buf += part
            modes += [m.custom_mode for m in take_frames(buf, mavlink2.MAVLink(None), counts)]
        assert modes == [1, 2, 3], cut
        assert not buf and counts.bad_packets >= 2, cut  # the junk, the false header


def test_an_incomplete_frame_waits_and_unknown_ids_do_not_swallow_what_follows() -> None:
    frame = heartbeat(7)
    buf = bytearray(frame[:-3])
    assert take_frames(buf, mavlink2.MAVLink(None), Counts()) == [] and bytes(buf) == frame[:-3]
    unknown = bytearray(frame)
    unknown[7:10] = (0xFFFFFF).to_bytes(3, "little")  # a message id the common dialect lacks
    buf, counts = bytearray(unknown + frame), Counts()
    assert [m.custom_mode for m in take_frames(buf, mavlink2.MAVLink(None), counts)] == [7]
    assert counts.unknown_messages == 1
