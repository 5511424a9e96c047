"""A vsbot-zenoh bus in a child process, driven by the integration tests.

Usage: ``python child_bus.py ROLE ENDPOINT CHANNEL [ARG]``. Every line on stdout is one JSON object;
the first is ``{"ready": true, "role": "listening"|"connected"}`` once the bus is open.

Roles:
- ``exchange N``: wait for a peer, then send N PLANT_TICK frames (Tick = 0..N-1) while a thread
  receives the peer's; report whether exactly 0..N-1 arrived in order. Stays on the bus until stdin
  closes, so the peer's frames and its own are never cut off by this process leaving.
- ``stream TAG``: send one frame every 5 ms, id 0x301, data = TAG (1 byte) + a counter (uint32 LE),
  until killed. It does not wait for peers: frames sent while nobody listens are simply gone.
"""

from __future__ import annotations

import json
import struct
import sys
import threading
import time

import can

from protocol.codec import Codec, FrameEncoder

STREAM_ID = 0x301
RECEIVE_TIMEOUT_S = 25.0


def emit(obj: dict) -> None:
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def receive_ticks(bus: can.BusABC, count: int, out: dict) -> None:
    codec = Codec()
    tick_id = codec.frame("PLANT_TICK").frame_id
    ticks: list[int] = []
    deadline = time.monotonic() + RECEIVE_TIMEOUT_S
    while len(ticks) < count and time.monotonic() < deadline:
        message = bus.recv(1.0)
        if message is None or message.arbitration_id != tick_id:
            continue
        ticks.append(codec.decode(tick_id, bytes(message.data)).values["Tick"])
    out["ticks"] = ticks


def role_exchange(bus: can.BusABC, count: int) -> None:
    encoder = FrameEncoder()
    frames = [encoder.message("PLANT_TICK", {"Lockstep": 1, "Tick": tick}) for tick in range(count)]
    if not bus.wait_for_peers(10.0):
        raise SystemExit("no peer within 10 s")
    result: dict = {}
    receiver = threading.Thread(target=receive_ticks, args=(bus, count, result), daemon=True)
    receiver.start()
    start = time.monotonic()
    for frame in frames:
        bus.send(frame)
    send_s = time.monotonic() - start
    receiver.join(RECEIVE_TIMEOUT_S + 5.0)
    ticks = result.get("ticks", [])
    emit(
        {
            "sent": count,
            "send_s": send_s,
            "received": len(ticks),
            "exact": ticks == list(range(count)),
            "first_bad": next((i for i, t in enumerate(ticks) if t != i), None),
        }
    )
    sys.stdin.read()  # until the test closes our stdin


def role_stream(bus: can.BusABC, tag: int) -> None:
    counter = 0
    while True:
        bus.send(can.Message(arbitration_id=STREAM_ID, data=struct.pack("<BI", tag, counter), is_extended_id=False))
        counter += 1
        time.sleep(0.005)


def main(argv: list[str]) -> None:
    role, endpoint, channel = argv[0], argv[1], argv[2]
    arg = int(argv[3]) if len(argv) > 3 else 0
    bus = can.Bus(interface="vsbot-zenoh", channel=channel, endpoint=endpoint)
    try:
        emit({"ready": True, "role": bus.session_info.role})
        if role == "exchange":
            role_exchange(bus, arg)
        elif role == "stream":
            role_stream(bus, arg)
        else:
            raise SystemExit(f"unknown role {role!r}")
    finally:
        bus.shutdown()


if __name__ == "__main__":
    main(sys.argv[1:])
