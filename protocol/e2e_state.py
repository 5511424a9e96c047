"""The E2E state of a received source, as AUTOSAR's E2E state machine (E2E_SM) gives it: pure, per period.

Each period a receiver classifies what it got from one source (a frame identifier, or a tick's sample) as an
:class:`E2EStatus` and steps that source's :class:`E2EMonitor` with it. The monitor keeps the last
``window_size`` statuses and counts two things in them:

- **ok**: OK and OK_SOME_LOST (the data was accepted);
- **errors**: ERROR (CRC, DLC or range), REPEATED (the same data again: a duplicate, or a second sender) and
  WRONG_SEQUENCE (a counter or tick outside the accepted window: stale, replayed or spoofed).

NO_NEW_DATA is neither: a lost frame lowers ``ok`` only. (AUTOSAR counts only ERROR as an error; counting the
sequence faults too is what lets one state tell "frames missing" from "frames that cannot be trusted".)

States and transitions, checked after the window is updated:

- NODATA: nothing received since start or reset; the first status other than NO_NEW_DATA moves to INIT;
- INIT: VALID once ``ok >= min_ok_init`` with ``errors <= max_error_init``; INVALID once
  ``errors > max_error_init``;
- VALID: stays while ``ok >= min_ok_valid`` and ``errors <= max_error_valid``, else INVALID;
- INVALID: back to VALID once ``ok >= min_ok_invalid`` and ``errors <= max_error_invalid``.

The application uses the data only while VALID and fails safe otherwise.
"""

from __future__ import annotations

import enum
import functools
from dataclasses import dataclass
from typing import NamedTuple


class E2EStatus(enum.IntEnum):
    """What one period brought from one source (AUTOSAR's E2E_P_* check status)."""

    OK = 0
    OK_SOME_LOST = 1  # accepted, with some data lost before it (within the window)
    NO_NEW_DATA = 2  # nothing from the source this period
    REPEATED = 3  # the same data again: a duplicate, or a second sender of the identifier
    WRONG_SEQUENCE = 4  # counter or tick outside the accepted window
    ERROR = 5  # CRC, DLC or range check failed


class E2EState(enum.Enum):
    NODATA = 0
    INIT = 1
    VALID = 2
    INVALID = 3


_OK = frozenset({E2EStatus.OK, E2EStatus.OK_SOME_LOST})
_ERRORS = frozenset({E2EStatus.ERROR, E2EStatus.REPEATED, E2EStatus.WRONG_SEQUENCE})


@dataclass(frozen=True)
class E2EConfig:
    """AUTOSAR's E2E_SMConfigType: the window and the thresholds of each state."""

    window_size: int = 20
    min_ok_init: int = 1
    max_error_init: int = 0
    min_ok_valid: int = 1
    max_error_valid: int = 2
    min_ok_invalid: int = 10
    max_error_invalid: int = 0

    def __post_init__(self) -> None:
        if self.window_size < 1:
            raise ValueError(f"E2E window size must be at least 1, not {self.window_size}")
        for name in ("min_ok_init", "min_ok_valid", "min_ok_invalid"):
            if not 0 <= getattr(self, name) <= self.window_size:
                raise ValueError(f"E2E {name} must be in 0..window_size ({self.window_size})")
        for name in ("max_error_init", "max_error_valid", "max_error_invalid"):
            if getattr(self, name) < 0:
                raise ValueError(f"E2E {name} must not be negative")


class E2EMonitor(NamedTuple):
    """One source's E2E state and its window of recent statuses (oldest first)."""

    state: E2EState = E2EState.NODATA
    window: tuple[E2EStatus, ...] = ()
    ok: int = 0
    errors: int = 0

    @property
    def valid(self) -> bool:
        return self.state is E2EState.VALID


NODATA = E2EMonitor()


def e2e_step(monitor: E2EMonitor, status: E2EStatus, config: E2EConfig) -> E2EMonitor:
    """The monitor after one more period whose check gave ``status`` (see the module docstring)."""
    state = monitor.state
    all_ok = _all_ok(config.window_size)
    if status is E2EStatus.OK and monitor.window is all_ok and state is E2EState.VALID:
        return monitor  # the steady state: a window full of OK stays as it is (no allocation at 1 kHz)
    if state is E2EState.NODATA:
        if status is E2EStatus.NO_NEW_DATA:
            return monitor
        state, window, ok, errors = E2EState.INIT, (), 0, 0
    else:
        window, ok, errors = monitor.window, monitor.ok, monitor.errors
    excess = len(window) - config.window_size + 1  # more than one after the window was made smaller
    if excess > 0:
        for oldest in window[:excess]:
            ok -= oldest in _OK
            errors -= oldest in _ERRORS
        window = window[excess:]
    window = (*window, status)
    ok += status in _OK
    errors += status in _ERRORS
    if window == all_ok:
        window = all_ok  # the one tuple the steady state is recognised by
    return E2EMonitor(_next_state(state, ok, errors, config), window, ok, errors)


@functools.cache
def _all_ok(window_size: int) -> tuple[E2EStatus, ...]:
    return (E2EStatus.OK,) * window_size


def _next_state(state: E2EState, ok: int, errors: int, config: E2EConfig) -> E2EState:
    if state is E2EState.INIT:
        if errors > config.max_error_init:
            return E2EState.INVALID
        return E2EState.VALID if ok >= config.min_ok_init else E2EState.INIT
    if state is E2EState.VALID:
        return E2EState.VALID if ok >= config.min_ok_valid and errors <= config.max_error_valid else E2EState.INVALID
    # INVALID
    return E2EState.VALID if ok >= config.min_ok_invalid and errors <= config.max_error_invalid else E2EState.INVALID
