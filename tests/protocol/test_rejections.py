"""Every reason a frame is refused, with its own exception type and a message naming frame and reason.

A receiver counts bad frames by one base type (FrameError, a ValueError); failsafes and these tests
tell the reasons apart by subclass, and a log line must say which frame failed and why.
"""

from __future__ import annotations

import math

import can
import pytest

from protocol.codec import FrameDecoder, FrameEncoder
from protocol.errors import (
    CounterJumpError,
    CrcError,
    DlcError,
    FrameError,
    RangeError,
    SignalError,
    UnknownFrameError,
)

from .helpers import FRAMES, values_at, with_raw

frame_param = pytest.mark.parametrize("frame", FRAMES, ids=lambda f: f.name)

_WHEEL_CMD = {"Enable": 1, "Brake": 0, "TorqueLeft_Nm": 1.5, "TorqueRight_Nm": -0.25, "SampleTick": 7}
_TICK_VALUES = {"Lockstep": 1, "Tick": 1234}


def _valid(codec, frame, counter=3):
    return codec.encode(frame.name, values_at(frame, "mid"), counter)


@pytest.mark.parametrize(
    "error_type", [UnknownFrameError, DlcError, CrcError, RangeError, CounterJumpError, SignalError]
)
def test_every_rejection_is_a_frame_error_and_a_value_error(error_type):
    assert issubclass(error_type, FrameError)
    assert issubclass(error_type, ValueError)


# --- CRC ---------------------------------------------------------------------------------------------


