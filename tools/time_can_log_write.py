"""Time how long a process takes to write its BLF CAN log when it stops: vsbot's bulk writer against python-can's
BLFWriter a frame at a time, on the same spooled frames, and check the two files are the same bytes.

Usage: ``.venv/bin/python tools/time_can_log_write.py [FRAMES]`` (default 1,000,000; ~10 s). Prints one JSON
object: frames, the seconds and microseconds a frame of each writer, their ratio, and whether the files match.
docs/performance.md's long-run figures come from this.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import can

from vsbot.frame_spool import FrameSpool
from vsbot.run_folder import write_can_log


def main(frames: int) -> dict:
    spool = FrameSpool()
    for i in range(frames):  # a firmware's mix: a few identifiers, 6-byte payloads, 2 received for 1 sent
        spool.add(1.78e9 + i * 0.0002, 0x100 + i % 5, bytes([i % 256] * 6), bool(i % 3))
    with tempfile.TemporaryDirectory(prefix="vsbot-time-can-log-") as tmp:
        bulk_path, frame_path = Path(tmp) / "bulk.blf", Path(tmp) / "frame_by_frame.blf"
        start = time.perf_counter()
        write_can_log(bulk_path, spool)
        bulk_s = time.perf_counter() - start
        start = time.perf_counter()
        with can.BLFWriter(frame_path) as writer:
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
        frame_s = time.perf_counter() - start
        same = bulk_path.read_bytes() == frame_path.read_bytes()
    spool.close()
    return {
        "frames": frames,
        "bulk_s": bulk_s,
        "bulk_us_per_frame": bulk_s / frames * 1e6,
        "frame_by_frame_s": frame_s,
        "frame_by_frame_us_per_frame": frame_s / frames * 1e6,
        "ratio": frame_s / bulk_s,
        "same_bytes": same,
    }


if __name__ == "__main__":
    sys.stdout.write(json.dumps(main(int(sys.argv[1]) if len(sys.argv) > 1 else 1_000_000), indent=1) + "\n")
