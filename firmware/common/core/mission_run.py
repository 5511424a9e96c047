"""The mission executor: pure, tick-driven, on plain numbers (no clock, no I/O).

:func:`start_run` plans a run of stored items (``firmware.common.core.mission``) and :func:`mission_step` advances
it by one control tick, giving the reference the tracker follows and the events the shell reports. The
motion is split into *segments*: consecutive NAV_WAYPOINTs form one
:func:`~firmware.common.core.waypoint_plan.waypoint_trajectory` from the robot's pose when the segment begins, so the
reference is continuous through them (corners cut within the tolerance). A segment ends at a waypoint with a
hold time, before a NAV_DELAY, at home for an RTL (then the mission completes) or at the last item. Holds
and delays keep the reference at rest; DO_CHANGE_SPEED caps the cruise speed of the legs after it; other
DO_/CONDITION_ items are skipped with a text.

**Planning budget.** Before anything moves, every item is checked (valid, within ``max_dist_m`` of home) and
every segment planned from where the previous one ends, so that a mission that cannot be driven fails
before it moves; each segment's trajectory is planned again from the robot's actual pose when it begins.
That work is O(items), so it runs at most :data:`PLAN_UNITS_PER_TICK` work units (about microseconds,
``firmware.common.core.waypoint_plan``) per control tick, ``start_run``'s share included; the reference rests
meanwhile. A small mission is checked within ``start_run`` (a bad one raises :class:`MissionPlanError`
there); a large one's check goes on in the next ticks and, if it fails, ends the run with
:class:`MissionFailed`. The split counts work, not time, so lockstep runs stay reproducible.

World frame: ENU (x east, y north, theta CCW from east), see ``protocol.geo``.
"""

from __future__ import annotations

import math
import re
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

from pymavlink.dialects.v20 import common as mavlink

from firmware.common.core import waypoint_plan
from firmware.common.core.mission import (
    DO_CHANGE_SPEED,
    NAV_DELAY,
    NAV_RETURN_TO_LAUNCH,
    NAV_WAYPOINT,
    MissionItem,
    MissionItemError,
    MissionPlanError,
    check_item_limits,
    command_name,
    item_position,
    validate_item,
)
from firmware.common.core.tracking_error import Posture
from firmware.common.core.trajectory import ReferenceSample, Trajectory, TrajectoryError, TrajectoryLimits
from firmware.common.core.vehicle_api import MISSION_STATE_ACTIVE, MISSION_STATE_COMPLETE, MISSION_STATE_NOT_STARTED
from protocol.geo import Origin

# Planning work per control period (units of firmware.common.core.waypoint_plan, about a microsecond each). A step
# may overrun it by its own cost (at most UNIT_COST["plan"]), so a period plans for well under a millisecond.
PLAN_UNITS_PER_TICK = 300
MIN_TURN_SPEED_MPS = 0.05  # slowest corner speed the path generator may choose (its default)
_SAME_POINT_M = 1e-3  # consecutive waypoints closer than this are one point
MAX_TRANSITIONS = 32
_ITEM_UNITS = 6  # checking one item, or reading it into a segment (about 3-4 us)
_ORIGIN = Posture(0.0, 0.0, 0.0)
_MAX_TICKS = 2**62  # a hold or delay longer than this many ticks (1.5e8 years at 1 kHz) is forever

# ---------------------------------------------------------------------------------------------- events


@dataclass(frozen=True)
class ItemReached:
    """NAV item ``seq`` was reached (MISSION_ITEM_REACHED); once per NAV item of a run."""

    seq: int


@dataclass(frozen=True)
class CurrentChanged:
    """The current item is now ``seq`` (send MISSION_CURRENT now)."""

    seq: int


@dataclass(frozen=True)
class MissionText:
    """A STATUSTEXT: ``severity`` is MAV_SEVERITY (4 warning, 6 info)."""

    severity: int
    text: str


@dataclass(frozen=True)
class MissionComplete:
    """The last item is done; the reference rests at the final posture from now on."""


@dataclass(frozen=True)
class MissionFailed:
    """The run cannot go on (the check that began in :func:`start_run` failed, or no trajectory could be
    planned from here): ``reason`` says why, naming the item; the reference rests where it is."""

    reason: str


MissionEvent = ItemReached | CurrentChanged | MissionText | MissionComplete | MissionFailed


