"""A stop that arrives while a launcher's child is still starting (issue 17: the stack stopped by timeout).

``vsbot up`` stopped within a second of its start sometimes ended with "firmware exited with code 1": the
child got SIGINT during Python's site import ("Fatal Python error: init_import_site", a traceback). Children of
:func:`vsbot.child_process.popen` start with the stop signals blocked and vsbot's main unblocks them once its
handlers are set, so a stop at any moment of the start ends the child as a stop: 130 or 143, one line.
"""

from __future__ import annotations

import contextlib
import signal
import subprocess
import sys

import pytest

from vsbot import child_process, stop_signals

TRIES = 8  # a stop at the very start of each: in the old code 2 in 12 stacks hit the window


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_stop_during_the_interpreters_start_ends_the_child_as_a_stop(tmp_path, signum) -> None:
    for _ in range(TRIES):
        child = child_process.popen(
            [sys.executable, "-m", "vsbot", "runs", "--root", str(tmp_path)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        child.send_signal(signum)  # at once: the interpreter is still starting
        _out, err = child.communicate(timeout=60)
        assert child.returncode in (0, 130, 143), err  # 0: the command was done before it came (it is quick)
        assert "Traceback" not in err and "Fatal Python error" not in err, err


@pytest.fixture
def handlers_restored(monkeypatch):
    saved = {signum: signal.getsignal(signum) for signum in stop_signals.STOP_SIGNALS}
    monkeypatch.setattr(stop_signals, "_first_stop_s", None)
    yield
    for signum, handler in saved.items():
        signal.signal(signum, handler)


def test_a_stop_whose_raise_was_swallowed_still_stops_the_loop(handlers_restored) -> None:
    """The first signal raised where something swallowed it; the launcher's second one, a moment later, is
    the same stop: the loop's event must start set."""
    with contextlib.suppress(stop_signals.Terminated):  # swallowed, as a finalizer or a catch-all would
        stop_signals._raise_stop(signal.SIGTERM, None)
    stop_signals._raise_stop(signal.SIGINT, None)  # within SAME_STOP_S: no second raise
    assert stop_signals.stop_event().is_set()


def test_without_a_stop_the_event_starts_clear(handlers_restored) -> None:
    assert not stop_signals.stop_event().is_set()
