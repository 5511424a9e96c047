"""``vsbot bench bus``: the default bus between two processes, against python-can-remote in the same run.

Measured, each ``repeat`` times and reported as medians:

- one-way: one process sends PLANT_TICK frames as fast as the bus takes them, another receives;
  frames per second from the first to the last frame received, with loss and order checked.
- ping-pong: the wmr's tick, 3 frames out (encoders, gyro, tick) and 1 command back; round trips
  per second and the round-trip time's p50 and p99.
- the same ping-pong through python-can-remote (``python -m can_remote -i virtual`` on 127.0.0.1),
  the peer the issue names, and the ratio of the two round-trip rates.

Each bench gets its own zenoh endpoint on a free loopback port, so a vsbot stack running on the
default endpoint neither disturbs the figures nor sees the bench frames.
"""

from __future__ import annotations

import json
import socket
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from contextlib import ExitStack

PEER = [sys.executable, "-m", "vsbot.bench.bus_peer"]
CHILD_TIMEOUT_S = 120.0


class BenchError(RuntimeError):
    """A benchmark process failed; the message says which and why."""


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _spawn(stack: ExitStack, args: list[str]) -> subprocess.Popen:
    process = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def _stop() -> None:
        if process.poll() is None:
            process.kill()
        process.wait()
        for stream in (process.stdout, process.stderr):
            if stream:
                stream.close()

    stack.callback(_stop)
    return process


def _read_json(process: subprocess.Popen, what: str) -> dict:
    line = process.stdout.readline() if process.stdout else ""
    if not line:
        process.wait(timeout=CHILD_TIMEOUT_S)
        error = process.stderr.read().strip().splitlines() if process.stderr else []
        raise BenchError(f"{what} exited without a result: {error[-1] if error else 'no output'}")
    return json.loads(line)


def _peer(stack: ExitStack, role: str, bus_kwargs: dict, count: int | None = None) -> subprocess.Popen:
    args = [*PEER, role, json.dumps(bus_kwargs)] + ([str(count)] if count is not None else [])
    process = _spawn(stack, args)
    if not _read_json(process, f"{role} process").get("ready"):
        raise BenchError(f"{role} process did not report ready")
    return process


def oneway(bus_kwargs: dict, frames: int) -> dict:
    """Frames per second from one process to another; loss and order reported too."""
    with ExitStack() as stack:
        receiver = _peer(stack, "count", bus_kwargs, frames)
        sender = _peer(stack, "send", bus_kwargs, frames)
        sent = _read_json(sender, "sender")
        result = _read_json(receiver, "receiver")
        return {**result, "send_s": sent["send_s"]}


def pingpong(bus_kwargs: dict, rounds: int) -> dict:
    """Round trips of 3 frames out and 1 back; rate and latency percentiles."""
    with ExitStack() as stack:
        _peer(stack, "pong", bus_kwargs)
        pinger = _peer(stack, "ping", bus_kwargs, rounds)
        result = _read_json(pinger, "ping process")
    rtt_us = sorted(ns / 1000.0 for ns in result.pop("rtt_ns"))
    if not rtt_us:
        raise BenchError("ping-pong: no round trip completed")
    return {
        **result,
        "per_s": len(rtt_us) / result["elapsed_s"],
        "p50_us": _percentile(rtt_us, 50),
        "p99_us": _percentile(rtt_us, 99),
    }


def _percentile(sorted_values: list[float], percent: float) -> float:
    index = min(len(sorted_values) - 1, max(0, round(percent / 100.0 * (len(sorted_values) - 1))))
    return sorted_values[index]


def _wait_for_port(port: int, process: subprocess.Popen, timeout_s: float = 15.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise BenchError(f"python-can-remote server exited with code {process.returncode}")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.05)
    raise BenchError(f"python-can-remote server did not listen on 127.0.0.1:{port} within {timeout_s:.0f} s")


def run_bus_bench(
    frames: int = 100_000,
    rounds: int = 3_000,
    repeat: int = 3,
    progress: Callable[[str], None] = lambda _step: None,
) -> dict:
    """Run the whole benchmark; the dict is what ``vsbot bench bus --json`` prints."""
    zenoh_bus = {
        "interface": "vsbot-zenoh",
        "channel": "bench",
        "endpoint": f"tcp/127.0.0.1:{free_port()}",
    }
    oneway_runs, ping_runs, peer_runs = [], [], []
    with ExitStack() as stack:
        port = free_port()
        server = _spawn(
            stack, [sys.executable, "-m", "can_remote", "-i", "virtual", "-H", "127.0.0.1", "-p", str(port), "-v"]
        )
        _wait_for_port(port, server)
        remote_bus = {"interface": "remote", "channel": f"ws://127.0.0.1:{port}/"}
        for run in range(repeat):
            progress(f"run {run + 1}/{repeat}: one-way {frames} frames")
            oneway_runs.append(oneway(zenoh_bus, frames))
            progress(f"run {run + 1}/{repeat}: ping-pong {rounds} ticks over vsbot-zenoh")
            ping_runs.append(pingpong(zenoh_bus, rounds))
            progress(f"run {run + 1}/{repeat}: ping-pong {rounds} ticks over python-can-remote")
            peer_runs.append(pingpong(remote_bus, rounds))

    def median(runs: list[dict], key: str) -> float:
        return statistics.median(r[key] for r in runs)

    pingpong_per_s = median(ping_runs, "per_s")
    peer_per_s = median(peer_runs, "per_s")
    return {
        "oneway_frames_per_s": median(oneway_runs, "frames_per_s"),
        "oneway_lost": sum(r["lost"] for r in oneway_runs),
        "oneway_in_order": all(r["in_order"] for r in oneway_runs),
        "pingpong_per_s": pingpong_per_s,
        "pingpong_p50_us": median(ping_runs, "p50_us"),
        "pingpong_p99_us": median(ping_runs, "p99_us"),
        "peer": "python-can-remote 'python -m can_remote -i virtual' on 127.0.0.1",
        "peer_pingpong_per_s": peer_per_s,
        "peer_pingpong_p50_us": median(peer_runs, "p50_us"),
        "peer_pingpong_p99_us": median(peer_runs, "p99_us"),
        "ratio_vs_peer": pingpong_per_s / peer_per_s,
        "frames": frames,
        "rounds": rounds,
        "repeat": repeat,
        "statistic": "median over repeats",
        "runs": {"oneway": oneway_runs, "pingpong": ping_runs, "peer_pingpong": peer_runs},
    }
