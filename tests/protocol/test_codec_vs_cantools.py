"""The compiled codec against cantools, bit for bit: same bytes, same decoded values.

The codec re-implements packing for speed (see protocol/codec.py); cantools is the reference
implementation of the DBC semantics, so any raw value the DBC admits must pack and unpack identically.
The codec's hot path is code generated per frame, reached through Codec.encode/decode and through
FrameEncoder/FrameDecoder: the tests at the end go through each of those entry points.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.codec import E2E_SIGNALS, DecodedFrame, FrameDecoder, FrameEncoder, FrameSpec

from .helpers import LIVE_FRAMES, physical, values_at

frame_param = pytest.mark.parametrize("frame", LIVE_FRAMES, ids=lambda f: f.name)
_COUNTERS = st.integers(min_value=0, max_value=15)


def _raw_values(frame: FrameSpec) -> st.SearchStrategy[dict[str, int]]:
    """Raw integers inside each payload signal's DBC range, with the bounds drawn often."""
    return st.fixed_dictionaries(
        {
            s.name: st.one_of(st.sampled_from([s.raw_min, s.raw_max]), st.integers(s.raw_min, s.raw_max))
            for s in frame.payload
        }
    )


def _assert_same_value(spec, ours, expected):
    if spec.is_identity:
        assert ours == expected, spec.name
        assert isinstance(ours, int), spec.name
    else:
        # Both compute raw * scale + offset; allow float noise far below one LSB.
        assert math.isclose(ours, expected, rel_tol=1e-12, abs_tol=1e-9 * abs(spec.scale)), spec.name


@frame_param
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_encode_matches_cantools_bit_for_bit(codec, db, frame, data):
    raws = data.draw(_raw_values(frame), label="raw")
    counter = data.draw(_COUNTERS, label="counter")
    values = {name: physical(frame.signal(name), raw) for name, raw in raws.items()}

    ours = codec.encode(frame.name, values, counter)

    # cantools gets the E2E signals from our bytes: the CRC is ours to compute, the layout is not.
    reference = db.encode_message(frame.name, {**values, "E2E_CRC": ours[0], "E2E_Counter": counter}, strict=True)
    assert ours == reference
    assert len(ours) == frame.dlc


@frame_param
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_decode_matches_cantools(codec, db, frame, data):
    raws = data.draw(_raw_values(frame), label="raw")
    counter = data.draw(_COUNTERS, label="counter")
    values = {name: physical(frame.signal(name), raw) for name, raw in raws.items()}
    encoded = codec.encode(frame.name, values, counter)

    ours = codec.decode(frame.frame_id, encoded)
    reference = db.decode_message(frame.frame_id, encoded, decode_choices=False)

    assert ours.counter == counter == reference["E2E_Counter"]
    assert set(ours.values) == set(reference) - set(E2E_SIGNALS)
    for spec in frame.payload:
        _assert_same_value(spec, ours.values[spec.name], reference[spec.name])
        _assert_same_value(spec, ours.values[spec.name], values[spec.name])


@frame_param
@pytest.mark.parametrize("extreme", ["min", "max"])
def test_extremes_round_trip_exactly(codec, db, frame, extreme):
    # The DBC bounds are where scaling and sign extension break first (-32768, 0xFFFFFFFF, 12-bit fields).
    # The DBC's own [minimum, maximum] as written, not values rebuilt from raw: that is what callers pass.
    bounds = {s.name: s.minimum if extreme == "min" else s.maximum for s in frame.payload}
    values = {s.name: int(bounds[s.name]) if s.is_identity else bounds[s.name] for s in frame.payload}
    encoded = codec.encode(frame.name, values, 7)
    decoded = codec.decode(frame.frame_id, encoded)
    for spec in frame.payload:
        if spec.is_identity:
            assert decoded.values[spec.name] == values[spec.name], spec.name
        else:
            assert abs(decoded.values[spec.name] - values[spec.name]) <= abs(spec.scale) / 2, spec.name
    reference = db.encode_message(frame.name, {**values, "E2E_CRC": encoded[0], "E2E_Counter": 7}, strict=True)
    assert encoded == reference


@frame_param
@pytest.mark.parametrize("counter", [0, 1, 14, 15])
def test_counter_lands_in_the_low_nibble_of_byte_1(codec, frame, counter):
    encoded = codec.encode(frame.name, values_at(frame, "mid"), counter)
    assert encoded[1] & 0x0F == counter
    assert codec.decode(frame.frame_id, encoded).counter == counter


# --- the generated functions (protocol/codec.py builds one encoder, one message builder and one decoder per
# frame from the DBC's records): every entry point that reaches them, against cantools. -----------------------


def _physical_values(frame: FrameSpec) -> st.SearchStrategy[dict[str, float | int]]:
    """Any value the DBC admits, not only those on the raw grid: floats between the steps, so the generated
    code's rounding is exercised, and integral floats for identity signals (which take the round() branch)."""
    strategies = {}
    for s in frame.payload:
        if s.is_identity:
            ints = st.integers(math.ceil(s.minimum), math.floor(s.maximum))
            strategies[s.name] = st.one_of(ints, ints.map(float))
        else:
            strategies[s.name] = st.one_of(
                st.sampled_from([s.minimum, s.maximum]),
                st.floats(s.minimum, s.maximum, allow_nan=False, allow_infinity=False),
            )
    return st.fixed_dictionaries(strategies)


@frame_param
@settings(max_examples=80, deadline=None)
@given(data=st.data())
def test_any_admitted_value_encodes_as_cantools_does_through_every_entry_point(codec, db, frame, data):
    values = data.draw(_physical_values(frame), label="values")
    counter = data.draw(_COUNTERS, label="counter")

    encoded = codec.encode(frame.name, values, counter)
    message = FrameEncoder(codec).message(frame.name, values, counter=counter)
    via_encoder = FrameEncoder(codec).encode(frame.name, values, counter=counter)

    reference = db.encode_message(frame.name, {**values, "E2E_CRC": encoded[0], "E2E_Counter": counter}, strict=True)
    assert encoded == via_encoder == bytes(message.data) == reference
    assert message.arbitration_id == frame.frame_id and message.dlc == frame.dlc


@frame_param
@settings(max_examples=80, deadline=None)
@given(data=st.data())
def test_any_valid_frame_decodes_as_cantools_does_through_every_entry_point(codec, db, frame, data):
    raws = data.draw(_raw_values(frame), label="raw")
    counter = data.draw(_COUNTERS, label="counter")
    message = FrameEncoder(codec).message(
        frame.name, {name: physical(frame.signal(name), raw) for name, raw in raws.items()}, counter=counter
    )
    reference = db.decode_message(frame.frame_id, bytes(message.data), decode_choices=False)

    for decoded in (
        codec.decode(frame.frame_id, bytes(message.data)),
        codec.decode(frame.frame_id, message.data),  # a bytearray, as python-can's messages carry
        FrameDecoder(codec).decode(frame.frame_id, bytes(message.data)),
        FrameDecoder(codec).decode_message(message),
    ):
        assert isinstance(decoded, DecodedFrame)
        assert (decoded.name, decoded.frame_id, decoded.counter) == (frame.name, frame.frame_id, counter)
        assert list(decoded.values) == [s.name for s in frame.payload]  # the DBC's order, as before
        for spec in frame.payload:
            _assert_same_value(spec, decoded.values[spec.name], reference[spec.name])