# ---------------------------------------------------------------------------------------------- state


class _Config(NamedTuple):
    origin: Origin
    home_xy_m: tuple[float, float] | None
    limits: TrajectoryLimits
    corner_tolerance_m: float
    default_acceptance_m: float
    dt_s: float
    max_dist_m: float


class _Target(NamedTuple):
    """A point a drive segment passes: a NAV_WAYPOINT, or home for an RTL."""

    seq: int
    xy_m: tuple[float, float]
    acceptance_m: float
    cap_mps: float  # cruise cap of the leg arriving here
    after: tuple[MissionEvent, ...] = ()  # emitted right after ItemReached(seq): texts of the DO items that follow


class _Scan(NamedTuple):
    """The items of one segment, read from ``items[index]`` on (no trajectory yet)."""

    before: tuple[MissionEvent, ...]  # texts of DO items before the first NAV item
    targets: tuple[_Target, ...]
    hold_s: float  # rest this long at the end (a waypoint's hold time)
    delay_seq: int | None  # the segment is this NAV_DELAY
    delay_s: float
    complete: bool  # the mission completes when the segment ends
    next_index: int
    cap_mps: float  # cruise cap after the segment


class _Reading(NamedTuple):
    """A segment being read item by item; ``scan`` once finished. The check plans it from ``from_xy_m``: as
    the targets come, it counts the leading ones already there (``skipped``) and notes the first two of the
    rest at the same point (``same``: the first one's index)."""

    index: int  # its first item
    at: int  # the next item to read
    cap_mps: float
    from_xy_m: tuple[float, float]
    before: tuple[MissionEvent, ...] = ()
    targets: tuple[_Target, ...] = ()
    skipped: int = 0
    same: int | None = None
    scan: _Scan | None = None


class _Check(NamedTuple):
    """The start check under way: ``stage`` "items" (each valid, within limits), then "segments" (each read,
    then planned from ``posture``, where the one before ends)."""

    first_index: int
    max_items: int  # the highest seq + 1: what validate_item checks seqs against
    stage: str = "items"
    at: int = 0  # the next item to check
    reading: _Reading | None = None
    planning: waypoint_plan.WaypointPlan | None = None
    planned: _Scan | None = None  # the segment being planned
    targets: tuple[_Target, ...] = ()  # its targets from ``posture`` (leading ones already there skipped)
    posture: Posture = _ORIGIN
    scans: tuple[_Scan, ...] = ()


class _Drive(NamedTuple):
    trajectory: Trajectory
    t0_tick: int
    targets: tuple[_Target, ...]
    pass_times_s: tuple[float, ...]  # when the reference passes each target, from the segment's start
    reached: int  # targets[:reached] are reached
    later: tuple[_Target, ...]  # still to drive to with a new trajectory (corners that could not be cut)
    hold_s: float
    complete: bool


class _Planning(NamedTuple):
    """A drive's trajectory being planned from ``pose`` (the reference rests at the run's rest posture)."""

    plan: waypoint_plan.WaypointPlan
    pose: Posture
    targets: tuple[_Target, ...]
    later: tuple[_Target, ...]
    hold_s: float
    complete: bool
    fallback: bool  # already planned to the first target only


class _Rest(NamedTuple):
    posture: Posture
    until_tick: int | None  # the next segment begins at this tick; None: forever (mission complete)
    reached_seq: int | None = None  # a NAV_DELAY reached when the rest ends


class MissionRun(NamedTuple):
    """A mission being run. Read ``state`` (MISSION_STATE_ACTIVE/COMPLETE, NOT_STARTED after a failure),
    ``current_seq`` and ``target_xy_m`` (world ENU [m]; None during a delay and after completion); the rest
    is the executor's."""

    items: tuple[MissionItem, ...]
    config: _Config
    state: int
    current_seq: int
    target_xy_m: tuple[float, float] | None
    segment: _Drive | _Planning | _Rest
    rest_posture: Posture  # where the reference last came to rest
    check: _Check | None  # the start check, until it has passed
    scans: tuple[_Scan, ...] = ()  # every segment, in order (from the check)
    next_scan: int = 0
    skipped: int = 0  # targets of scans[next_scan] already reported reached (they were where the robot is)
    pending: tuple[MissionEvent, ...] = ()
    spent: tuple[int, float] = (0, 0.0)  # (tick, planning units spent in that tick's period)

    @property
    def checking(self) -> bool:
        """The start check is still under way (the robot waits at rest)."""
        return self.check is not None


