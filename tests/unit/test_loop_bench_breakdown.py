"""``vsbot bench loop``'s tick breakdown: every part measured, and the parts add up to the tick."""

from __future__ import annotations

import pytest

from vsbot.bench.loop_bench import tick_breakdown


def test_the_parts_of_a_tick_add_up_to_its_wall_time() -> None:
    breakdown = tick_breakdown(ticks=300)
    parts = {name: us for name, us in breakdown.items() if name != "total"}
    assert set(parts) == {
        "plant_sensor_frames", "plant_take_command", "plant_step", "firmware_control_step", "firmware_frames",
        "bus_and_loop",
    }  # fmt: skip
    assert all(us > 0 for us in parts.values()), parts
    assert sum(parts.values()) == pytest.approx(breakdown["total"])
