"""What the firmware takes from the bus each tick: the sample, checked, and the E2E state of every source.

Deterministic and free of I/O: the CAN node (the shell) decodes each frame and tells :class:`SampleIntake`
what arrived; a PLANT_TICK closes the tick's window and :meth:`SampleIntake.close` returns the
:class:`TickSample`. Vehicle-blind: the vehicle's sensor frames are given by identifier.

Per window (the frames between two PLANT_TICKs), each source gets one :class:`~protocol.e2e_state.E2EStatus`:

- a **sensor frame** (encoders, gyro) must come exactly once with ``E2E_Counter == tick % 16``: OK; none:
  NO_NEW_DATA; two (a duplicate, or a second sender reading PLANT_TICK): REPEATED; another counter (stale,
  replayed): WRONG_SEQUENCE; a CRC, DLC or range failure: ERROR. Its values are used only when OK;
- the **PLANT_TICK** must advance: ``last < tick <= last + max_tick_step`` is accepted (OK, or OK_SOME_LOST
  after a gap); the same tick again is REPEATED, one behind or too far ahead WRONG_SEQUENCE, and neither
  closes a window. A new sequence (a restarted plant) is taken up after ``resync_ticks`` consecutive ticks of
  it, or at once after :meth:`SampleIntake.reset` (the shell resets when the frames fell silent);
- the **node's own identifiers** (its commands, its heartbeat) must never arrive: this node is their only
  sender, so one arriving is a second sender (REPEATED for the source ``own frames``).

Each source's status steps its E2E monitor; a monitor in INVALID is a fault that the failsafe reads
(:attr:`TickSample.fault`). A refused frame never costs a genuine one: nothing refused moves an expectation.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import NamedTuple

from protocol.e2e_state import NODATA, E2EConfig, E2EMonitor, E2EState, E2EStatus, e2e_step

COUNTER_MODULO = 16
OWN_FRAMES = "own frames"  # the source name of the node's own identifiers

_WHAT = {
    E2EStatus.REPEATED: "duplicated (a second sender?)",
    E2EStatus.WRONG_SEQUENCE: "out of sequence (stale or replayed)",
    E2EStatus.ERROR: "failing CRC, length or range",
    E2EStatus.NO_NEW_DATA: "missing",
}


@dataclass(frozen=True)
class IntakeConfig:
    """The frames of one vehicle's sample, by identifier, with the names the fault texts use."""

    sensors: tuple[tuple[int, str], ...]  # (identifier, name) of each per-tick sensor frame, in sample order
    tick: tuple[int, str]  # the PLANT_TICK frame
    own: tuple[tuple[int, str], ...] = ()  # frames only this node sends
    max_tick_step: int = 1000  # a PLANT_TICK further ahead than this is out of sequence
    resync_ticks: int = 3  # consecutive out-of-sequence ticks of one new sequence before it is taken up
    e2e: E2EConfig = field(default_factory=E2EConfig)

    def __post_init__(self) -> None:
        if self.max_tick_step < 1 or self.resync_ticks < 1:
            raise ValueError("max_tick_step and resync_ticks must be at least 1")

    @property
    def own_e2e(self) -> E2EConfig:
        """The own frames' thresholds: the first one is INVALID. Noise cannot make a frame of this node's own
        identifier with a valid CRC, and each tick a second sender is tolerated is a tick it may drive."""
        return replace(self.e2e, max_error_init=0, max_error_valid=0)


class TickSample(NamedTuple):
    """One accepted PLANT_TICK and its window."""

    tick: int
    step: int  # ticks since the previous accepted PLANT_TICK (1: none lost; 0: the first of a sequence)
    values: tuple[Mapping[str, float | int] | None, ...]  # per sensor (config order): its values when OK
    statuses: tuple[E2EStatus, ...]  # per sensor, then the PLANT_TICK, then the own frames
    fault: str  # "" while no source is INVALID; else what is wrong, one line
    sensors_trusted: bool  # no sensor frame and not the PLANT_TICK INVALID (the own frames may be)


class _Window:
    """What arrived since the last accepted PLANT_TICK, per identifier."""

    __slots__ = ("bad", "frames", "own", "rejected_tick")

    def __init__(self) -> None:
        self.frames: dict[int, list[tuple[int, Mapping[str, float | int]]]] = {}
        self.bad: set[int] = set()
        self.own = 0
        self.rejected_tick: E2EStatus | None = None