# ---------------------------------------------------------------------------------------------- budget


def _budget(run: MissionRun, tick: int) -> float:
    spent_tick, units = run.spent
    return PLAN_UNITS_PER_TICK - (units if spent_tick == tick else 0.0)


def _charge(run: MissionRun, tick: int, units: float) -> MissionRun:
    spent_tick, spent = run.spent
    return run._replace(spent=(tick, units + (spent if spent_tick == tick else 0.0)))


def _ticks(duration_s: float, dt_s: float) -> int:
    """Whole ticks covering ``duration_s`` (the tiny slack absorbs float error in e.g. 0.3 / 0.1)."""
    ticks = duration_s / dt_s - 1e-9
    return _MAX_TICKS if not ticks < _MAX_TICKS else max(math.ceil(ticks), 0)


# ---------------------------------------------------------------------------------------------- reading


def _unset(value: float) -> bool:
    return isinstance(value, float) and math.isnan(value)


def _speed_change(item: MissionItem, cap_mps: float, limits: TrajectoryLimits) -> tuple[float, list[MissionEvent]]:
    speed = item.param2
    if _unset(speed) or speed == -1.0:
        return cap_mps, []
    if speed == -2.0:
        text = f"item {item.seq}: speed back to the default {limits.v_max_mps:g} m/s"
        return limits.v_max_mps, [MissionText(mavlink.MAV_SEVERITY_INFO, text)]
    if speed > limits.v_max_mps:
        text = f"item {item.seq}: speed {speed:g} m/s is above NAV_V_MAX: limited to {limits.v_max_mps:g} m/s"
        return limits.v_max_mps, [MissionText(mavlink.MAV_SEVERITY_WARNING, text)]
    return speed, [MissionText(mavlink.MAV_SEVERITY_INFO, f"item {item.seq}: speed {speed:g} m/s")]


def _acceptance_m(item: MissionItem, cfg: _Config) -> float:
    radius = item.param2
    # NaN and 0 mean "the vehicle's default" (a zero radius could only be met at the segment's end).
    return cfg.default_acceptance_m if _unset(radius) or radius <= 0.0 else radius


def _hold_s(item: MissionItem) -> float:
    return 0.0 if _unset(item.param1) else item.param1


def _home(item: MissionItem, cfg: _Config) -> tuple[float, float]:
    if cfg.home_xy_m is None:
        raise MissionPlanError(f"item {item.seq}: RETURN_TO_LAUNCH needs a home position, and there is none: set home")
    return cfg.home_xy_m


def _read(reading: _Reading, items: Sequence[MissionItem], cfg: _Config, budget: float) -> tuple[_Reading, float]:
    """Read items of the segment until it ends (``scan`` set) or ``budget`` is spent: (reading, units)."""
    before, targets, cap = list(reading.before), list(reading.targets), reading.cap_mps
    i, spent, skipped, same = reading.at, 0.0, reading.skipped, reading.same

    def add(target: _Target) -> None:
        nonlocal skipped, same
        k = len(targets)
        if k == skipped and _already_at(target, reading.from_xy_m):
            skipped += 1
        elif same is None and k - 1 >= skipped and math.dist(targets[-1].xy_m, target.xy_m) < _SAME_POINT_M:
            same = k - 1
        targets.append(target)

    def done(next_index: int, hold_s: float = 0.0, complete: bool = False) -> _Reading:
        scan = _Scan(tuple(before), tuple(targets), hold_s, None, 0.0, complete, next_index, cap)
        return reading._replace(scan=scan, targets=scan.targets, skipped=skipped, same=same)

    def say(texts: Sequence[MissionEvent]) -> None:  # DO items' texts: before the first target, else after the last
        if targets:
            targets[-1] = targets[-1]._replace(after=targets[-1].after + tuple(texts))
        else:
            before.extend(texts)

    while i < len(items) and (spent == 0.0 or spent < budget):
        item = items[i]
        spent += _ITEM_UNITS
        if item.command == DO_CHANGE_SPEED:
            cap, texts = _speed_change(item, cap, cfg.limits)
            say(texts)
        elif item.command == NAV_WAYPOINT:
            xy = item_position(item, cfg.origin, cfg.home_xy_m)
            add(_Target(item.seq, xy, _acceptance_m(item, cfg), cap))
            if _hold_s(item) > 0.0:
                return done(i + 1, hold_s=_hold_s(item)), spent
        elif item.command == NAV_DELAY:
            if targets:
                return done(i), spent  # stop at the last waypoint; the delay is the next segment
            return reading._replace(scan=_Scan(tuple(before), (), 0.0, item.seq, item.param1, False, i + 1, cap)), spent
        elif item.command == NAV_RETURN_TO_LAUNCH:
            home = _home(item, cfg)
            if targets and math.dist(targets[-1].xy_m, home) < _SAME_POINT_M:
                say([ItemReached(item.seq)])  # the last waypoint is home: reached with it
            else:
                add(_Target(item.seq, home, cfg.default_acceptance_m, cap))
            return done(i + 1, complete=True), spent
        else:
            text = f"item {item.seq}: {command_name(item.command)} is not supported by this vehicle: skipped"
            say([MissionText(mavlink.MAV_SEVERITY_WARNING, text)])
        i += 1
    if i >= len(items):
        return done(i, complete=True), spent
    return reading._replace(
        at=i, cap_mps=cap, before=tuple(before), targets=tuple(targets), skipped=skipped, same=same
    ), spent


