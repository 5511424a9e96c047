"""vsbot.child_process: which CPUs a plant and firmware pair get (the pinning itself is tested on a real
`vsbot up` in tests/system/test_wmr_cli.py)."""

from __future__ import annotations

import os
import signal

import pytest

from vsbot import child_process


@pytest.fixture
def eight_cpus(monkeypatch):
    monkeypatch.delenv(child_process.PIN_ENV, raising=False)
    monkeypatch.setattr(os, "sched_getaffinity", lambda _pid: {0, 1, 2, 3, 4, 5, 6, 7}, raising=False)


def test_a_pinned_pair_takes_the_first_two_cpus_and_each_instance_the_next_two(eight_cpus) -> None:
    assert child_process.pair_cpus(pin=True) == (0, 1)
    pairs = [child_process.pair_cpus(pin=True, instance=n) for n in range(5)]
    assert pairs == [(0, 1), (2, 3), (4, 5), (6, 7), (0, 1)]


def test_an_odd_cpu_count_wraps_round(monkeypatch) -> None:
    monkeypatch.delenv(child_process.PIN_ENV, raising=False)
    monkeypatch.setattr(os, "sched_getaffinity", lambda _pid: {2, 5, 9}, raising=False)
    assert [child_process.pair_cpus(pin=True, instance=n) for n in range(3)] == [(2, 5), (9, 2), (5, 9)]


def test_pinned_only_when_asked_and_never_with_one_cpu(eight_cpus, monkeypatch) -> None:
    assert child_process.pair_cpus() == (None, None)  # the default: left to the scheduler
    monkeypatch.setenv(child_process.PIN_ENV, "1")
    assert child_process.pair_cpus() == (0, 1)  # VSBOT_PIN=1 asks for every launcher
    monkeypatch.setattr(os, "sched_getaffinity", lambda _pid: {3}, raising=False)
    assert child_process.pair_cpus() == (None, None)


def test_a_stop_signal_while_the_stack_starts_is_held_then_handled_on_leaving() -> None:
    seen: list[int] = []
    previous = signal.signal(signal.SIGTERM, lambda signum, _frame: seen.append(signum))
    try:
        with child_process.stop_signals_held():
            os.kill(os.getpid(), signal.SIGTERM)
            os.kill(os.getpid(), signal.SIGINT)
            assert seen == []  # nothing ran in here: the block finished
        assert seen == [signal.SIGTERM]  # the first held one, by the handler in force before
        with pytest.raises(KeyboardInterrupt), child_process.stop_signals_held():
            os.kill(os.getpid(), signal.SIGINT)  # Python's default handler: KeyboardInterrupt, on leaving
    finally:
        signal.signal(signal.SIGTERM, previous)
