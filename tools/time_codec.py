"""Time the codec per frame: building a frame's message (FrameEncoder.message) and receiving one
(FrameDecoder.decode_message, every E2E check), for the wmr's frames, in microseconds.

Usage: ``.venv/bin/python tools/time_codec.py [RUNS]`` (default 7 runs of 4,800 calls each; a few seconds).
Prints one JSON object: per frame, the median and the fastest run of each. To compare two versions, run it
in each checkout alternately (``PYTHONPATH=CHECKOUT``): the machine is shared, single runs mislead.
docs/performance.md's per-frame codec figures come from this.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from collections.abc import Callable

from protocol.codec import Codec, FrameDecoder, FrameEncoder

CALLS = 4800  # a multiple of 16: each run starts where the last left the rolling counter
# a frame of each kind the wmr's loop sends, with values inside the DBC's ranges
FRAMES = {
    "WMR_WHEEL_ENC": {"EncLeft_cnt": 12345, "EncRight_cnt": 54321},
    "GYRO": {"GyroValid": 1, "GyroSaturated": 0, "GyroRate_radps": 0.123456},
    "PLANT_TICK": {"Lockstep": 1, "Tick": 123456},
    "WMR_DRIVE_CMD": {"Enable": 1, "Brake": 0, "TorqueRight_Nm": 1.2345678, "TorqueLeft_Nm": -0.98765, "SampleTick": 1},
    "HB_CTRL": {"NodeState": 1, "Uptime_s": 12, "ProtocolHash": 0xBEEF},
    "WMR_DRV_STATUS": {
        "DrvState": 1, "FaultOverCurrent": 0, "FaultOverTemp": 0, "FaultUnderVoltage": 0, "FaultCmdTimeout": 0,
        "FaultCmdE2E": 0, "FaultEncoder": 0, "BusVoltage_V": 24.0, "DriverTemp_degC": 35,
        "AppliedTorqueLeft_Nm": 1.6, "AppliedTorqueRight_Nm": -0.8,
    },
}  # fmt: skip


def _per_call_us(call: Callable[[int], object], runs: int) -> dict[str, float]:
    times = []
    for _ in range(runs):
        start = time.perf_counter_ns()
        for i in range(CALLS):
            call(i)
        times.append((time.perf_counter_ns() - start) / CALLS / 1000.0)
    return {"median_us": statistics.median(times), "min_us": min(times)}


def main(runs: int) -> dict:
    codec = Codec()
    result = {}
    for name, values in FRAMES.items():
        result[name] = _time_frame(codec, name, values, runs)
    return result


def _time_frame(codec: Codec, name: str, values: dict, runs: int) -> dict:
    encoder, decoder = FrameEncoder(codec), FrameDecoder(codec)
    messages = [encoder.message(name, values, counter=i) for i in range(16)]  # counters in order
    return {
        "message": _per_call_us(lambda i: encoder.message(name, values, counter=i), runs),
        "decode_message": _per_call_us(lambda i: decoder.decode_message(messages[i % 16]), runs),
    }


if __name__ == "__main__":
    sys.stdout.write(json.dumps(main(int(sys.argv[1]) if len(sys.argv) > 1 else 7), indent=1) + "\n")