@frame_param
def test_any_single_flipped_bit_is_a_crc_error(codec, frame):
    # The CRC is checked before the ranges, so even a flip that gives an out-of-range value reports CRC.
    data = _valid(codec, frame)
    for bit in range(8 * frame.dlc):
        corrupted = bytearray(data)
        corrupted[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(CrcError) as caught:
            codec.decode(frame.frame_id, bytes(corrupted))
        assert frame.name in str(caught.value)
        assert "CRC mismatch" in str(caught.value)
        assert caught.value.frame == frame.name
        assert caught.value.frame_id == frame.frame_id


@frame_param
def test_payload_under_another_identifier_of_the_same_dlc_is_a_crc_error(codec, frame):
    # The data ID folded into the CRC is what catches a frame sent under the wrong identifier.
    others = [f for f in FRAMES if f.dlc == frame.dlc and f.frame_id != frame.frame_id]
    data = _valid(codec, frame)
    for other in others:
        with pytest.raises(CrcError, match=other.name):
            codec.decode(other.frame_id, data)


def test_some_frames_share_a_dlc_so_the_identifier_check_is_exercised():
    dlcs = [f.dlc for f in FRAMES]
    assert any(dlcs.count(d) > 1 for d in dlcs)


# --- DLC ---------------------------------------------------------------------------------------------


@frame_param
def test_too_short_payload_is_a_dlc_error(codec, frame):
    with pytest.raises(DlcError) as caught:
        codec.decode(frame.frame_id, _valid(codec, frame)[:-1])
    assert frame.name in str(caught.value)
    assert f"DLC {frame.dlc - 1}, the DBC says {frame.dlc}" in str(caught.value)


@frame_param
def test_too_long_payload_is_a_dlc_error(codec, frame):
    with pytest.raises(DlcError) as caught:
        codec.decode(frame.frame_id, _valid(codec, frame) + b"\x00")
    assert frame.name in str(caught.value)
    assert f"DLC {frame.dlc + 1}, the DBC says {frame.dlc}" in str(caught.value)


def test_empty_payload_is_a_dlc_error(codec):
    with pytest.raises(DlcError, match="WMR_DRIVE_CMD"):
        codec.decode(codec.frame("WMR_DRIVE_CMD").frame_id, b"")


# --- ranges on decoding ------------------------------------------------------------------------------


def test_torque_above_the_dbc_maximum_with_a_valid_crc_is_a_range_error(codec):
    # Raw 32000 fits the 16 signed bits but is 16 N·m, above the DBC's 15: a sender bug, not noise.
    frame = codec.frame("WMR_DRIVE_CMD")
    forged = with_raw(frame, codec.encode(frame.name, _WHEEL_CMD, 0), "TorqueLeft_Nm", 32000)
    with pytest.raises(RangeError) as caught:
        codec.decode(frame.frame_id, forged)
    assert caught.value.signal == "TorqueLeft_Nm"
    message = str(caught.value)
    assert "WMR_DRIVE_CMD" in message
    assert "TorqueLeft_Nm = 16 out of range [-15, 15]" in message


def test_torque_below_the_dbc_minimum_is_a_range_error(codec):
    frame = codec.frame("WMR_DRIVE_CMD")
    forged = with_raw(frame, codec.encode(frame.name, _WHEEL_CMD, 0), "TorqueRight_Nm", -30001)
    with pytest.raises(RangeError, match="TorqueRight_Nm") as caught:
        codec.decode(frame.frame_id, forged)
    assert caught.value.signal == "TorqueRight_Nm"


def test_undefined_node_state_is_a_range_error(codec):
    # NodeState is 4 bits but only 0..3 are states: raw 9 must not be taken for a state.
    frame = codec.frame("HB_CTRL")
    valid = codec.encode(frame.name, {"NodeState": 1, "Uptime_s": 10, "ProtocolHash": 0xBEEF}, 0)
    forged = with_raw(frame, valid, "NodeState", 9)
    with pytest.raises(RangeError) as caught:
        codec.decode(frame.frame_id, forged)
    assert caught.value.signal == "NodeState"
    assert "HB_CTRL" in str(caught.value)
    assert "NodeState = 9 out of range [0, 3]" in str(caught.value)


def test_forged_frame_at_the_bound_is_accepted(codec):
    # Control for the two tests above: the forging helper itself yields frames that decode.
    frame = codec.frame("WMR_DRIVE_CMD")
    forged = with_raw(frame, codec.encode(frame.name, _WHEEL_CMD, 0), "TorqueLeft_Nm", 30000)
    assert codec.decode(frame.frame_id, forged).values["TorqueLeft_Nm"] == 15.0


# --- counters ----------------------------------------------------------------------------------------


def _tick_frame(codec, counter):
    return codec.encode("PLANT_TICK", _TICK_VALUES, counter)


def test_counter_jump_is_a_counter_jump_error_naming_the_lost_frames(codec):
    decoder = FrameDecoder(codec)
    frame_id = codec.frame("PLANT_TICK").frame_id
    decoder.decode(frame_id, _tick_frame(codec, 3))
    with pytest.raises(CounterJumpError) as caught:
        decoder.decode(frame_id, _tick_frame(codec, 7))
    assert (caught.value.previous, caught.value.received) == (3, 7)
    message = str(caught.value)
    assert "PLANT_TICK" in message
    assert "counter jumped 3 -> 7" in message
    assert "3 frame(s) lost" in message


def test_counter_repeat_is_a_counter_jump_error(codec):
    decoder = FrameDecoder(codec)
    frame_id = codec.frame("PLANT_TICK").frame_id
    decoder.decode(frame_id, _tick_frame(codec, 3))
    with pytest.raises(CounterJumpError) as caught:
        decoder.decode(frame_id, _tick_frame(codec, 3))
    assert "PLANT_TICK" in str(caught.value)
    assert "counter repeated (3)" in str(caught.value)


def test_an_injected_frame_costs_only_itself(codec):
    # Issue 17: the decoder resynchronised on every refused frame, so an injected stale frame also cost the
    # genuine frame after it. The expected counter now stays where the last accepted frame left it.
    decoder = FrameDecoder(codec)
    frame_id = codec.frame("PLANT_TICK").frame_id
    decoder.decode(frame_id, _tick_frame(codec, 3))
    with pytest.raises(CounterJumpError):
        decoder.decode(frame_id, _tick_frame(codec, 7))
    assert decoder.decode(frame_id, _tick_frame(codec, 4)).counter == 4
    assert decoder.decode(frame_id, _tick_frame(codec, 5)).counter == 5


def test_a_restarted_sender_is_taken_up_after_the_resync_frames(codec):
    # A sequence that really jumped (the sender restarted) is accepted once resync_frames frames follow it.
    decoder = FrameDecoder(codec, resync_frames=2)
    frame_id = codec.frame("PLANT_TICK").frame_id
    decoder.decode(frame_id, _tick_frame(codec, 3))
    for counter in (9, 10):
        with pytest.raises(CounterJumpError):
            decoder.decode(frame_id, _tick_frame(codec, counter))
    assert decoder.decode(frame_id, _tick_frame(codec, 11)).counter == 11
    assert decoder.decode(frame_id, _tick_frame(codec, 12)).counter == 12


def test_two_interleaved_senders_keep_raising_errors(codec):
    # A second sender of one identifier never becomes "the" sequence while the genuine one goes on.
    decoder = FrameDecoder(codec)
    frame_id = codec.frame("PLANT_TICK").frame_id
    refused = 0
    for k in range(40):
        for counter in (k % 16, (k + 8) % 16):  # genuine, then the impostor's
            try:
                decoder.decode(frame_id, _tick_frame(codec, counter))
            except CounterJumpError:
                refused += 1
    assert refused == 40  # every impostor frame, none of the genuine ones
    assert decoder.decode(frame_id, _tick_frame(codec, 40 % 16)).counter == 40 % 16


def test_decoder_takes_the_next_frame_after_a_repeat(codec):
    decoder = FrameDecoder(codec)
    frame_id = codec.frame("PLANT_TICK").frame_id
    decoder.decode(frame_id, _tick_frame(codec, 3))
    with pytest.raises(CounterJumpError):
        decoder.decode(frame_id, _tick_frame(codec, 3))
    assert decoder.decode(frame_id, _tick_frame(codec, 4)).counter == 4


def test_counter_wraps_from_15_to_0(codec):
    decoder = FrameDecoder(codec)
    frame_id = codec.frame("PLANT_TICK").frame_id
    counters = [decoder.decode(frame_id, _tick_frame(codec, c % 16)).counter for c in range(13, 21)]
    assert counters == [13, 14, 15, 0, 1, 2, 3, 4]


def test_first_frame_of_each_identifier_is_accepted_with_any_counter(codec):
    decoder = FrameDecoder(codec)
    decoder.decode(codec.frame("PLANT_TICK").frame_id, _tick_frame(codec, 9))
    # Counters are per identifier: another frame's counter 2 is no jump.
    wheel = codec.encode("WMR_DRIVE_CMD", _WHEEL_CMD, 2)
    assert decoder.decode(codec.frame("WMR_DRIVE_CMD").frame_id, wheel).counter == 2


def test_max_counter_delta_3_tolerates_two_lost_frames(codec):
    decoder = FrameDecoder(codec, max_counter_delta=3)
    frame_id = codec.frame("PLANT_TICK").frame_id
    decoder.decode(frame_id, _tick_frame(codec, 14))
    assert decoder.decode(frame_id, _tick_frame(codec, 1)).counter == 1  # 15 and 0 lost, across the wrap
    with pytest.raises(CounterJumpError, match="3 frame"):
        decoder.decode(frame_id, _tick_frame(codec, 5))  # 2, 3, 4 lost: one too many


def test_reset_forgets_the_counters(codec):
    decoder = FrameDecoder(codec)
    frame_id = codec.frame("PLANT_TICK").frame_id
    decoder.decode(frame_id, _tick_frame(codec, 3))
    decoder.reset([frame_id])
    assert decoder.decode(frame_id, _tick_frame(codec, 11)).counter == 11
    decoder.reset()
    assert decoder.decode(frame_id, _tick_frame(codec, 2)).counter == 2


@pytest.mark.parametrize("delta", [0, 16])
def test_max_counter_delta_outside_1_to_15_is_refused(codec, delta):
    with pytest.raises(ValueError, match="max_counter_delta"):
        FrameDecoder(codec, max_counter_delta=delta)


def test_a_frame_refused_by_its_crc_does_not_move_the_counter(codec):
    # Otherwise a corrupted frame would make the next good one look like a jump.
    decoder = FrameDecoder(codec)
    frame_id = codec.frame("PLANT_TICK").frame_id
    decoder.decode(frame_id, _tick_frame(codec, 3))
    corrupted = bytearray(_tick_frame(codec, 4))
    corrupted[3] ^= 0x01
    with pytest.raises(CrcError):
        decoder.decode(frame_id, bytes(corrupted))
    assert decoder.decode(frame_id, _tick_frame(codec, 4)).counter == 4


# --- unknown frames ----------------------------------------------------------------------------------


def test_identifier_not_in_the_dbc_is_an_unknown_frame_error(codec):
    unused = next(i for i in range(0x7FF, 0, -1) if i not in {f.frame_id for f in FRAMES})
    with pytest.raises(UnknownFrameError) as caught:
        codec.decode(unused, bytes(8))
    assert f"0x{unused:03X}" in str(caught.value)
    assert "not in vsbot.dbc" in str(caught.value)


def test_decoder_refuses_an_unknown_identifier_too(codec):
    message = can.Message(arbitration_id=0x7FF, data=bytes(8), is_extended_id=False)
    with pytest.raises(UnknownFrameError, match="0x7FF"):
        FrameDecoder(codec).decode_message(message)


def _message_of_a_known_frame(codec, **flags):
    frame = codec.frame("WMR_DRIVE_CMD")
    return can.Message(arbitration_id=frame.frame_id, data=codec.encode(frame.name, _WHEEL_CMD, 0), **flags)


def test_classic_standard_message_of_a_known_frame_is_accepted(codec):
    # Control for the refusals below: the same bytes and id pass when the frame is classic 2.0A.
    message = _message_of_a_known_frame(codec, is_extended_id=False)
    assert FrameDecoder(codec).decode_message(message).name == "WMR_DRIVE_CMD"


@pytest.mark.parametrize(
    ("flags", "kind"),
    [
        ({"is_extended_id": True}, "an extended identifier"),
        ({"is_extended_id": False, "is_remote_frame": True}, "a remote frame"),
        ({"is_extended_id": False, "is_error_frame": True}, "an error frame"),
        ({"is_extended_id": False, "is_fd": True}, "CAN FD"),
    ],
    ids=["extended", "remote", "error", "fd"],
)
def test_non_classic_message_is_an_unknown_frame_error(codec, flags, kind):
    # An extended 0x084 is a different frame from the standard 0x084, even with identical bytes.
    message = _message_of_a_known_frame(codec, **flags)
    with pytest.raises(UnknownFrameError) as caught:
        FrameDecoder(codec).decode_message(message)
    assert "0x084" in str(caught.value)
    assert kind in str(caught.value)


# --- encoding ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 15.0005, -15.001, 1e9], ids=repr)
def test_encoding_a_non_finite_or_out_of_range_value_is_a_range_error(codec, bad):
    with pytest.raises(RangeError) as caught:
        codec.encode("WMR_DRIVE_CMD", {**_WHEEL_CMD, "TorqueLeft_Nm": bad}, 0)
    assert caught.value.signal == "TorqueLeft_Nm"
    assert "WMR_DRIVE_CMD" in str(caught.value)
    assert "TorqueLeft_Nm" in str(caught.value)
    assert "outside [-15, 15]" in str(caught.value)


def test_encoding_an_undefined_state_is_a_range_error(codec):
    with pytest.raises(RangeError, match="NodeState"):
        codec.encode("HB_CTRL", {"NodeState": 9, "Uptime_s": 0, "ProtocolHash": 0}, 0)


def test_encoding_with_a_missing_signal_is_a_signal_error(codec):
    values = {k: v for k, v in _WHEEL_CMD.items() if k != "TorqueRight_Nm"}
    with pytest.raises(SignalError) as caught:
        codec.encode("WMR_DRIVE_CMD", values, 0)
    assert "WMR_DRIVE_CMD" in str(caught.value)
    assert "TorqueRight_Nm missing" in str(caught.value)


def test_encoding_with_an_unknown_signal_is_a_signal_error(codec):
    with pytest.raises(SignalError) as caught:
        codec.encode("WMR_DRIVE_CMD", {**_WHEEL_CMD, "TorqueMiddle_Nm": 0.0}, 0)
    assert "WMR_DRIVE_CMD" in str(caught.value)
    assert "unknown signal(s) TorqueMiddle_Nm" in str(caught.value)


def test_encoding_with_a_misspelt_signal_is_a_signal_error(codec):
    # Same number of signals, one name wrong: still refused (reported as the one missing).
    values = {"Enable": 1, "Brake": 0, "TorqueLeft_Nm": 0.0, "TorqueRigth_Nm": 0.0, "SampleTick": 0}
    with pytest.raises(SignalError, match="TorqueRight_Nm"):
        codec.encode("WMR_DRIVE_CMD", values, 0)


def test_encoding_the_e2e_signals_yourself_is_a_signal_error(codec):
    # The codec owns the CRC and counter; a caller passing them is confused about who computes them.
    with pytest.raises(SignalError, match="E2E_CRC"):
        codec.encode("WMR_DRIVE_CMD", {**_WHEEL_CMD, "E2E_CRC": 0}, 0)


def test_encoding_an_unknown_frame_is_an_unknown_frame_error(codec):
    with pytest.raises(UnknownFrameError) as caught:
        codec.encode("WMR_WHEEL_CMDX", _WHEEL_CMD, 0)
    assert "WMR_WHEEL_CMDX" in str(caught.value)
    assert "not a frame of vsbot.dbc" in str(caught.value)


def test_looking_up_an_unknown_frame_is_an_unknown_frame_error(codec):
    with pytest.raises(UnknownFrameError, match="NOPE"):
        codec.frame("NOPE")
    with pytest.raises(UnknownFrameError, match="0x7FF"):
        codec.frame(0x7FF)


def test_encoding_errors_are_caught_as_frame_errors(codec):
    # What a sender loop relies on: one except clause for every refusal.
    for name, values in [
        ("WMR_DRIVE_CMD", {**_WHEEL_CMD, "TorqueLeft_Nm": math.nan}),
        ("WMR_DRIVE_CMD", {"Enable": 1}),
        ("NOPE", {}),
    ]:
        with pytest.raises(FrameError):
            codec.encode(name, values, 0)


# --- the stateful encoder's counters -----------------------------------------------------------------


def _counter(data: bytes) -> int:
    return data[1] & 0x0F


def test_encoder_counts_0_to_15_then_wraps_per_frame(codec):
    encoder = FrameEncoder(codec)
    wheel = [_counter(encoder.encode("WMR_DRIVE_CMD", _WHEEL_CMD)) for _ in range(18)]
    assert wheel == [*range(16), 0, 1]
    # Another frame has its own counter, untouched by the first.
    assert _counter(encoder.encode("PLANT_TICK", _TICK_VALUES)) == 0


def test_encoder_honours_an_explicit_counter_and_continues_from_it(codec):
    encoder = FrameEncoder(codec)
    encoder.encode("PLANT_TICK", _TICK_VALUES)
    tick = 1234
    assert _counter(encoder.encode("PLANT_TICK", _TICK_VALUES, counter=tick % 16)) == tick % 16 == 2
    assert _counter(encoder.encode("PLANT_TICK", _TICK_VALUES)) == 3


def test_encoder_reduces_an_explicit_counter_mod_16(codec):
    encoder = FrameEncoder(codec)
    assert _counter(encoder.encode("PLANT_TICK", _TICK_VALUES, counter=47)) == 15
    assert _counter(encoder.encode("PLANT_TICK", _TICK_VALUES)) == 0


def test_encoder_output_passes_the_decoder_frame_after_frame(codec):
    encoder, decoder = FrameEncoder(codec), FrameDecoder(codec)
    for _ in range(40):  # more than two wraps
        message = encoder.message("WMR_DRIVE_CMD", _WHEEL_CMD)
        assert decoder.decode_message(message).values == _WHEEL_CMD


def test_a_refused_encoding_does_not_advance_the_counter(codec):
    encoder = FrameEncoder(codec)
    encoder.encode("WMR_DRIVE_CMD", _WHEEL_CMD)
    with pytest.raises(RangeError):
        encoder.encode("WMR_DRIVE_CMD", {**_WHEEL_CMD, "TorqueLeft_Nm": math.inf})
    assert _counter(encoder.encode("WMR_DRIVE_CMD", _WHEEL_CMD)) == 1
