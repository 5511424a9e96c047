"""What a MAVLink flood costs the firmware process: the link's I/O thread per datagram, and the control thread's
wake-up delay (the GIL it waits for), with no flood and with one.

Usage: ``.venv/bin/python tools/time_mavlink_intake.py [RATE] [SECONDS] [--tcp] [--switch=S]`` (default
10,000 packets/s for 5 s over UDP; ``--switch``: sys.setswitchinterval). A
:class:`~firmware.common.mavlink.link.MavlinkLink` runs in this process; the flood
(``tests/system/child_mavlink_flood.py``) comes from a child process. A stand-in control thread sleeps to
each 1 ms tick, takes what ``receive`` hands out and records how late it woke. Prints one JSON object:
datagrams or packets sent, what the link counted, the I/O thread's CPU time per packet sent [µs], and
the stand-in's wake-up delay p50/p99/max [µs], without and with the flood. The machine is shared: compare
versions by running each a few times alternately (``PYTHONPATH=CHECKOUT``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from firmware.common.mavlink.link import LinkConfig, MavlinkLink, UdpTarget  # noqa: E402


def _thread_cpu_s(native_id: int) -> float:
    fields = Path(f"/proc/self/task/{native_id}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


def _control_thread(link: MavlinkLink, seconds: float, delays_us: list[float]) -> None:
    start = time.perf_counter()
    tick = 0
    while (now := time.perf_counter()) < start + seconds:
        tick += 1
        due = start + tick * 0.001
        if due > now:
            time.sleep(due - now)
        delays_us.append((time.perf_counter() - due) * 1e6)
        link.receive()


def _quantiles(values: list[float]) -> dict[str, float]:
    ordered = sorted(values)
    pick = lambda q: round(ordered[min(len(ordered) - 1, int(q * len(ordered)))], 1)  # noqa: E731
    return {"p50_us": pick(0.5), "p99_us": pick(0.99), "max_us": round(ordered[-1], 1)}


def phase(rate: float, seconds: float, tcp: bool) -> dict:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        target_port = probe.getsockname()[1]
    link = MavlinkLink(LinkConfig(tcp_port=0, udp_targets=(UdpTarget("127.0.0.1", target_port, 0),))).start()
    try:
        io_thread = next(t for t in threading.enumerate() if t.name == "mavlink-io")
        port = link.tcp_address[1] if tcp else link.udp_address(0)[1]
        address = f"127.0.0.1:{port}"
        flood = None
        if rate > 0:
            command = [sys.executable, "-m", "tests.system.child_mavlink_flood", "tcp" if tcp else "udp", address]
            command += ["--rate", str(rate), "--seconds", str(seconds)]
            flood = subprocess.Popen(command, cwd=REPO, stdout=subprocess.PIPE, text=True)
            time.sleep(0.3)  # the child's interpreter starts
        cpu_before = _thread_cpu_s(io_thread.native_id)
        delays: list[float] = []
        _control_thread(link, seconds, delays)
        cpu_s = _thread_cpu_s(io_thread.native_id) - cpu_before
        sent = json.loads(flood.communicate(timeout=seconds + 30)[0])["sent"] if flood else 0
        return {
            "rate": rate,
            "sent": sent,
            "io_thread_cpu_s": round(cpu_s, 3),
            "io_thread_us_per_packet": round(cpu_s / sent * 1e6, 2) if sent else None,
            "control_wakeup": _quantiles(delays),
            "link": dataclasses.asdict(link.stats),
        }
    finally:
        link.close()


def main(argv: list[str]) -> dict:
    tcp = "--tcp" in argv
    for arg in argv:
        if arg.startswith("--switch="):  # sys.setswitchinterval for this process
            sys.setswitchinterval(float(arg.split("=", 1)[1]))
    numbers = [float(a) for a in argv if not a.startswith("--")]
    rate = numbers[0] if numbers else 10_000.0
    seconds = numbers[1] if len(numbers) > 1 else 5.0
    return {
        "transport": "tcp" if tcp else "udp",
        "switch_interval_s": sys.getswitchinterval(),
        "quiet": phase(0, seconds, tcp),
        "flood": phase(rate, seconds, tcp),
    }


if __name__ == "__main__":
    sys.stdout.write(json.dumps(main(sys.argv[1:]), indent=1) + "\n")
