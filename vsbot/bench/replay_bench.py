"""``vsbot bench replay``: how fast ``vsbot replay`` goes through a recorded log, in frames per second.

The log is the paper scenario (case no_disturbance, the whole run) recorded in one process in lockstep
into a temporary run folder, as ``vsbot paper`` records it. Each repeat loads the run folder (reading the
BLF with python-can's reader, checking the manifest) and replays it into a fresh firmware, comparing every
frame. ``replay_frames_per_s`` is the log's frames over that whole wall time, median over the repeats;
``read_frames_per_s`` and ``compare_frames_per_s`` split it into reading and replaying.

Profile (cProfile, on the development machine): about three quarters of the time is the firmware's own work
per tick (decoding the tick's three frames, the control step, encoding the command; ~50 us a tick), a fifth
is python-can's BLF parsing; the comparison itself is a bytes comparison per firmware frame.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from vsbot import replay, run_folder, wmr_cases, wmr_run

TARGET_FRAMES_PER_S = 50_000


def record_paper_run(run_dir: Path, ticks: int | None = None) -> int:
    """The paper scenario in lockstep, written as a run folder; returns the ticks run."""
    case = wmr_cases.case("no_disturbance")
    run = wmr_run.run_inprocess(case, "paper", ticks=ticks)
    run_folder.write_firmware_records(run_dir, case, "paper", [], run.log, mavlink=False, params=None)
    run_folder.write_manifest(run_dir, vehicle="wmr", scenario="paper", case=case.name, result="ok")
    return run.ticks


def run_replay_bench(
    repeat: int = 5, ticks: int | None = None, progress: Callable[[str], None] = lambda _step: None
) -> dict:
    with tempfile.TemporaryDirectory(prefix="vsbot-bench-replay-") as tmp:
        run_dir = Path(tmp)
        progress("recording the paper scenario in lockstep")
        ticks_run = record_paper_run(run_dir, ticks)
        totals, reads, compares = [], [], []
        frames = compared = replayed_ticks = 0
        for index in range(repeat):
            progress(f"replay {index + 1}/{repeat}")
            start = time.perf_counter()
            recording = replay.load_recording(run_dir)
            loaded = time.perf_counter()
            report = replay.replay(recording)
            end = time.perf_counter()
            if not report.ok:  # a benchmark of a replay that fails would measure the wrong thing
                raise RuntimeError("the benchmark's own recording did not replay: " + replay.format_report(report)[0])
            frames, compared, replayed_ticks = report.frames, report.frames_compared, report.ticks
            totals.append(end - start)
            reads.append(loaded - start)
            compares.append(end - loaded)
        log_bytes = run_folder.find_can_log(run_dir).stat().st_size
    wall_s = statistics.median(totals)
    return {
        "replay_frames_per_s": frames / wall_s,
        "read_frames_per_s": frames / statistics.median(reads),
        "compare_frames_per_s": frames / statistics.median(compares),
        "ticks_per_s": replayed_ticks / wall_s,
        "frames": frames,
        "frames_compared": compared,
        "ticks": replayed_ticks,
        "wall_s": wall_s,
        "target_frames_per_s": TARGET_FRAMES_PER_S,
        "meets_target": frames / wall_s >= TARGET_FRAMES_PER_S,
        "log_format": "blf",
        "log_bytes": log_bytes,
        "scenario": "paper",
        "case": "no_disturbance",
        "sim_s": ticks_run * wmr_cases.PERIOD_S,
        "repeat": repeat,
        "statistic": "median over repeats",
        "runs": {"wall_s": totals, "read_s": reads, "replay_s": compares},
    }
