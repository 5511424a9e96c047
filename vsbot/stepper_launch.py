"""The launch-time traverse of ``vsbot firmware --vehicle stepper --traverse ...`` (and so of ``vsbot up``).

The run is the traverse: it is asked for until the firmware takes it (refused until the gyro bias is
learnt), once, never again after it ended; the run ends ``on_top_hold_s`` after all four wheels are on top,
or ``safe_end_s`` after the robot went to SAFE and stayed there. An operator with a MAVLink link can reset
within that time (``vsbot gcs mode Hold``) and carry on by hand; the launch request is not re-issued then,
since its face distance was measured from where the robot stood at launch.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

SAFE_END_S = 5.0  # with a MAVLink link: time for an operator to see the STATUSTEXT and reset
SAFE_END_NO_LINK_S = 1.0  # without one nobody can reset: only the last second of SAFE goes into the log
ON_TOP_HOLD_S = 1.0  # on top: one more second in the log, the robot at rest


class _Node(Protocol):
    last_tick: int
    state: object

    def request_traverse(self, request) -> str | None: ...


@dataclass
class LaunchTraverse:
    request: object  # firmware.stepper.core.controller.TraverseRequest
    period_s: float
    safe_end_s: float = SAFE_END_S
    on_top_hold_s: float = ON_TOP_HOLD_S
    taken_tick: int | None = None  # the tick after which the firmware took the request
    on_top_tick: int | None = None
    safe_tick: int | None = None  # the first tick of the current stay in SAFE
    stopped_by: str | None = None  # "on top" or "safe" once the run should end
    messages: list[str] = field(default_factory=list)  # for the shell to print as they come

    def after_tick(self, node: _Node) -> bool:
        """Call after each control tick; True once the run should end (``stopped_by`` says why)."""
        state, tick = node.state, node.last_tick
        idle = self.taken_tick is None and state.traverse is None and not state.safe and tick >= 0
        if idle and node.request_traverse(self.request) is None:  # refused until the gyro bias is learnt
            self.taken_tick = tick
        traverse = node.state.traverse
        if traverse is not None and traverse.on_top_held and self.on_top_tick is None:
            self.on_top_tick = tick
            self.messages.append(f"all four wheels on top at tick {tick}")
        if node.state.safe:
            if self.safe_tick is None:
                self.safe_tick = tick
                self.messages.append(
                    f"SAFE at tick {tick} ({node.state.safe_reason}); the run ends in {self.safe_end_s:g} s "
                    "unless the robot is reset"
                )
        else:
            self.safe_tick = None
        if self.on_top_tick is not None and tick >= self.on_top_tick + round(self.on_top_hold_s / self.period_s):
            self.stopped_by = "on top"
        elif self.safe_tick is not None and tick >= self.safe_tick + round(self.safe_end_s / self.period_s):
            self.stopped_by = "safe"
        return self.stopped_by is not None


def default_traverse() -> str:
    """``--traverse`` of ``vsbot up --vehicle stepper`` by default: the default step's face from the front tyre."""
    from plant_sim.stepper.model import DEFAULT_BODY, DEFAULT_TERRAIN

    return f"{DEFAULT_TERRAIN.step_x_m - DEFAULT_BODY.wheelbase_m / 2 - DEFAULT_BODY.wheel_radius_m:g}"
