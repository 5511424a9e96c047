"""Time how long a process takes to write its BLF CAN log when it stops (vsbot.run_folder.write_can_log on a
spool of frames), against python-can's BLFWriter fed a new can.Message a frame, and check the files match.

Usage: ``.venv/bin/python tools/time_can_log_write.py [FRAMES [REPEATS]]`` (default 1,000,000 frames, 5
repeats). Prints one JSON object: frames, repeats, python-can's version, each writer's median seconds and
microseconds a frame, their ratio, and whether the files are the same bytes. The README's and
docs/performance.md's recording figures come from this.
"""

from __future__ import annotations

import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import can

from vsbot.frame_spool import FrameSpool
from vsbot.run_folder import write_can_log


def _frame_by_frame(path: Path, spool: FrameSpool) -> None:
    with can.BLFWriter(path) as writer:
        for f in spool.logged_frames():
            message = can.Message(
                timestamp=f.timestamp_s,
                arbitration_id=f.arbitration_id,
                is_extended_id=False,
                data=f.data,
                is_rx=f.is_rx,
                channel="vsbot",
            )
            writer.on_message_received(message)


def _median_s(write, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        write()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main(frames: int, repeats: int) -> dict:
    spool = FrameSpool()
    for i in range(frames):  # a firmware's mix: a few identifiers, 6-byte payloads, 2 received for 1 sent
        spool.add(1.78e9 + i * 0.0002, 0x100 + i % 5, bytes([i % 256] * 6), bool(i % 3))
    with tempfile.TemporaryDirectory(prefix="vsbot-time-can-log-") as tmp:
        log_path, frame_path = Path(tmp) / "can.blf", Path(tmp) / "frame_by_frame.blf"
        log_s = _median_s(lambda: write_can_log(log_path, spool), repeats)
        frame_s = _median_s(lambda: _frame_by_frame(frame_path, spool), repeats)
        same = log_path.read_bytes() == frame_path.read_bytes()
    spool.close()
    return {
        "frames": frames,
        "repeats": repeats,
        "python_can": can.__version__,
        "write_can_log_median_s": log_s,
        "write_can_log_us_per_frame": log_s / frames * 1e6,
        "new_message_a_frame_median_s": frame_s,
        "new_message_a_frame_us_per_frame": frame_s / frames * 1e6,
        "ratio": frame_s / log_s,
        "same_bytes": same,
    }


if __name__ == "__main__":
    frames = int(sys.argv[1]) if len(sys.argv) > 1 else 1_000_000
    repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 5
    sys.stdout.write(json.dumps(main(frames, repeats), indent=1) + "\n")