def _already_at(target: _Target, xy_m: tuple[float, float]) -> bool:
    """``target`` is reached from ``xy_m`` (within its acceptance radius)."""
    return math.dist(target.xy_m, xy_m) <= max(target.acceptance_m, _SAME_POINT_M)


def _plan_of(start: Posture, targets: Sequence[_Target], cfg: _Config) -> waypoint_plan.WaypointPlan:
    caps = [t.cap_mps for t in targets]
    return waypoint_plan.plan_waypoints(
        [(start.x_m, start.y_m), *(t.xy_m for t in targets)],
        cfg.limits,
        start_heading_rad=start.theta_rad,
        leg_speeds_mps=caps,
        corner_tolerance_m=cfg.corner_tolerance_m,
        min_turn_speed_mps=min(MIN_TURN_SPEED_MPS, *caps),
        dt_s=cfg.dt_s,
    )


def _plan_error(err: TrajectoryError, start: Posture, targets: Sequence[_Target]) -> MissionPlanError:
    """The path generator's message with its waypoint numbers turned into item numbers."""
    labels = ["the start", *(f"item {t.seq}" for t in targets)]
    text = re.sub(r"\bwaypoint (\d+)", lambda m: labels[int(m.group(1))], str(err))
    return MissionPlanError(f"segment from ({start.x_m:.2f}, {start.y_m:.2f}): {text}")


# ---------------------------------------------------------------------------------------------- check


def _check_step(check: _Check, items: Sequence[MissionItem], cfg: _Config, budget: float) -> tuple[_Check, float]:
    """One piece of the start check (raises :class:`MissionPlanError` naming the item): (check, units)."""
    if check.stage == "items":
        return _check_items(check, items, cfg, budget)
    if check.planning is not None:
        return _check_planning(check, budget)
    if check.reading is None:  # the next segment, from where the previous one ended
        if check.scans and (check.scans[-1].complete or check.scans[-1].next_index >= len(items)):
            return check._replace(stage="done"), 1.0
        index, cap = (
            (check.first_index, cfg.limits.v_max_mps)
            if not check.scans
            else (
                check.scans[-1].next_index,
                check.scans[-1].cap_mps,
            )
        )
        check = check._replace(reading=_Reading(index, index, cap, (check.posture.x_m, check.posture.y_m)))
    reading, spent = _read(check.reading, items, cfg, budget)
    if reading.scan is None:
        return check._replace(reading=reading), spent
    # Building the plan's request copies the targets (about 0.1 us each).
    return _check_segment(check._replace(reading=None), reading, cfg), spent + 0.1 * len(reading.targets)


def _check_items(check: _Check, items: Sequence[MissionItem], cfg: _Config, budget: float) -> tuple[_Check, float]:
    """Each item valid for this vehicle and, with a position, within ``max_dist_m`` of home (or the start)."""
    i, spent = check.at, 0.0
    centre = cfg.home_xy_m if cfg.home_xy_m is not None else (check.posture.x_m, check.posture.y_m)
    while i < len(items) and (spent == 0.0 or spent < budget):
        try:
            validate_item(items[i], check.max_items)
            check_item_limits(items[i], cfg.origin, cfg.home_xy_m, centre, cfg.max_dist_m)
        except MissionItemError as err:
            raise MissionPlanError(err.reason) from None
        i, spent = i + 1, spent + _ITEM_UNITS
    if i < len(items):
        return check._replace(at=i), spent
    return check._replace(stage="segments", at=0), spent


