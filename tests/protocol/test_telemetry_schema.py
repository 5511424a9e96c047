"""The telemetry schema: golden bytes, round trips, refusals, and the tables that mirror firmware constants."""

from __future__ import annotations

import math
import struct

import pytest

from firmware.core.wmr_controller import WmrMode
from firmware.core.wmr_model import NominalWmr
from protocol import telemetry as tm


def test_header_and_torques_golden_bytes():
    payload = tm.encode("torques", 0x01020304, (1.5, -0.25), period_us=1000, boot_id=0xA0B0C0D0)
    assert payload == bytes.fromhex("01 03 e803 d0c0b0a0 04030201") + struct.pack("<2f", 1.5, -0.25)
    sample = tm.decode(payload)
    assert sample == tm.TelemetrySample("torques", 0x01020304, 1000, 0xA0B0C0D0, {"tau_r_nm": 1.5, "tau_l_nm": -0.25})
    assert sample.sim_time_s == pytest.approx(0x01020304 * 1e-3)


@pytest.mark.parametrize("spec", tm.STREAMS, ids=lambda s: s.name)
def test_every_stream_round_trips(spec):
    values = tuple(range(1, len(spec.fields) + 1))
    sample = tm.decode(tm.encode(spec.name, 7, values, period_us=1000, boot_id=1))
    assert sample.stream == spec.name and sample.tick == 7
    assert [sample.values[f] for f in spec.fields] == pytest.approx(values)
    assert len(tm.encode(spec.name, 7, values, period_us=1000, boot_id=1)) == 12 + struct.calcsize(spec.body)


def test_stream_ids_and_names_are_unique_and_leave_the_stepper_range_free():
    ids = [s.stream_id for s in tm.STREAMS]
    assert len(set(ids)) == len(ids) and all(1 <= i < 32 for i in ids)
    assert len({s.name for s in tm.STREAMS}) == len(ids)


def test_unknown_version_stream_and_bad_length_are_refused_with_reasons():
    good = tm.encode("torques", 1, (0.0, 0.0), period_us=1000, boot_id=1)
    with pytest.raises(tm.SchemaVersionError, match="schema version 9; this vsbot reads version 1"):
        tm.decode(bytes([9]) + good[1:])
    with pytest.raises(tm.TelemetryError, match="stream id 99"):
        tm.decode(good[:1] + bytes([99]) + good[2:])
    with pytest.raises(tm.TelemetryError, match="expected 20"):
        tm.decode(good + b"\0")
    with pytest.raises(tm.TelemetryError, match="shorter than its 12-byte header"):
        tm.decode(good[:5])


def test_keys():
    assert tm.stream_key("wmr-1", "pose") == "vsbot/wmr-1/telemetry/pose"
    assert tm.robot_key("wmr-1") == "vsbot/wmr-1/telemetry/*"
    assert tm.robot_of_key("vsbot/stepper-2/telemetry/bus") == "stepper-2"
    assert tm.robot_of_key("vsbot/can/vsbot/x") is None
    with pytest.raises(ValueError, match="robot id"):
        tm.robot_key("wmr/1")


def test_tables_mirror_the_firmware():
    assert {m.value: m.name for m in WmrMode} == tm.CONTROLLER_STATES
    assert math.isclose(tm.WMR_BODY_DIAMETER_M, NominalWmr().D)
