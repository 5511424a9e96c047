"""``vsbot bench loop``: how fast the wmr's lockstep loop runs, in one process and as two processes.

- ``rtf_inprocess``: simulated seconds per wall second of the paper scenario (no_disturbance), plant and
  firmware in one process over python-can's virtual bus, as ``vsbot paper`` runs them.
- ``rtf_two_process``: the same as two OS processes (``vsbot plant`` and ``vsbot firmware``) over the
  default bus, each on its own zenoh endpoint on a free loopback port.
- ``control_step_p50_us`` / ``p99_us``: the firmware's control step alone (estimator, reference, VSC),
  timed by the firmware's shell around the pure core, over the in-process runs.

Each figure is the median over ``repeat`` runs.
"""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from vsbot import wmr_cases, wmr_run
from vsbot.bench.bus_bench import free_port
from vsbot.wmr_lockstep import run_lockstep


def run_loop_bench(repeat: int = 3, progress: Callable[[str], None] = lambda _step: None) -> dict:
    case = wmr_cases.case("no_disturbance")
    inprocess, two_process, p50, p99 = [], [], [], []
    for run in range(repeat):
        progress(f"run {run + 1}/{repeat}: one process")
        plant, firmware = wmr_run.make_plant(case), wmr_run.make_firmware(case)
        ticks = wmr_run.run_ticks(case)
        start = time.perf_counter()
        run_lockstep(plant, firmware, ticks, record_frames=False)
        wall = time.perf_counter() - start
        inprocess.append(ticks * wmr_cases.PERIOD_S / wall)
        steps = sorted(firmware.step_ns)
        p50.append(steps[len(steps) // 2] / 1000.0)
        p99.append(steps[round(0.99 * (len(steps) - 1))] / 1000.0)
        progress(f"run {run + 1}/{repeat}: two processes")
        with tempfile.TemporaryDirectory(prefix="vsbot-bench-loop-") as tmp:
            result = wmr_run.run_processes(
                case, Path(tmp), bus=f"zenoh:tcp/127.0.0.1:{free_port()}", channel="bench-loop"
            )
            loop_wall_s = json.loads((Path(tmp) / "plant.json").read_text())["loop_wall_s"]
        two_process.append(result.ticks * wmr_cases.PERIOD_S / loop_wall_s)
    return {
        "rtf_inprocess": statistics.median(inprocess),
        "rtf_two_process": statistics.median(two_process),
        "control_step_p50_us": statistics.median(p50),
        "control_step_p99_us": statistics.median(p99),
        "scenario": "paper",
        "case": case.name,
        "sim_s": wmr_run.run_ticks(case) * wmr_cases.PERIOD_S,
        "repeat": repeat,
        "statistic": "median over repeats",
        "runs": {"rtf_inprocess": inprocess, "rtf_two_process": two_process},
        "two_process_note": "wall time of the plant's loop, tick 0 to the end (process start-up excluded)",
    }
