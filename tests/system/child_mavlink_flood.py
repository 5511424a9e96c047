"""A MAVLink flood for adversarial tests: valid, unsigned MAVLink 2 packets at a fixed rate, over UDP or TCP.

The packets are what makes a vehicle work (requests that are answered, commands that are acknowledged, a
parameter list that restarts), from a ground-station id of its own, one per datagram as ground stations
send them (``per_write`` packets per write with ``--batch``). It runs as its own process, so that its CPU
is not the test's::

    python -m tests.system.child_mavlink_flood udp 127.0.0.1:PORT --rate 10000 --seconds 10
    python -m tests.system.child_mavlink_flood tcp 127.0.0.1:5760 --rate 10000 --seconds 10

``udp`` with a port of 0 after ``--listen PORT`` waits for the vehicle's first packet on PORT (its UDP
output) and floods the address it came from, as QGroundControl answers a vehicle. Prints one JSON line:
packets sent, writes that would block (TCP) and the seconds it ran.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2

FLOOD_SYSID, FLOOD_COMPID = 201, 190
_TICK_S = 0.001


def flood_packets() -> list[bytes]:
    """One of each message the flood cycles through, packed."""
    mav = mavlink2.MAVLink(None, FLOOD_SYSID, FLOOD_COMPID)
    messages = [
        mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0),
        mav.command_long_encode(
            1, 1, mavlink2.MAV_CMD_REQUEST_MESSAGE, 0, mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0
        ),
        mav.param_request_read_encode(1, 1, b"", 0),
        mav.timesync_encode(0, 123456789),
        mav.ping_encode(1, 0, 0, 0),
        mav.mission_request_list_encode(1, 1),
        mav.param_request_list_encode(1, 1),
        mav.command_long_encode(1, 1, mavlink2.MAV_CMD_GET_HOME_POSITION, 0, 0, 0, 0, 0, 0, 0, 0),
    ]
    packets = []
    for msg in messages:
        packets.append(msg.pack(mav))
        mav.seq = (mav.seq + 1) & 0xFF
    return packets


def _wait_vehicle(port: int) -> tuple[str, int]:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", port))
        sock.settimeout(30.0)
        _, addr = sock.recvfrom(65536)
        return addr


def run(transport: str, address: tuple[str, int], rate: float, seconds: float, per_write: int = 1) -> dict:
    """Send ``rate`` packets/s to ``address`` for ``seconds``; returns what was sent."""
    packets = flood_packets()
    writes = [b"".join(packets[(i + j) % len(packets)] for j in range(per_write)) for i in range(len(packets))]
    if transport == "tcp":
        sock = socket.create_connection(address, timeout=5.0)
        sock.setblocking(False)
    else:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setblocking(False)
    sent = blocked = 0
    start = time.perf_counter()
    end = start + seconds
    index = 0
    try:
        while (now := time.perf_counter()) < end:
            due = int((now - start) * rate)
            while sent < due:
                data = writes[index % len(writes)]
                index += 1
                try:
                    if transport == "tcp":
                        if sock.send(data) < len(data):
                            blocked += 1  # the rest of a packet lost: the framer resynchronises
                    else:
                        sock.sendto(data, address)
                except (BlockingIOError, InterruptedError):
                    blocked += 1
                except ConnectionRefusedError:  # ICMP port unreachable from an earlier datagram
                    pass
                sent += per_write
            time.sleep(_TICK_S)
    finally:
        sock.close()
    return {"sent": sent, "blocked_writes": blocked, "seconds": round(time.perf_counter() - start, 3)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("transport", choices=["udp", "tcp"])
    parser.add_argument("address", help="HOST:PORT of the vehicle (udp HOST:0 with --listen: the sender of it)")
    parser.add_argument("--rate", type=float, default=10_000.0, help="packets per second")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--batch", type=int, default=1, help="packets per datagram or TCP write")
    parser.add_argument("--listen", type=int, default=0, help="udp: learn the vehicle's address on this port")
    args = parser.parse_args(argv)
    host, _, port = args.address.rpartition(":")
    address = (host, int(port))
    if args.transport == "udp" and args.listen:
        address = _wait_vehicle(args.listen)
    print(json.dumps(run(args.transport, address, args.rate, args.seconds, args.batch)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