def _check_segment(check: _Check, reading: _Reading, cfg: _Config) -> _Check:
    """A segment has been read: plan it from ``check.posture`` (if it drives anywhere)."""
    scan = reading.scan
    assert scan is not None
    if reading.same is not None:
        a, b = scan.targets[reading.same], scan.targets[reading.same + 1]
        raise MissionPlanError(
            f"items {a.seq} and {b.seq} are the same point ({a.xy_m[0]:.3f}, {a.xy_m[1]:.3f}) m: remove one "
            "or give the first a hold time"
        )
    targets, posture = scan.targets[reading.skipped :], check.posture
    check = check._replace(scans=(*check.scans, scan))
    if not targets:
        return check
    return check._replace(planning=_plan_of(posture, targets, cfg), planned=scan, targets=targets)


def _check_planning(check: _Check, budget: float) -> tuple[_Check, float]:
    assert check.planning is not None
    try:
        plan, spent = waypoint_plan.advance(check.planning, budget)
    except TrajectoryError as err:
        raise _plan_error(err, check.posture, check.targets) from None
    if plan.trajectory is None:
        return check._replace(planning=plan), spent
    end = plan.trajectory.end.posture
    return check._replace(planning=None, planned=None, targets=(), posture=end), spent


def start_run(
    items: Sequence[MissionItem],
    first_seq: int,
    pose: Posture,
    home_xy_m: tuple[float, float] | None,
    origin: Origin,
    limits: TrajectoryLimits,
    corner_tolerance_m: float,
    default_acceptance_m: float,
    dt_s: float,
    tick: int,
    max_dist_m: float = math.inf,
) -> MissionRun:
    """Plan a run of ``items`` from the item with seq ``first_seq``, the robot at ``pose`` (world ENU) at ``tick``.

    Checks every item (``max_dist_m`` [m]: the farthest a position may be from home, NAV_MAX_DIST) and plans
    every segment up front (see the module docstring for the budget): a mission that cannot be driven raises
    :class:`MissionPlanError` here, naming the item, when the check fits in this tick's budget, and ends the
    run with :class:`MissionFailed` in a later tick otherwise. Missions start at the cruise cap
    ``limits.v_max_mps``. ``corner_tolerance_m`` and ``default_acceptance_m`` [m]: NAV_CORNER_TOL and
    NAV_ACC_RAD; ``dt_s`` the control period [s]. The first :func:`mission_step` reports ``CurrentChanged``
    for the first item. The planning spent here counts against the next tick (``tick + 1``).
    """
    items = tuple(items)
    if not items:
        raise MissionPlanError("the mission is empty: upload one first")
    seqs = [item.seq for item in items]
    if first_seq not in seqs:
        raise MissionPlanError(f"no item {first_seq} in the mission (items {seqs[0]}..{seqs[-1]}): start from one")
    cfg = _Config(origin, home_xy_m, limits, corner_tolerance_m, default_acceptance_m, dt_s, max_dist_m)
    run = MissionRun(
        items=items,
        config=cfg,
        state=MISSION_STATE_ACTIVE,
        current_seq=first_seq,
        target_xy_m=None,
        segment=_Rest(pose, None),  # until the check has passed
        rest_posture=pose,
        check=_Check(seqs.index(first_seq), max(seqs) + 1, posture=pose),
        pending=(CurrentChanged(first_seq),),
    )
    return _continue_check(run, tick + 1, tick, raise_errors=True)


def _continue_check(run: MissionRun, tick: int, begin_tick: int, *, raise_errors: bool = False) -> MissionRun:
    """The start check, as far as ``tick``'s budget goes; when it has passed, the first segment begins at
    ``begin_tick``."""
    check, spent = run.check, 0.0
    budget = _budget(run, tick)
    try:
        while check is not None and check.stage != "done" and (spent < budget):
            check, units = _check_step(check, run.items, run.config, budget - spent)
            spent += units
    except MissionPlanError as err:
        if raise_errors:
            raise
        failed = run._replace(check=None, state=MISSION_STATE_NOT_STARTED, segment=_Rest(run.rest_posture, None))
        return _charge(failed, tick, spent)._replace(pending=(*run.pending, MissionFailed(str(err))))
    run = _charge(run, tick, spent)
    if check is None or check.stage != "done":
        return run._replace(check=check)
    return run._replace(check=None, scans=check.scans, segment=_Rest(run.rest_posture, begin_tick))


