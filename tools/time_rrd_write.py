"""Development-time: how long writing a long run's ``telemetry.rrd`` takes, its size and the memory it needs.

    .venv/bin/python tools/time_rrd_write.py --vehicle stepper --ticks 300000   # 5 min of stepper telemetry
    .venv/bin/python tools/time_rrd_write.py --vehicle wmr --ticks 240000       # 4 min of a wmr circling

stepper: a short lockstep run's StepperTelemetry records, renumbered tick by tick and repeated to ``--ticks``,
spooled as the stepper firmware spools them (vsbot.frame_spool.RowSpool), then written as the firmware writes
its run folder's recording at the stop (vsbot.stepper_records.telemetry_rows into write_stepper_rrd).
wmr: a telemetry array of a robot circling 5 m at 0.3 m/s (the path keeps adding points), written with
groundstation.rerun_view.write_run_rrd. Prints one JSON object: seconds, microseconds a tick, the file's size,
and the process's peak resident memory before and after writing. To compare two checkouts, run it in each
with ``PYTHONPATH=CHECKOUT``.

``--vehicle wmr --records blocks|whole``: what ``vsbot up`` does with a stopped run's folder, from a
truth.npz and telemetry.npz of the circling robot written first (a block at a time): the tracking metrics
and telemetry.rrd from the files read a block of rows at a time (``blocks``, vsbot.wmr_summary's
summarize_records), or from the arrays loaded whole (``whole``, as it did before). Adds ``metrics_s``.

    .venv/bin/python tools/time_rrd_write.py --vehicle wmr --ticks 1200000 --records blocks   # 20 min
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
    from firmware.stepper.node import StepperFirmwareNode
    from plant_sim.stepper.plant import StepperPlant, StepperPlantConfig
    from vsbot.frame_spool import RowSpool
    from vsbot.lockstep import run_lockstep
    from vsbot.stepper_records import telemetry_record as _telemetry_record
    from vsbot.stepper_records import telemetry_rows as _telemetry_rows

    plant, node = StepperPlant(StepperPlantConfig(seed=0)), StepperFirmwareNode()
    run_lockstep(plant, node, 2000, record_frames=False)
    records = list(node.telemetry)
    spool = RowSpool(_telemetry_record, len(records[0]))
    for tick in range(ticks):
        spool.append(records[tick % len(records)]._replace(tick=tick))
    return lambda: _telemetry_rows(spool)


def wmr_array(ticks: int, first: int = 0) -> np.ndarray:
    """Telemetry rows of ticks first .. first + ticks - 1."""
    from vsbot.wmr_records import TELEMETRY_COLUMNS

    array = np.zeros((ticks, len(TELEMETRY_COLUMNS)))
    col = {name: i for i, name in enumerate(TELEMETRY_COLUMNS)}
    tick = np.arange(first, first + ticks)
    t_s = tick * 0.001
    array[:, col["tick"]] = tick
    for x, y in (("x_m", "y_m"), ("x_r_m", "y_r_m")):
        array[:, col[x]], array[:, col[y]] = 5.0 * np.cos(0.06 * t_s), 5.0 * np.sin(0.06 * t_s)
    array[:, col["theta_r_rad"]] = array[:, col["theta_rad"]] = 0.06 * t_s + np.pi / 2
    return array


def wmr_truth(ticks: int, first: int = 0) -> np.ndarray:
    """The plant's rows for the same ticks: the robot 0.1 mm outside the reference circle."""
    from vsbot.wmr_records import TRUTH_COLUMNS

    tel = wmr_array(ticks, first)
    array = np.zeros((ticks, len(TRUTH_COLUMNS)))
    array[:, 0] = tel[:, 0]
    t_s = tel[:, 0] * 0.001
    array[:, 1], array[:, 2] = 5.0001 * np.cos(0.06 * t_s), 5.0001 * np.sin(0.06 * t_s)
    array[:, 3] = 0.06 * t_s + np.pi / 2
    return array


def write_wmr_records(folder: Path, ticks: int) -> None:
    from vsbot import npz_stream
    from vsbot.wmr_records import TELEMETRY_COLUMNS, TRUTH_COLUMNS

    block = npz_stream.ROWS_AT_A_TIME
    for name, rows, columns in (("truth", wmr_truth, TRUTH_COLUMNS), ("telemetry", wmr_array, TELEMETRY_COLUMNS)):

        def chunks(rows=rows):
            return (rows(min(block, ticks - first), first) for first in range(0, ticks, block))

        streamed = npz_stream.Streamed(np.dtype("<f8"), (ticks, len(columns)), chunks)
        npz_stream.write_npz(folder / f"{name}.npz", {"data": streamed, "columns": np.array(columns)})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--vehicle", choices=("stepper", "wmr"), required=True)
    parser.add_argument("--ticks", type=int, default=60_000, help="run length in 1 kHz ticks (default 60,000: 1 min)")
    parser.add_argument("--records", choices=("blocks", "whole"), help="wmr: from a run folder's records files")
    args = parser.parse_args()
    from groundstation.rerun_view import write_run_rrd, write_stepper_rrd
    from vsbot import wmr_records
    from vsbot.wmr_records import TELEMETRY_COLUMNS

    with tempfile.TemporaryDirectory(prefix="vsbot-rrd-") as tmp:
        folder = Path(tmp)
        path = folder / "telemetry.rrd"
        truth_path, telemetry_path = folder / "truth.npz", folder / "telemetry.npz"
        metrics_s = None
        if args.vehicle == "stepper":
            rows = stepper_rows_source(args.ticks)
            write = lambda: write_stepper_rrd(path, rows())  # noqa: E731
        elif args.records is None:
            array = wmr_array(args.ticks)
            write = lambda: write_run_rrd(path, array, TELEMETRY_COLUMNS, 0.001, "timing")  # noqa: E731
        else:
            write_wmr_records(folder, args.ticks)
        before_mb = _peak_mb()
        start = time.perf_counter()
        if args.records == "blocks":
            wmr_records.metrics_of_files(truth_path, telemetry_path)
            metrics_s = time.perf_counter() - start
            write_run_rrd(path, wmr_records.read_blocks(telemetry_path), TELEMETRY_COLUMNS, 0.001, "timing")
        elif args.records == "whole":
            telemetry = wmr_records.load(telemetry_path)
            wmr_records.metrics(wmr_records.load(truth_path), telemetry)
            metrics_s = time.perf_counter() - start
            write_run_rrd(path, telemetry, TELEMETRY_COLUMNS, 0.001, "timing")
        else:
            write()
        wall_s = time.perf_counter() - start
        size_mb = path.stat().st_size / 1e6
    sys.stdout.write(json.dumps({
        "vehicle": args.vehicle, "records": args.records, "ticks": args.ticks, "write_s": round(wall_s, 2),
        "metrics_s": None if metrics_s is None else round(metrics_s, 2),
        "us_per_tick": round(1e6 * wall_s / args.ticks, 1), "rrd_mb": round(size_mb, 1),
        "peak_rss_before_mb": round(before_mb), "peak_rss_after_mb": round(_peak_mb()),
    }) + "\n")  # fmt: skip


if __name__ == "__main__":
    main()
