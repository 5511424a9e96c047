"""The control-loop overrun detector (firmware/common/core/loop_overrun.py): unanswered ticks in a sliding window."""

from __future__ import annotations

from firmware.common.core.loop_overrun import OverrunConfig, OverrunState, overrun_step

CONFIG = OverrunConfig(max_unanswered=200, window_ticks=1000)


def _run(gaps, config=CONFIG):
    """Answer ticks one after another, ``gaps[i]`` ticks left unanswered before the i-th answer."""
    state, tick, faults = OverrunState(), 0, []
    for gap in gaps:
        tick += gap + 1
        state, fault = overrun_step(state, tick, gap, config)
        faults.append(fault)
    return state, faults


def test_every_tick_answered_is_no_fault_and_keeps_the_same_state():
    state, faults = _run([0] * 5000)
    assert not any(faults) and state == OverrunState()


def test_one_gap_over_the_limit_is_a_fault_at_once():
    _, faults = _run([0, 201])
    assert faults[0] == "" and "201 of the last 1000 plant ticks unanswered" in faults[1]


def test_a_gap_at_the_limit_is_not():
    _, faults = _run([0, 200, 0])
    assert not any(faults)


def test_skipping_every_other_tick_is_a_fault_once_the_window_holds_more_than_the_limit():
    _, faults = _run([1] * 300)
    first = next(i for i, f in enumerate(faults) if f)
    assert first == 200  # the 201st skipped tick


def test_gaps_older_than_the_window_age_out():
    state, faults = _run([150, *([0] * 1000), 150])
    assert not any(faults) and state.unanswered == 150