class SampleIntake:
    """The checks of the module docstring, one tick at a time."""

    def __init__(self, config: IntakeConfig) -> None:
        self.config = config
        self._sensor_ids = tuple(frame_id for frame_id, _ in config.sensors)
        self._own_ids = frozenset(frame_id for frame_id, _ in config.own)
        self.names = (*(name for _, name in config.sensors), config.tick[1], OWN_FRAMES)
        self._e2e = (*(config.e2e for _ in config.sensors), config.e2e, config.own_e2e)  # per monitor
        self.monitors: tuple[E2EMonitor, ...] = (NODATA,) * len(self.names)
        self._all_ok = (E2EStatus.OK,) * len(self.names)
        self._steady = False  # every monitor VALID with a window of OK only: an all-OK tick changes nothing
        self.last_tick: int | None = None
        self.rejected = dict.fromkeys(_WHAT, 0)  # frames (or windows) refused, by status
        self.own_frames = 0  # frames of the node's own identifiers received
        self._window = _Window()
        self._candidate: tuple[int, int] | None = None  # (last tick, length) of a new sequence being taken up

    @property
    def own_ids(self) -> frozenset[int]:
        return self._own_ids

    def reset(self) -> None:
        """Forget every expectation (the frames fell silent): the next sequence is taken as new."""
        self.monitors = (NODATA,) * len(self.names)
        self._steady = False
        self.last_tick = None
        self._window = _Window()
        self._candidate = None

    def frame(self, frame_id: int, counter: int, values: Mapping[str, float | int]) -> None:
        """A sensor frame that decoded (CRC, DLC and ranges passed)."""
        self._window.frames.setdefault(frame_id, []).append((counter, values))

    def bad_frame(self, frame_id: int) -> None:
        """A sensor or PLANT_TICK frame that failed its CRC, DLC or range check."""
        self._window.bad.add(frame_id)
        self.rejected[E2EStatus.ERROR] += 1

    def own_frame(self) -> None:
        """A frame of one of the node's own identifiers arrived: someone else sends it."""
        self._window.own += 1
        self.own_frames += 1

    def close(self, tick: int) -> TickSample | None:
        """A decoded PLANT_TICK: the tick's sample, or None when the tick is out of sequence (refused)."""
        status = self._tick_status(tick)
        if status is not None:
            self.rejected[status] += 1
            self._window.rejected_tick = status
            return None
        step = 0 if self.last_tick is None else tick - self.last_tick
        self.last_tick = tick
        window, self._window = self._window, _Window()
        expected = tick % COUNTER_MODULO
        values: list[Mapping[str, float | int] | None] = []
        statuses: list[E2EStatus] = []
        for frame_id in self._sensor_ids:
            status, frame_values = self._sensor_status(window, frame_id, expected)
            values.append(frame_values)
            statuses.append(status)
        statuses.append(window.rejected_tick or (E2EStatus.OK_SOME_LOST if step > 1 else E2EStatus.OK))
        statuses.append(E2EStatus.REPEATED if window.own else E2EStatus.OK)
        all_ok = tuple(statuses) == self._all_ok
        if all_ok and self._steady:  # the steady state at 1 kHz: nothing to step, no fault
            return TickSample(tick, step, tuple(values), self._all_ok, "", True)
        before = self.monitors
        self.monitors = tuple(e2e_step(m, s, c) for m, s, c in zip(before, statuses, self._e2e, strict=True))
        # e2e_step returns a steady monitor itself: all unchanged after an all-OK tick means all steady
        self._steady = all_ok and all(a is b for a, b in zip(before, self.monitors, strict=True))
        trusted = all(m.state is not E2EState.INVALID for m in self.monitors[:-1])
        return TickSample(tick, step, tuple(values), tuple(statuses), self._fault(), trusted)

    def _tick_status(self, tick: int) -> E2EStatus | None:
        """None when ``tick`` is accepted (in sequence, or completing a resynchronisation)."""
        last = self.last_tick
        if last is None or last < tick <= last + self.config.max_tick_step:
            self._candidate = None
            return None
        candidate = self._candidate
        run = candidate[1] + 1 if candidate is not None and tick == candidate[0] + 1 else 1
        if run >= self.config.resync_ticks:
            self._candidate = None
            self.last_tick = None  # the new sequence starts here
            return None
        self._candidate = (tick, run)
        return E2EStatus.REPEATED if tick == last else E2EStatus.WRONG_SEQUENCE

    def _sensor_status(
        self, window: _Window, frame_id: int, expected: int
    ) -> tuple[E2EStatus, Mapping[str, float | int] | None]:
        frames = window.frames.get(frame_id, ())
        if window.bad and frame_id in window.bad:
            return E2EStatus.ERROR, None
        if len(frames) == 1:  # the usual case
            counter, values = frames[0]
            if counter == expected:
                return E2EStatus.OK, values
        if not frames:
            return E2EStatus.NO_NEW_DATA, None
        if any(counter != expected for counter, _ in frames):
            self.rejected[E2EStatus.WRONG_SEQUENCE] += 1
            return E2EStatus.WRONG_SEQUENCE, None
        if len(frames) > 1:
            self.rejected[E2EStatus.REPEATED] += 1
            return E2EStatus.REPEATED, None
        return E2EStatus.OK, frames[0][1]

    def _fault(self) -> str:
        for name, monitor in zip(self.names, self.monitors, strict=True):
            if monitor.state is E2EState.INVALID:
                return _fault_text(name, monitor)
        return ""

    def states(self) -> dict[str, E2EState]:
        """Every source's E2E state, by name (telemetry, records)."""
        return {name: m.state for name, m in zip(self.names, self.monitors, strict=True)}


def _fault_text(name: str, monitor: E2EMonitor) -> str:
    if monitor.errors:
        worst = max((s for s in monitor.window if s in _WHAT and s is not E2EStatus.NO_NEW_DATA), default=None)
        what = _WHAT.get(worst, "bad") if worst is not None else "bad"
        return f"{name} E2E invalid: {monitor.errors} of the last {len(monitor.window)} ticks {what}"
    return f"{name} E2E invalid: no valid frame in the last {len(monitor.window)} ticks"


def status_names(statuses: Sequence[E2EStatus]) -> tuple[str, ...]:
    return tuple(s.name for s in statuses)
