"""One side of a bus benchmark, run as its own process by ``vsbot bench bus``.

Usage: ``python -m vsbot.bench.bus_peer ROLE BUS_JSON [COUNT]`` where BUS_JSON holds the keyword
arguments of ``can.Bus`` (interface, channel, endpoint...). Every line on stdout is one JSON object;
the first is ``{"ready": true}`` once the bus is open.

Roles:
- ``send N``: N PLANT_TICK frames, Tick = 0..N-1, as fast as the bus takes them.
- ``count N``: receive until N frames arrived (or 10 s of silence); report rate, loss and order.
- ``pong``: answer every PLANT_TICK with one WMR_DRIVE_CMD whose counter is the tick mod 16.
- ``ping N``: N ticks of 3 frames out (WMR_WHEEL_ENC, GYRO, PLANT_TICK) and 1 back; report the
  round trip times. The frames are the wmr's own, encoded from the DBC before the clock starts.
"""

from __future__ import annotations

import json
import sys
import time

import can

from protocol.codec import Codec, FrameEncoder

IDLE_TIMEOUT_S = 10.0
WARMUP_ROUNDS = 200


def _emit(obj: dict) -> None:
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def _wait_for_peers(bus: can.BusABC) -> None:
    wait = getattr(bus, "wait_for_peers", None)
    if wait is not None and not wait(10.0):
        raise SystemExit("no peer subscribed within 10 s")


def _tick_frames(count: int) -> list[can.Message]:
    encoder = FrameEncoder()
    return [encoder.message("PLANT_TICK", {"Lockstep": 1, "Tick": tick}) for tick in range(count)]


def role_send(bus: can.BusABC, count: int) -> None:
    frames = _tick_frames(count)
    _wait_for_peers(bus)
    start = time.perf_counter()
    for frame in frames:
        bus.send(frame)
    elapsed = time.perf_counter() - start
    _emit({"sent": count, "send_s": elapsed})
    # Let zenoh drain its queues before the session closes.
    time.sleep(0.5)


def role_count(bus: can.BusABC, count: int) -> None:
    codec = Codec()
    tick_id = codec.frame("PLANT_TICK").frame_id
    received: list[bytes] = []
    first = last = 0.0
    while len(received) < count:
        message = bus.recv(IDLE_TIMEOUT_S)
        if message is None:
            break
        if message.arbitration_id != tick_id:
            continue
        last = time.perf_counter()
        if not received:
            first = last
        received.append(bytes(message.data))
    ticks = [codec.decode(tick_id, data).values["Tick"] for data in received]
    in_order = ticks == sorted(ticks) and len(set(ticks)) == len(ticks)
    span = last - first
    _emit(
        {
            "received": len(ticks),
            "lost": count - len(ticks),
            "in_order": in_order,
            "first_to_last_s": span,
            "frames_per_s": (len(ticks) - 1) / span if span > 0 else 0.0,
        }
    )


def role_pong(bus: can.BusABC) -> None:
    codec = Codec()
    encoder = FrameEncoder(codec)
    tick_id = codec.frame("PLANT_TICK").frame_id
    stop_id = codec.frame("HB_SIM").frame_id
    command = {"Enable": 1, "Brake": 0, "TorqueLeft_Nm": 0.25, "TorqueRight_Nm": -0.25}
    # Pre-encode the 16 possible replies: the benchmark measures the bus, not the codec.
    replies = [encoder.message("WMR_DRIVE_CMD", {**command, "SampleTick": c}, counter=c) for c in range(16)]
    while True:
        message = bus.recv(IDLE_TIMEOUT_S)
        if message is None or message.arbitration_id == stop_id:
            return
        if message.arbitration_id == tick_id:
            bus.send(replies[message.data[1] & 0x0F])


def role_ping(bus: can.BusABC, rounds: int) -> None:
    codec = Codec()
    encoder = FrameEncoder(codec)
    command_id = codec.frame("WMR_DRIVE_CMD").frame_id
    total = WARMUP_ROUNDS + rounds
    ticks = []
    for tick in range(total):
        ticks.append(
            (
                encoder.message(
                    "WMR_WHEEL_ENC", {"EncLeft_cnt": tick & 0xFFFF, "EncRight_cnt": tick & 0xFFFF}, counter=tick
                ),
                encoder.message("GYRO", {"GyroValid": 1, "GyroSaturated": 0, "GyroRate_radps": 0.01}, counter=tick),
                encoder.message("PLANT_TICK", {"Lockstep": 1, "Tick": tick}, counter=tick),
            )
        )
    stop = encoder.message("HB_SIM", {"NodeState": 3, "Uptime_s": 0, "ProtocolHash": 0, "Period_us": 1000})
    _wait_for_peers(bus)
    rtt_ns: list[int] = []
    lost = 0
    start = 0.0
    for tick, frames in enumerate(ticks):
        if tick == WARMUP_ROUNDS:
            start = time.perf_counter()
        sent_ns = time.perf_counter_ns()
        for frame in frames:
            bus.send(frame)
        while True:
            reply = bus.recv(2.0)
            if reply is None:
                lost += 1
                break
            if reply.arbitration_id == command_id and (reply.data[1] & 0x0F) == tick % 16:
                if tick >= WARMUP_ROUNDS:
                    rtt_ns.append(time.perf_counter_ns() - sent_ns)
                break
    elapsed = time.perf_counter() - start
    bus.send(stop)
    time.sleep(0.2)
    _emit({"rounds": rounds, "lost": lost, "elapsed_s": elapsed, "rtt_ns": rtt_ns})


def main(argv: list[str]) -> None:
    role, bus_kwargs = argv[0], json.loads(argv[1])
    count = int(argv[2]) if len(argv) > 2 else 0
    bus = can.Bus(**bus_kwargs)
    try:
        _emit({"ready": True})
        if role == "send":
            role_send(bus, count)
        elif role == "count":
            role_count(bus, count)
        elif role == "pong":
            role_pong(bus)
        elif role == "ping":
            role_ping(bus, count)
        else:
            raise SystemExit(f"unknown role {role!r}")
    finally:
        bus.shutdown()


if __name__ == "__main__":
    main(sys.argv[1:])
