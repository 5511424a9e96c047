"""Development-time: how long writing a long run's ``telemetry.rrd`` takes, its size and the memory it needs.

    .venv/bin/python tools/time_rrd_write.py --vehicle stepper --ticks 300000   # 5 min of stepper telemetry
    .venv/bin/python tools/time_rrd_write.py --vehicle wmr --ticks 240000       # 4 min of a wmr circling

stepper: a short lockstep run's StepperTelemetry records, renumbered tick by tick and repeated to ``--ticks``,
spooled as the stepper firmware spools them (vsbot.frame_spool.RowSpool), then written as the firmware writes
its run folder's recording at the stop (vsbot.commands.stepper._telemetry_rows into write_stepper_rrd).
wmr: a telemetry array of a robot circling 5 m at 0.3 m/s (the path keeps adding points), written as
``vsbot up`` writes it (groundstation.rerun_view.write_run_rrd). Prints one JSON object: seconds, microseconds
a tick, the file's size, and the process's peak resident memory before and after writing. To compare two
checkouts, run it in each with ``PYTHONPATH=CHECKOUT``.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: KiB


def stepper_rows_source(ticks: int):
    from firmware.stepper_node import StepperFirmwareNode
    from plant_sim.stepper_plant import StepperPlant, StepperPlantConfig
    from vsbot.commands.stepper import _telemetry_record, _telemetry_rows
    from vsbot.frame_spool import RowSpool
    from vsbot.wmr_lockstep import run_lockstep

    plant, node = StepperPlant(StepperPlantConfig(seed=0)), StepperFirmwareNode()
    run_lockstep(plant, node, 2000, record_frames=False)
    records = list(node.telemetry)
    spool = RowSpool(_telemetry_record, len(records[0]))
    for tick in range(ticks):
        spool.append(records[tick % len(records)]._replace(tick=tick))
    return lambda: _telemetry_rows(spool)


def wmr_array(ticks: int) -> np.ndarray:
    from vsbot.wmr_records import TELEMETRY_COLUMNS

    array = np.zeros((ticks, len(TELEMETRY_COLUMNS)))
    col = {name: i for i, name in enumerate(TELEMETRY_COLUMNS)}
    t_s = np.arange(ticks) * 0.001
    array[:, col["tick"]] = np.arange(ticks)
    for x, y in (("x_m", "y_m"), ("x_r_m", "y_r_m")):
        array[:, col[x]], array[:, col[y]] = 5.0 * np.cos(0.06 * t_s), 5.0 * np.sin(0.06 * t_s)
    return array


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--vehicle", choices=("stepper", "wmr"), required=True)
    parser.add_argument("--ticks", type=int, default=60_000, help="run length in 1 kHz ticks (default 60,000: 1 min)")
    args = parser.parse_args()
    from groundstation.rerun_view import write_run_rrd, write_stepper_rrd
    from vsbot.wmr_records import TELEMETRY_COLUMNS

    if args.vehicle == "stepper":
        rows = stepper_rows_source(args.ticks)
        write = lambda path: write_stepper_rrd(path, rows())  # noqa: E731
    else:
        array = wmr_array(args.ticks)
        write = lambda path: write_run_rrd(path, array, TELEMETRY_COLUMNS, 0.001, "timing")  # noqa: E731
    before_mb = _peak_mb()
    with tempfile.TemporaryDirectory(prefix="vsbot-rrd-") as tmp:
        path = Path(tmp) / "telemetry.rrd"
        start = time.perf_counter()
        write(path)
        wall_s = time.perf_counter() - start
        size_mb = path.stat().st_size / 1e6
    sys.stdout.write(json.dumps({
        "vehicle": args.vehicle, "ticks": args.ticks, "write_s": round(wall_s, 2),
        "us_per_tick": round(1e6 * wall_s / args.ticks, 1), "rrd_mb": round(size_mb, 1),
        "peak_rss_before_mb": round(before_mb), "peak_rss_after_mb": round(_peak_mb()),
    }) + "\n")  # fmt: skip


if __name__ == "__main__":
    main()
