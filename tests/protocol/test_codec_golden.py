"""Golden vectors, cantools style: exact values -> exact bytes -> exact values.

Each hex literal was computed once with the codec and then checked by hand against the DBC layout
(noted per vector) and against cantools and crccheck, before being frozen here. A change to the
layout, the scaling, the CRC or the counter position changes the bytes and fails these tests.
"""

from __future__ import annotations

import pytest

from protocol.codec import FrameDecoder, FrameEncoder

# name, counter, values, bytes (hex), how the bytes were checked by hand
GOLDEN = [
    pytest.param(
        "WMR_DRIVE_CMD",
        5,
        {"Enable": 1, "Brake": 1, "TorqueLeft_Nm": 1.5, "TorqueRight_Nm": -0.25, "SampleTick": 0x1235},
        # CRC BC | counter 5 + Enable bit 4 + Brake bit 5 = 35 | 1.5/0.0005 = 3000 = 0x0BB8 |
        # -0.25/0.0005 = -500 = 0xFE0C | SampleTick 0x1235 little-endian (its low nibble is the counter)
        "bc35b80b0cfe3512",
        id="WMR_DRIVE_CMD",
    ),
    pytest.param(
        "GYRO",
        10,
        {"GyroValid": 1, "GyroSaturated": 0, "GyroRate_radps": -1.234},
        # CRC 5E | counter A + GyroValid bit 4 = 1A | -1.234/0.001 = -1234 = 0xFB2E
        "5e1a2efb",
        id="GYRO",
    ),
    pytest.param(
        "PLANT_TICK",
        0x12345678 % 16,
        {"Lockstep": 1, "Tick": 0x12345678},
        # CRC BB | counter = tick mod 16 = 8, Lockstep bit 4 -> 18 | tick little-endian 78 56 34 12
        "bb1878563412",
        id="PLANT_TICK",
    ),
    pytest.param(
        "STP_WHEEL_CMD",
        15,
        {"EnableWheels": 1, "Brake": 0, "TorqueFront_Nm": 15.0, "TorqueRear_Nm": -15.0, "SampleTick": 0xBEEF},
        # CRC A2 | counter F + EnableWheels bit 4 = 1F | 30000 = 0x7530 | -30000 = 0x8AD0 | BEEF little-endian
        "a21f3075d08aefbe",
        id="STP_WHEEL_CMD",
    ),
    pytest.param(
        "STP_STRUCT_CMD",
        15,
        {"EnableStruct": 0, "TorqueStruct_Nm": 12.345, "SampleTick": 0xBEEF},
        # CRC 7D | counter F, EnableStruct 0 = 0F | 12.345/0.001 = 12345 = 0x3039 | BEEF little-endian
        "7d0f3930efbe",
        id="STP_STRUCT_CMD",
    ),
    pytest.param(
        "WMR_DRV_STATUS",
        3,
        {
            "DrvState": 1,
            "FaultOverCurrent": 0,
            "FaultOverTemp": 1,
            "FaultUnderVoltage": 0,
            "FaultCmdTimeout": 0,
            "FaultCmdE2E": 1,
            "FaultEncoder": 0,
            "BusVoltage_V": 24.2,
            "DriverTemp_degC": 35,
            "AppliedTorqueLeft_Nm": -2.0,
            "AppliedTorqueRight_Nm": 3.2,
        },
        # CRC 85 | counter 3 + DrvState 1 << 4 = 13 | faults bits 1 and 4 = 12 | 24.2/0.2 = 121 = 79 |
        # 35 + 40 = 75 = 4B | 12-bit fields across bytes 5..7: -250 = 0xF06, 400 = 0x190 -> 06 0F 19.
        # Exercises the offset (-40) and signals that straddle byte boundaries.
        "851312794b060f19",
        id="WMR_DRV_STATUS",
    ),
]


@pytest.mark.parametrize(("name", "counter", "values", "hex_bytes"), GOLDEN)
def test_golden_values_encode_to_the_exact_bytes(codec, name, counter, values, hex_bytes):
    assert codec.encode(name, values, counter).hex() == hex_bytes


@pytest.mark.parametrize(("name", "counter", "values", "hex_bytes"), GOLDEN)
def test_golden_bytes_decode_to_the_exact_values(codec, name, counter, values, hex_bytes):
    frame = codec.frame(name)
    decoded = codec.decode(frame.frame_id, bytes.fromhex(hex_bytes))
    assert decoded.name == name
    assert decoded.frame_id == frame.frame_id
    assert decoded.counter == counter
    assert set(decoded.values) == set(values)
    for signal, expected in values.items():
        spec = frame.signal(signal)
        if spec.is_identity:
            # Flags, states and counts come back as the exact integers.
            assert decoded.values[signal] == expected
            assert isinstance(decoded.values[signal], int)
        else:
            # raw * scale is not always the shortest float (24.2 comes back as 24.200000000000003).
            assert decoded.values[signal] == pytest.approx(expected, rel=0, abs=1e-9)


@pytest.mark.parametrize(("name", "counter", "values", "hex_bytes"), GOLDEN)
def test_golden_bytes_agree_with_cantools(db, name, counter, values, hex_bytes):
    data = bytes.fromhex(hex_bytes)
    assert db.encode_message(name, {**values, "E2E_CRC": data[0], "E2E_Counter": counter}, strict=True) == data


def test_golden_frame_through_the_stateful_encoder_and_decoder(codec):
    # The PerTick path: the encoder is given tick % 16, the python-can message carries the 11-bit id.
    message = FrameEncoder(codec).message("PLANT_TICK", {"Lockstep": 1, "Tick": 0x12345678}, counter=0x12345678)
    assert message.arbitration_id == 0x120
    assert not message.is_extended_id
    assert bytes(message.data).hex() == "bb1878563412"
    decoded = FrameDecoder(codec).decode_message(message)
    assert decoded.values == {"Lockstep": 1, "Tick": 0x12345678}
    assert decoded.counter == 8
