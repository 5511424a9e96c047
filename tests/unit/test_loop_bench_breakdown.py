"""``vsbot bench loop``'s tick breakdown: every part measured, none counted twice, and the tick is the loop's.

``bus_and_loop`` is the remainder (the tick's wall time minus the measured parts), so the parts add up by
construction; what can fail is each measured part's own timing: a part timed twice or nested in another
drives the remainder below zero, a part not reached stays at zero, and a total that is not the loop's
wall time exceeds the wall time measured around the call.
"""

from __future__ import annotations

import time

from vsbot.bench.loop_bench import tick_breakdown

TICKS = 300
MEASURED = {"plant_sensor_frames", "plant_take_command", "plant_step", "firmware_control_step", "firmware_frames"}


def test_every_part_of_a_tick_is_measured_once_within_the_loops_wall_time() -> None:
    started = time.perf_counter()
    breakdown = tick_breakdown(ticks=TICKS)
    outside_us = (time.perf_counter() - started) / TICKS * 1e6
    assert set(breakdown) == MEASURED | {"bus_and_loop", "total"}
    measured = {name: breakdown[name] for name in MEASURED}
    assert all(us > 0 for us in measured.values()), measured  # every wrapped call was reached
    assert breakdown["bus_and_loop"] > 0, breakdown  # the measured parts do not overlap: they fit in the tick
    assert sum(measured.values()) < breakdown["total"] <= outside_us  # the total is the loop's, inside the call