# ---------------------------------------------------------------------------------------------- step


def mission_step(run: MissionRun, tick: int, pose: Posture) -> tuple[MissionRun, ReferenceSample, tuple]:
    """Advance ``run`` to ``tick`` with the robot's estimated ``pose`` (world ENU).

    Returns the new run, the reference for this tick and the events (:data:`MissionEvent`, in order).
    """
    if run.check is not None:
        run = _continue_check(run, tick, tick)
    events: list[MissionEvent] = list(run.pending)
    run = run._replace(pending=())
    # Each transition consumes an item or ends a segment. At most MAX_TRANSITIONS per tick: a chain of zero
    # delays or already reached waypoints goes on in the next tick instead of stalling this one.
    for _ in range(MAX_TRANSITIONS):
        run, changed = _advance(run, tick, pose, events)
        if not changed:
            break
    return run, _reference(run, tick), tuple(events)


def _reference(run: MissionRun, tick: int) -> ReferenceSample:
    seg = run.segment
    if isinstance(seg, _Drive):
        return seg.trajectory.sample((tick - seg.t0_tick) * run.config.dt_s)
    p = run.rest_posture if isinstance(seg, _Planning) else seg.posture
    return ReferenceSample(p.x_m, p.y_m, p.theta_rad, 0.0, 0.0, 0.0, 0.0)


def _advance(run: MissionRun, tick: int, pose: Posture, events: list) -> tuple[MissionRun, bool]:
    """One transition, if one is due at ``tick``: (run, whether something changed)."""
    seg = run.segment
    if isinstance(seg, _Rest):
        if seg.until_tick is None or tick < seg.until_tick:
            return run, False
        if seg.reached_seq is not None:
            events.append(ItemReached(seg.reached_seq))
        return _begin(run, tick, pose, events), True
    if isinstance(seg, _Planning):
        return _continue_planning(run, tick, events)
    t_s = (tick - seg.t0_tick) * run.config.dt_s
    ended = t_s >= seg.trajectory.duration_s
    reached = seg.reached
    # In order: a target qualifying means the robot is past the ones before it too. Only targets whose pass
    # time has come can qualify before the end.
    last = len(seg.targets) - 1 if ended else bisect_right(seg.pass_times_s, t_s) - 1
    for j in range(last, seg.reached - 1, -1):
        target = seg.targets[j]
        if ended or math.dist(target.xy_m, pose[:2]) <= target.acceptance_m:
            reached = j + 1
            break
    for j in range(seg.reached, reached):
        run = _reach(run, seg.targets, j, events)
    run = run._replace(segment=seg._replace(reached=reached))
    if not ended:
        return run, reached != seg.reached
    run = run._replace(rest_posture=seg.trajectory.end.posture)
    if seg.later:
        return _start_drive(run, seg.later, seg.hold_s, seg.complete, tick, pose, events), True
    return _end_segment(run, seg.hold_s, seg.complete, tick, events), True


def _reach(run: MissionRun, targets: Sequence[_Target], j: int, events: list) -> MissionRun:
    events.append(ItemReached(targets[j].seq))
    events.extend(targets[j].after)
    if j + 1 < len(targets):
        return _set_current(run, targets[j + 1].seq, targets[j + 1].xy_m, events)
    return run


def _set_current(run: MissionRun, seq: int, target_xy_m: tuple[float, float] | None, events: list) -> MissionRun:
    if seq != run.current_seq:
        events.append(CurrentChanged(seq))
    return run._replace(current_seq=seq, target_xy_m=target_xy_m)


def _end_segment(run: MissionRun, hold_s: float, complete: bool, tick: int, events: list) -> MissionRun:
    if hold_s > 0.0:
        return run._replace(segment=_Rest(run.rest_posture, tick + _ticks(hold_s, run.config.dt_s)))
    if complete:
        events.append(MissionComplete())
        return run._replace(state=MISSION_STATE_COMPLETE, target_xy_m=None, segment=_Rest(run.rest_posture, None))
    return run._replace(segment=_Rest(run.rest_posture, tick))  # the next segment begins this tick


