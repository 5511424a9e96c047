"""The E2E state machine (protocol/e2e_state.py) with plain statuses: each state's entry and exit thresholds."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol.e2e_state import NODATA, E2EConfig, E2EState, E2EStatus, e2e_step

OK, LOST, NONE = E2EStatus.OK, E2EStatus.OK_SOME_LOST, E2EStatus.NO_NEW_DATA
REP, SEQ, ERR = E2EStatus.REPEATED, E2EStatus.WRONG_SEQUENCE, E2EStatus.ERROR
CONFIG = E2EConfig(window_size=5, min_ok_init=2, max_error_init=0, min_ok_valid=1, max_error_valid=1,
                   min_ok_invalid=3, max_error_invalid=0)  # fmt: skip


def _run(statuses, config=CONFIG, monitor=NODATA):
    states = []
    for status in statuses:
        monitor = e2e_step(monitor, status, config)
        states.append(monitor.state)
    return monitor, states


def test_nodata_until_something_arrives_then_init_then_valid_after_min_ok_init():
    _, states = _run([NONE, NONE, OK, OK])
    assert states == [E2EState.NODATA, E2EState.NODATA, E2EState.INIT, E2EState.VALID]


def test_an_error_during_init_is_invalid_at_once():
    _, states = _run([OK, ERR])
    assert states == [E2EState.INIT, E2EState.INVALID]


@pytest.mark.parametrize("error", [REP, SEQ, ERR])
def test_valid_tolerates_max_error_valid_errors_in_the_window_and_not_one_more(error):
    monitor, _ = _run([OK, OK, OK])
    monitor, states = _run([error, OK, error], monitor=monitor)
    assert states == [E2EState.VALID, E2EState.VALID, E2EState.INVALID]


def test_errors_leave_the_window_after_window_size_periods():
    monitor, _ = _run([OK, OK])
    monitor, states = _run([ERR, OK, OK, OK, OK, ERR], monitor=monitor)  # the first ERR has left the window
    assert states[-1] is E2EState.VALID and monitor.errors == 1


def test_missing_data_is_not_an_error_but_a_window_without_ok_is_invalid():
    monitor, _ = _run([OK, OK])
    monitor, states = _run([NONE] * 5, monitor=monitor)
    assert states == [E2EState.VALID] * 4 + [E2EState.INVALID]
    assert monitor.errors == 0 and monitor.ok == 0


def test_ok_some_lost_counts_as_ok():
    monitor, states = _run([LOST, LOST])
    assert states[-1] is E2EState.VALID and monitor.ok == 2


def test_invalid_recovers_only_with_min_ok_invalid_and_no_error_in_the_window():
    monitor, _ = _run([OK, ERR])
    assert monitor.state is E2EState.INVALID
    monitor, states = _run([OK, OK, OK, OK, OK], monitor=monitor)
    # The ERR is in the window for four more periods: VALID only once it has left (and 3 OK are in).
    assert states == [E2EState.INVALID] * 4 + [E2EState.VALID]


def test_the_steady_state_returns_the_same_monitor():
    monitor, _ = _run([OK] * 5)
    assert e2e_step(monitor, OK, CONFIG) is monitor


@given(st.lists(st.sampled_from(list(E2EStatus)), max_size=80))
def test_counts_are_those_of_the_window(statuses):
    monitor, _ = _run(statuses)
    if monitor.state is E2EState.NODATA:
        assert all(s is NONE for s in statuses)
        return
    assert len(monitor.window) <= CONFIG.window_size
    assert monitor.window == tuple(statuses[len(statuses) - len(monitor.window):])
    assert monitor.ok == sum(s in (OK, LOST) for s in monitor.window)
    assert monitor.errors == sum(s in (REP, SEQ, ERR) for s in monitor.window)


def test_config_refuses_thresholds_outside_the_window():
    with pytest.raises(ValueError, match="window"):
        E2EConfig(window_size=4, min_ok_invalid=5)
    with pytest.raises(ValueError, match="window size"):
        E2EConfig(window_size=0)


def test_a_smaller_window_drops_the_oldest_statuses_at_once():
    monitor, _ = _run([OK, ERR, OK, OK, OK])
    smaller = E2EConfig(window_size=2, min_ok_invalid=1, min_ok_init=1)
    monitor = e2e_step(monitor, OK, smaller)
    assert monitor.window == (OK, OK) and monitor.errors == 0 and monitor.ok == 2
