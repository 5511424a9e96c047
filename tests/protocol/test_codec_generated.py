"""The generated functions against the generic loops they unroll: same bytes, same values, same errors.

protocol/codec.py generates, per frame, an encoder, a message builder and a decoder from the DBC's records,
and falls back to the generic loops (``Codec._encode_generic``, ``Codec._decode_generic``) for whatever the
generated code does not build itself. The generic loops are the code as it was before, so the results must
be identical to theirs bit for bit (floats by their bits, ints as ints), and every refusal must raise the
same error type with the same message, through every public entry point.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.codec import Codec, DecodedFrame, FrameDecoder, FrameEncoder, FrameSpec
from protocol.e2e import frame_crc
from protocol.errors import FrameError, UnknownFrameError
from protocol.wire_message import WireMessage

from .helpers import FRAMES, LIVE_FRAMES, values_at

frame_param = pytest.mark.parametrize("frame", LIVE_FRAMES, ids=lambda f: f.name)


def _exact(value):
    """A value as compared here: its type, and a float by its bits (-0.0 differs from 0.0)."""
    return (type(value), value.hex() if isinstance(value, float) else value)


def _outcome(call, *args, **kwargs):
    """What a call did: ("ok", its result made comparable) or ("raised", the error's type, message, attributes)."""
    try:
        result = call(*args, **kwargs)
    except Exception as error:  # every outcome is compared, the errors' too
        attributes = {k: v for k, v in vars(error).items() if k != "__notes__"}
        return ("raised", type(error), str(error), attributes)
    if isinstance(result, DecodedFrame):
        values = [(name, _exact(value)) for name, value in result.values.items()]
        return ("ok", type(result), result.name, result.frame_id, values, _exact(result.counter))
    if isinstance(result, WireMessage):
        return ("ok", bytes(result.data), result.arbitration_id, result.dlc)
    return ("ok", type(result), result)


def _encode_outcomes(codec: Codec, frame: FrameSpec, values, counter) -> list:
    generic = _outcome(codec._encode_generic, frame.name, values, counter)
    assert generic[0] == "raised" or isinstance(generic[2], bytes)
    as_message = generic if generic[0] == "raised" else ("ok", generic[2], frame.frame_id, frame.dlc)
    return [
        (_outcome(codec.encode, frame.name, values, counter), generic),
        (_outcome(FrameEncoder(codec).encode, frame.name, values, counter=counter), generic),
        (_outcome(FrameEncoder(codec).message, frame.name, values, counter=counter), as_message),
    ]


def _assert_encodes_as_the_generic_code(codec: Codec, frame: FrameSpec, values, counter) -> None:
    for fast, generic in _encode_outcomes(codec, frame, values, counter):
        assert fast == generic


def _assert_decodes_as_the_generic_code(codec: Codec, frame_id: int, data) -> None:
    generic = _outcome(codec._decode_generic, frame_id, data)
    assert _outcome(codec.decode, frame_id, data) == generic
    assert _outcome(FrameDecoder(codec).decode, frame_id, data) == generic
    message = WireMessage.classic(frame_id, data)
    assert _outcome(FrameDecoder(codec).decode_message, message) == generic


def _value_strategy(frame: FrameSpec) -> st.SearchStrategy[dict]:
    """Values in range and, often, out of it: the bounds, the floats next to them, NaN, the infinities, -0.0."""
    strategies = {}
    for s in frame.payload:
        edges = [
            s.minimum,
            s.maximum,
            math.nextafter(s.minimum, -math.inf),
            math.nextafter(s.maximum, math.inf),
            -0.0,
            math.nan,
            math.inf,
            -math.inf,
        ]
        inside = st.floats(s.minimum, s.maximum, allow_nan=False)
        if s.is_identity:
            inside = st.one_of(inside, st.integers(math.ceil(s.minimum), math.floor(s.maximum)))
        near = st.integers(math.floor(s.minimum) - 3, math.ceil(s.maximum) + 3)
        strategies[s.name] = st.one_of(inside, inside, inside, st.sampled_from(edges), near)
    return st.fixed_dictionaries(strategies)


_COUNTER_ARGS = st.one_of(st.integers(0, 15), st.integers(-40, 100))


@frame_param
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_encoding_matches_the_generic_code_for_any_values(codec, frame, data):
    values = data.draw(_value_strategy(frame), label="values")
    counter = data.draw(_COUNTER_ARGS, label="counter")
    _assert_encodes_as_the_generic_code(codec, frame, values, counter)


@frame_param
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_decoding_matches_the_generic_code_for_any_payload(codec, frame, data):
    # Random bytes, given a valid CRC most of the time so that the signals' range checks are reached.
    payload = bytearray(data.draw(st.binary(min_size=frame.dlc, max_size=frame.dlc), label="payload"))
    if data.draw(st.booleans(), label="valid CRC") or data.draw(st.booleans()):
        payload[0] = frame_crc(frame.frame_id, payload)
    _assert_decodes_as_the_generic_code(codec, frame.frame_id, bytes(payload))
    _assert_decodes_as_the_generic_code(codec, frame.frame_id, payload)


@frame_param
def test_every_encoding_refusal_raises_what_the_generic_code_raises(codec, frame):
    valid = values_at(frame, "mid")
    cases = [
        {},
        {**valid, "NotASignal": 0},
        {**valid, "E2E_CRC": 0},
        {**valid, "E2E_Counter": 0},
    ]
    for s in frame.payload:
        others = {k: v for k, v in valid.items() if k != s.name}
        cases += [
            others,  # missing
            {**others, s.name + "x": valid[s.name]},  # misspelt: same number of signals
            {**others, "Unknown": 0},  # missing with an unknown one given
        ]
        bad_values = [math.nan, math.inf, -math.inf, math.nextafter(s.maximum, math.inf), s.maximum + 1]
        bad_values += [math.nextafter(s.minimum, -math.inf), s.minimum - 1, "1", None]
        cases += [{**valid, s.name: bad} for bad in bad_values]
    for values in cases:
        for fast, generic in _encode_outcomes(codec, frame, values, 3):
            assert fast == generic, values
            assert fast[0] == "raised", values
    # Fewer signals than the frame has, one of them out of range: the first refusal in the DBC's order wins.
    first, *_ = frame.payload
    values = {first.name: math.nan}
    _assert_encodes_as_the_generic_code(codec, frame, values, 3)


@frame_param
def test_every_decoding_refusal_raises_what_the_generic_code_raises(codec, frame):
    valid = codec.encode(frame.name, values_at(frame, "mid"), 5)
    cases = [b"", valid[:-1], valid + b"\x00", bytes([valid[0] ^ 1]) + valid[1:]]
    for s in frame.payload:
        word = int.from_bytes(valid, "little")
        for raw in range((1 << s.length) - 1, -1, -1) if s.length <= 8 else (0, 1 << (s.length - 1)):
            mask = ((1 << s.length) - 1) << s.start
            forged = bytearray(((word & ~mask) | (raw << s.start)).to_bytes(frame.dlc, "little"))
            forged[0] = frame_crc(frame.frame_id, forged)
            cases.append(bytes(forged))
    for data in cases:
        _assert_decodes_as_the_generic_code(codec, frame.frame_id, data)


def test_unknown_frames_raise_as_before(codec):
    for call, args, message in [
        (codec.encode, ("NOPE", {}, 0), "'NOPE': not a frame of vsbot.dbc"),
        (FrameEncoder(codec).encode, ("NOPE", {}), "'NOPE': not a frame of vsbot.dbc"),
        (FrameEncoder(codec).message, ("NOPE", {}), "'NOPE': not a frame of vsbot.dbc"),
        (codec.decode, (0x7FF, bytes(8)), "0x7FF: identifier not in vsbot.dbc"),
        (FrameDecoder(codec).decode, (0x7FF, bytes(8)), "0x7FF: identifier not in vsbot.dbc"),
    ]:
        with pytest.raises(UnknownFrameError) as caught:
            call(*args)
        assert str(caught.value) == message


def test_the_generated_code_builds_valid_frames_without_the_generic_code(monkeypatch):
    # Guards the speed-up itself: were the generated code wrong for a valid frame in a way that raises, it would
    # silently fall back to the generic code and every other test would still pass.
    def refuse(*args):
        raise AssertionError("the generic code was called")

    monkeypatch.setattr(Codec, "_encode_generic", refuse)
    monkeypatch.setattr(Codec, "_decode_generic", refuse)
    codec = Codec()
    for frame in LIVE_FRAMES:
        for which in ("min", "mid", "max"):
            values = values_at(frame, which)
            data = codec.encode(frame.name, values, 9)
            message = FrameEncoder(codec).message(frame.name, values, counter=9)
            assert bytes(message.data) == data
            assert codec.decode(frame.frame_id, data).counter == 9
            assert FrameDecoder(codec).decode_message(message).values.keys() == values.keys()
        # An identity signal given an integral float takes the round() branch, still without the generic code.
        codec.encode(frame.name, {k: float(v) for k, v in values_at(frame, "mid").items()}, 9)
    # A refusal does go to the generic code, which raises the error.
    with pytest.raises(AssertionError, match="generic"):
        codec.encode("WMR_DRIVE_CMD", {"Enable": 1}, 0)
    with pytest.raises(AssertionError, match="generic"):
        codec.decode(codec.frame("WMR_DRIVE_CMD").frame_id, b"")


def test_generated_messages_are_what_wire_message_classic_builds(codec):
    for frame in LIVE_FRAMES:
        message = FrameEncoder(codec).message(frame.name, values_at(frame, "mid"), counter=4)
        reference = WireMessage.classic(frame.frame_id, codec.encode(frame.name, values_at(frame, "mid"), 4))
        assert type(message) is WireMessage
        assert message.equals(reference, timestamp_delta=0.0, check_channel=True, check_direction=True)
        assert isinstance(message.data, bytearray)


def test_every_frame_has_its_generated_functions(codec):
    assert set(codec._encoders) == set(codec._messages) == {f.name for f in FRAMES}
    assert set(codec._decoders) == {f.frame_id for f in FRAMES}
    # The generated source names no identifier or bit offset the DBC did not give it: it is built at run time
    # from the records, for any DBC of the same E2E layout.
    for frame in FRAMES:
        assert f"def decode_{frame.name}(data):" in codec._sources[frame.name]


def test_refusals_are_still_frame_errors(codec):
    with pytest.raises(FrameError):
        codec.encode("WMR_DRIVE_CMD", {"Enable": 1, "TorqueLeft_Nm": math.nan, "TorqueRight_Nm": 0.0}, 0)
    with pytest.raises(FrameError):
        codec.decode(codec.frame("GYRO").frame_id, bytes(4))


@pytest.mark.parametrize("frame", [f for f in FRAMES if f.retired], ids=lambda f: f.name)
def test_a_retired_frame_decodes_for_old_logs_but_is_never_sent(codec, frame):
    data = codec.encode(frame.name, values_at(frame, "mid"), 2)
    assert codec.decode(frame.frame_id, data).name == frame.name
    for send in (FrameEncoder(codec).encode, FrameEncoder(codec).message):
        with pytest.raises(UnknownFrameError, match="retired"):
            send(frame.name, values_at(frame, "mid"))
