"""vsbot.stepper_launch: the launch-time traverse is asked for once, and the run ends on top or in SAFE."""

from __future__ import annotations

from dataclasses import dataclass, field

from vsbot.stepper_launch import LaunchTraverse

PERIOD_S = 0.001


@dataclass
class _Traverse:
    on_top_held: bool = False


@dataclass
class _State:
    traverse: _Traverse | None = None
    safe: bool = False
    safe_reason: str = ""


@dataclass
class _Node:
    """The parts of StepperFirmwareNode the launch uses; takes a request once ``bias_learnt``."""

    last_tick: int = -1
    state: _State = field(default_factory=_State)
    bias_learnt: bool = False
    requests: list[int] = field(default_factory=list)

    def request_traverse(self, request) -> str | None:
        self.requests.append(self.last_tick)
        if not self.bias_learnt:
            return "gyro bias not learnt yet"
        self.state.traverse = _Traverse()  # the real node starts it at the next tick: the same here
        return None


def _run(launch: LaunchTraverse, node: _Node, ticks: range, step=None) -> int | None:
    for tick in ticks:
        node.last_tick = tick
        if step is not None:
            step(tick, node)
        if launch.after_tick(node):
            return tick
    return None


def test_the_request_is_repeated_while_refused_and_never_after_it_was_taken() -> None:
    node, launch = _Node(), LaunchTraverse("req", PERIOD_S)

    def step(tick: int, node: _Node) -> None:
        node.bias_learnt = tick >= 3
        if tick == 10:  # the traverse ends (e.g. aborted, then reset): no new request
            node.state.traverse = None

    assert _run(launch, node, range(20), step) is None
    assert node.requests == [0, 1, 2, 3]
    assert launch.taken_tick == 3


def test_on_top_ends_the_run_after_the_hold() -> None:
    node, launch = _Node(bias_learnt=True), LaunchTraverse("req", PERIOD_S, on_top_hold_s=0.01)

    def step(tick: int, node: _Node) -> None:
        if tick == 50 and node.state.traverse is not None:
            node.state.traverse.on_top_held = True

    assert _run(launch, node, range(200), step) == 60
    assert launch.stopped_by == "on top"
    assert launch.messages == ["all four wheels on top at tick 50"]


def test_safe_ends_the_run_unless_reset_in_time() -> None:
    node, launch = _Node(bias_learnt=True), LaunchTraverse("req", PERIOD_S, safe_end_s=0.02)

    def step(tick: int, node: _Node) -> None:
        if tick in (30, 100):
            node.state = _State(traverse=None, safe=True, safe_reason="operator abort")
        if tick == 45:  # reset 15 ticks into SAFE: the run goes on
            node.state = _State()

    assert _run(launch, node, range(300), step) == 120
    assert launch.stopped_by == "safe"
    assert launch.messages == [
        "SAFE at tick 30 (operator abort); the run ends in 0.02 s unless the robot is reset",
        "SAFE at tick 100 (operator abort); the run ends in 0.02 s unless the robot is reset",
    ]
    assert node.requests == [0], "the reset did not re-issue the launch traverse"
