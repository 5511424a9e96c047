"""E2E CRC-8/SAE-J1850: the catalogue check value, an independent implementation, and the data ID."""

from __future__ import annotations

import pytest
from crccheck.crc import Crc8SaeJ1850
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.e2e import (
    CRC8_INIT,
    CRC8_POLY,
    CRC8_XOROUT,
    CRC_NAMESPACE,
    crc8_sae_j1850,
    frame_crc,
    frame_crc_expression,
)

from .helpers import FRAMES

_IDS = st.integers(min_value=0, max_value=0x7FF)
_PAYLOADS = st.binary(min_size=1, max_size=8)


def test_check_value_of_the_crc_catalogue():
    # "123456789" -> 0x4B is the CRC-8/SAE-J1850 check value in the reveng catalogue and AUTOSAR.
    assert crc8_sae_j1850(b"123456789") == 0x4B


def test_parameters_are_sae_j1850():
    assert (CRC8_POLY, CRC8_INIT, CRC8_XOROUT) == (0x1D, 0xFF, 0xFF)


def test_crc_of_empty_data_is_init_xor_xorout():
    assert crc8_sae_j1850(b"") == CRC8_INIT ^ CRC8_XOROUT


def test_crc_accepts_bytearray():
    assert crc8_sae_j1850(bytearray(b"123456789")) == 0x4B


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=64))
def test_crc_agrees_with_crccheck(data):
    # crccheck is an independent implementation (a cantools dependency), not the same table code.
    assert crc8_sae_j1850(data) == Crc8SaeJ1850.calc(data)


@settings(max_examples=300, deadline=None)
@given(_IDS, _PAYLOADS)
def test_frame_crc_is_over_the_data_id_then_bytes_1_onwards(frame_id, data):
    data_id = bytes([frame_id & 0xFF, frame_id >> 8])  # low byte first
    assert frame_crc(frame_id, data) == crc8_sae_j1850(data_id + data[1:])
    assert frame_crc(frame_id, data) == Crc8SaeJ1850.calc(data_id + data[1:])


@settings(max_examples=200, deadline=None)
@given(_IDS, _PAYLOADS, st.integers(min_value=0, max_value=255))
def test_frame_crc_ignores_byte_0_where_the_crc_itself_goes(frame_id, data, crc_byte):
    assert frame_crc(frame_id, bytes([crc_byte]) + data[1:]) == frame_crc(frame_id, data)


@settings(max_examples=300, deadline=None)
@given(_IDS, st.integers(min_value=0, max_value=10), _PAYLOADS)
def test_frame_crc_changes_when_one_identifier_bit_changes(frame_id, bit, data):
    # A CRC detects every single-bit error, so a payload received under an identifier one bit off fails.
    assert frame_crc(frame_id ^ (1 << bit), data) != frame_crc(frame_id, data)


# An XOR that changes only the low byte (1..0xFF) or only the high byte (1..7 for 11-bit ids) of the data ID.
_ONE_BYTE_DIFFERENCES = st.one_of(st.integers(1, 0xFF), st.integers(1, 0x07).map(lambda d: d << 8))


@settings(max_examples=300, deadline=None)
@given(_IDS, _ONE_BYTE_DIFFERENCES, _PAYLOADS)
def test_frame_crc_changes_when_one_data_id_byte_changes(frame_id, difference, data):
    # The CRC is affine, so a collision depends only on the XOR of the two data IDs; one differing byte
    # is a polynomial of degree < 8 times x^0 or x^8, never a multiple of x^8+x^4+x^3+x^2+1.
    assert frame_crc(frame_id ^ difference, data) != frame_crc(frame_id, data)


@pytest.mark.parametrize("frame", FRAMES, ids=lambda f: f.name)
def test_frame_crc_differs_under_every_other_dbc_identifier(frame):
    # 2048 identifiers share 256 CRC values (8 ids per value: e.g. 0x080 and 0x103 collide), so the
    # data ID only separates the identifiers the DBC actually uses if they were chosen apart. This
    # guards that choice for every pair; the collision does not depend on the data.
    data = bytes(frame.dlc)
    mine = frame_crc(frame.frame_id, data)
    for other in FRAMES:
        if other.frame_id != frame.frame_id:
            assert frame_crc(other.frame_id, data) != mine, other.name


def test_frame_crc_of_a_known_frame():
    # WMR_WHEEL_CMD (0x080) data ID is 80 00; computed independently with crccheck.
    data = bytes.fromhex("0015b80b0cfe")
    assert frame_crc(0x080, data) == Crc8SaeJ1850.calc(bytes.fromhex("8000") + data[1:]) == 0x72


def test_identifiers_sharing_a_crc_exist_outside_the_dbc():
    # Documents the limit the previous test works around: an 8-bit CRC cannot separate all 11-bit ids.
    data = bytes(6)
    assert frame_crc(0x080, data) == frame_crc(0x103, data)


@settings(max_examples=300, deadline=None)
@given(st.integers(min_value=0, max_value=0xFFFF), _PAYLOADS)
def test_frame_crc_expression_is_frame_crc(frame_id, data):
    # The codec's generated functions compute the CRC with this expression, over the frame as one integer.
    expression = frame_crc_expression(frame_id, len(data), "word")
    computed = eval(expression, dict(CRC_NAMESPACE), {"word": int.from_bytes(data, "little")})
    assert computed == frame_crc(frame_id, data)