def _begin(run: MissionRun, tick: int, pose: Posture, events: list) -> MissionRun:
    """Begin the next segment (read by the check), from ``pose``.

    Leading targets already reached from ``pose`` are reported reached, at most MAX_TRANSITIONS of them per
    tick (``run.skipped``: how many of this segment's are so far).
    """
    if run.next_scan >= len(run.scans):
        return _end_segment(run, 0.0, True, tick, events)
    scan, n_skip = run.scans[run.next_scan], run.skipped
    if n_skip == 0:
        events.extend(scan.before)
    if scan.delay_seq is not None:
        run = _set_current(run._replace(next_scan=run.next_scan + 1), scan.delay_seq, None, events)
        until = tick + _ticks(scan.delay_s, run.config.dt_s)
        return run._replace(segment=_Rest(run.rest_posture, until, scan.delay_seq))
    targets, limit = scan.targets, n_skip + MAX_TRANSITIONS
    while n_skip < len(targets) and _already_at(targets[n_skip], (pose.x_m, pose.y_m)):
        if n_skip == limit:  # more of them: go on in the next tick
            return run._replace(skipped=n_skip, segment=_Rest(run.rest_posture, tick + 1))
        run = _set_current(run, targets[n_skip].seq, targets[n_skip].xy_m, events)
        run = _reach(run, targets, n_skip, events)
        n_skip += 1
    run = run._replace(next_scan=run.next_scan + 1, skipped=0)
    if n_skip < len(scan.targets):
        return _start_drive(run, scan.targets[n_skip:], scan.hold_s, scan.complete, tick, pose, events)
    return _end_segment(run, scan.hold_s, scan.complete, tick, events)


def _start_drive(
    run: MissionRun,
    targets: tuple[_Target, ...],
    hold_s: float,
    complete: bool,
    tick: int,
    pose: Posture,
    events: list,
) -> MissionRun:
    """Plan a drive through ``targets`` from ``pose`` (it starts in the tick its planning ends)."""
    run = _set_current(run, targets[0].seq, targets[0].xy_m, events)
    planning = _Planning(_plan_of(pose, targets, run.config), pose, targets, (), hold_s, complete, False)
    run, _ = _continue_planning(run._replace(segment=planning), tick, events)
    return run


def _continue_planning(run: MissionRun, tick: int, events: list) -> tuple[MissionRun, bool]:
    """The drive's trajectory as far as the tick's budget goes: (run, whether the drive started).

    If the corners cannot be cut from here (the robot is not where the plan expected), it drives to the
    first target and goes on from there.
    """
    seg = run.segment
    assert isinstance(seg, _Planning)
    budget = _budget(run, tick)
    if budget <= 0.0:
        return run, False
    try:
        plan, spent = waypoint_plan.advance(seg.plan, budget)
    except TrajectoryError as err:
        error = _plan_error(err, seg.pose, seg.targets)
        if seg.fallback or len(seg.targets) == 1:
            return _fail(run, f"{error}", events), True
        text = f"{error}: stopping at item {seg.targets[0].seq} first"
        events.append(MissionText(mavlink.MAV_SEVERITY_WARNING, text))
        # One leg from rest to rest always fits (the target is farther than _SAME_POINT_M: not skipped).
        first = _plan_of(seg.pose, seg.targets[:1], run.config)
        fallback = seg._replace(plan=first, targets=seg.targets[:1], later=seg.targets[1:], fallback=True)
        return _continue_planning(_charge(run._replace(segment=fallback), tick, 1.0), tick, events)
    run = _charge(run, tick, spent)
    if plan.trajectory is None:
        return run._replace(segment=seg._replace(plan=plan)), False
    traj = plan.trajectory
    drive = _Drive(traj, tick, seg.targets, traj.pass_times_s[1:], 0, seg.later, seg.hold_s, seg.complete)
    return run._replace(segment=drive), True


def _fail(run: MissionRun, reason: str, events: list) -> MissionRun:
    events.append(MissionFailed(reason))
    return run._replace(state=MISSION_STATE_NOT_STARTED, target_xy_m=None, segment=_Rest(run.rest_posture, None))
