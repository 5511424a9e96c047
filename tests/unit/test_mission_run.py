"""Mission executor: a robot that follows the reference exactly reaches every item, in order, once each."""

from __future__ import annotations

import itertools
import math
import tracemalloc
from typing import NamedTuple

import pytest

from firmware.common.core import mission_run
from firmware.common.core.mission import MissionItem, MissionPlanError
from firmware.common.core.mission_run import (
    CurrentChanged,
    ItemReached,
    MissionComplete,
    MissionFailed,
    MissionRun,
    MissionText,
    mission_step,
    start_run,
)
from firmware.common.core.tracking_error import Posture
from firmware.common.core.trajectory import ReferenceSample, TrajectoryLimits
from firmware.common.core.vehicle_api import MISSION_STATE_ACTIVE, MISSION_STATE_COMPLETE, MISSION_STATE_NOT_STARTED
from firmware.common.core.waypoint_plan import UNIT_COST, waypoint_trajectory
from protocol.geo import Origin

NAN = float("nan")
DT_S = 0.01
LIMITS = TrajectoryLimits()
ORIGIN = Origin(47.397742, 8.545594, 488.0)
ACCEPT_M = 0.2
CORNER_M = 0.1
START = Posture(0.0, 0.0, 0.0)


def wp(seq: int, east_m: float, north_m: float, hold_s: float = 0.0, radius_m: float = NAN) -> MissionItem:
    """A NAV_WAYPOINT in LOCAL_NED (x north, y east, m * 1e4)."""
    return MissionItem(seq, 1, 16, param1=hold_s, param2=radius_m, x=round(north_m * 1e4), y=round(east_m * 1e4))


def delay(seq: int, seconds: float) -> MissionItem:
    return MissionItem(seq, 2, 93, param1=seconds, param2=NAN, param3=NAN, param4=NAN)


def speed(seq: int, mps: float) -> MissionItem:
    return MissionItem(seq, 2, 178, param1=1.0, param2=mps, param3=-1.0)


def rtl(seq: int) -> MissionItem:
    return MissionItem(seq, 2, 20)


def start(items, pose: Posture = START, home=(0.0, 0.0), first_seq: int = 0, tick: int = 0) -> MissionRun:
    return start_run(items, first_seq, pose, home, ORIGIN, LIMITS, CORNER_M, ACCEPT_M, DT_S, tick)


class Tick(NamedTuple):
    tick: int
    pose: Posture  # what the executor was given
    ref: ReferenceSample
    events: tuple


def follow(run: MissionRun, pose: Posture = START, tick: int = 0, extra_ticks: int = 100) -> list[Tick]:
    """Step until complete (plus ``extra_ticks``), feeding back the reference's posture as the robot's pose."""
    log, left = [], extra_ticks
    for _ in range(200_000):
        run, ref, events = mission_step(run, tick, pose)
        log.append(Tick(tick, pose, ref, events))
        pose, tick = ref.posture, tick + 1
        if run.state == MISSION_STATE_COMPLETE:
            left -= 1
            if left < 0:
                break
    assert run.state == MISSION_STATE_COMPLETE
    return log


def events_of(log: list[Tick], kind: type) -> list[tuple[int, object]]:
    return [(t.tick, e) for t in log for e in t.events if isinstance(e, kind)]


def reached(log: list[Tick]) -> list[int]:
    return [e.seq for _, e in events_of(log, ItemReached)]


def rest_spans(log: list[Tick]) -> list[tuple[int, int, float, float]]:
    """(first tick, last tick, x, y) of each run of consecutive samples at rest at one point."""
    spans: list[list] = []
    for t in log:
        r = t.ref
        if r.v_mps == 0.0 and r.w_radps == 0.0:
            if spans and spans[-1][1] == t.tick - 1 and (spans[-1][2], spans[-1][3]) == (r.x_m, r.y_m):
                spans[-1][1] = t.tick
                continue
            spans.append([t.tick, t.tick, r.x_m, r.y_m])
    return [tuple(s) for s in spans]


SQUARE = [wp(0, 3.0, 0.0), wp(1, 3.0, 3.0), wp(2, 0.0, 3.0), wp(3, 0.0, 0.0)]


# ---------------------------------------------------------------------------------------------- square


def test_a_square_is_driven_in_order_reaching_each_waypoint_once() -> None:
    log = follow(start(SQUARE))
    assert reached(log) == [0, 1, 2, 3]
    assert len(events_of(log, MissionComplete)) == 1
    assert [e.seq for _, e in events_of(log, CurrentChanged)] == [0, 1, 2, 3]
    for tick, event in events_of(log, ItemReached):
        at = next(t for t in log if t.tick == tick)
        x, y = SQUARE[event.seq].y / 1e4, SQUARE[event.seq].x / 1e4
        assert math.dist(at.pose[:2], (x, y)) <= ACCEPT_M
        # ...and not before the reference passed the waypoint: it is within the cut of it, not ahead of it.
        assert math.dist((at.ref.x_m, at.ref.y_m), (x, y)) <= CORNER_M + LIMITS.v_max_mps * DT_S
    final = log[-1].ref
    assert math.hypot(final.x_m, final.y_m) < 1e-9 and final.v_mps == 0.0


def test_the_reference_is_one_continuous_trajectory_through_the_corners() -> None:
    log = follow(start(SQUARE))
    steps = [math.dist(a.ref[:2], b.ref[:2]) for a, b in itertools.pairwise(log)]
    assert max(steps) <= LIMITS.v_max_mps * DT_S + 1e-9
    dv = [abs(b.ref.v_mps - a.ref.v_mps) for a, b in itertools.pairwise(log)]
    assert max(dv) <= LIMITS.a_max_mps2 * DT_S + 1e-9
    # Corners are cut at speed: the robot stops only at the start and at the end.
    spans = rest_spans(log)
    assert len(spans) == 2
    assert all(t.ref.v_mps > 0.05 for t in log if 200 < t.tick < spans[-1][0] - 200)


def test_the_reference_stays_at_rest_after_completion() -> None:
    run = start(SQUARE)
    log = follow(run, extra_ticks=500)
    done = [t for t in log if t.tick >= events_of(log, MissionComplete)[0][0]]
    assert len(done) > 500
    assert {(t.ref.x_m, t.ref.y_m, t.ref.theta_rad, t.ref.v_mps, t.ref.w_radps) for t in done} == {
        (done[0].ref.x_m, done[0].ref.y_m, done[0].ref.theta_rad, 0.0, 0.0)
    }
    assert all(t.events == () for t in done[1:])


def test_runs_are_deterministic() -> None:
    a, b = follow(start(SQUARE)), follow(start(SQUARE))
    assert [(t.ref, t.events) for t in a] == [(t.ref, t.events) for t in b]


def test_a_run_can_start_at_a_later_item_and_tick() -> None:
    pose = Posture(3.0, 3.0, math.pi)  # at item 1, facing item 2
    log = follow(start(SQUARE, pose=pose, first_seq=2, tick=1000), pose=pose, tick=1000)
    assert reached(log) == [2, 3]
    assert log[0].events[0] == CurrentChanged(2)


# ---------------------------------------------------------------------------------------------- holds, delays


@pytest.mark.parametrize("hold_s", [0.5, 2.0, 1.234])
def test_a_waypoint_hold_keeps_the_reference_at_rest_for_its_time(hold_s: float) -> None:
    items = [wp(0, 2.0, 0.0, hold_s=hold_s), wp(1, 2.0, 2.0)]
    log = follow(start(items))
    assert reached(log) == [0, 1]
    first, last, x, y = rest_spans(log)[1]
    assert (x, y) == pytest.approx((2.0, 0.0), abs=1e-9)
    assert last - first == math.ceil(hold_s / DT_S - 1e-9)
    assert events_of(log, ItemReached)[0][0] == first  # reached on arrival, then held


@pytest.mark.parametrize("delay_s", [0.0, 1.5])
def test_a_delay_keeps_the_reference_at_rest_and_is_reached_when_it_ends(delay_s: float) -> None:
    items = [wp(0, 2.0, 0.0), delay(1, delay_s), wp(2, 2.0, 2.0)]
    log = follow(start(items))
    assert reached(log) == [0, 1, 2]
    spans = rest_spans(log)
    first, last, x, y = spans[1]
    assert (x, y) == pytest.approx((2.0, 0.0), abs=1e-6)
    assert last - first == round(delay_s / DT_S)
    ticks = dict((e.seq, tick) for tick, e in events_of(log, ItemReached))
    assert ticks[1] - ticks[0] == round(delay_s / DT_S)
    current = [(tick, e.seq) for tick, e in events_of(log, CurrentChanged)]
    assert (ticks[0], 1) in current  # the delay becomes current when the robot stops


def test_a_nan_hold_is_no_hold_and_a_nan_radius_is_the_default() -> None:
    items = [wp(0, 2.0, 0.0, hold_s=NAN, radius_m=NAN), wp(1, 2.0, 2.0, hold_s=NAN, radius_m=0.0)]
    log = follow(start(items))
    assert reached(log) == [0, 1]
    assert len(rest_spans(log)) == 2  # start and end only


# ---------------------------------------------------------------------------------------------- speed, RTL


def peak_speed(items) -> float:
    return max(t.ref.v_mps for t in follow(start(items)))


def test_do_change_speed_lowers_the_peak_reference_speed_of_the_legs_after_it() -> None:
    plain = [wp(0, 4.0, 0.0), wp(1, 4.0, 4.0)]
    slow = [speed(0, 0.2), wp(1, 4.0, 0.0), wp(2, 4.0, 4.0)]
    assert peak_speed(plain) == pytest.approx(LIMITS.v_max_mps)
    assert peak_speed(slow) == pytest.approx(0.2)
    # A change between two waypoints caps only the legs after it.
    log = follow(start([wp(0, 4.0, 0.0), speed(1, 0.2), wp(2, 4.0, 4.0)]))
    second_leg = [t.ref.v_mps for t in log if t.ref.y_m > 1.0]
    first_leg = [t.ref.v_mps for t in log if t.ref.x_m < 3.0 and t.ref.y_m < 0.01]
    assert max(first_leg) == pytest.approx(LIMITS.v_max_mps) and max(second_leg) == pytest.approx(0.2)
    texts = [e.text for _, e in events_of(log, MissionText)]
    assert texts == ["item 1: speed 0.2 m/s"]


def test_a_speed_above_the_limit_is_clamped_with_a_text() -> None:
    log = follow(start([speed(0, 3.0), wp(1, 3.0, 0.0)]))
    assert max(t.ref.v_mps for t in log) == pytest.approx(LIMITS.v_max_mps)
    (_, text), *_ = events_of(log, MissionText)
    assert "item 0" in text.text and "limited to 0.5 m/s" in text.text


def test_rtl_drives_home_and_completes() -> None:
    home = (0.0, 3.0)
    items = [wp(0, 3.0, 0.0), wp(1, 3.0, 3.0), rtl(2), wp(3, 9.0, 9.0)]
    log = follow(start(items, home=home))
    assert reached(log) == [0, 1, 2]  # nothing after the RTL
    final = log[-1].ref
    assert (final.x_m, final.y_m) == pytest.approx(home, abs=1e-9)
    assert events_of(log, ItemReached)[-1][0] == events_of(log, MissionComplete)[0][0]


def test_rtl_when_the_last_waypoint_is_home_is_reached_with_it() -> None:
    log = follow(start([*SQUARE, rtl(4)], home=(0.0, 0.0)))
    assert reached(log) == [0, 1, 2, 3, 4]


# ---------------------------------------------------------------------------------------------- skips, lag


def test_a_waypoint_at_the_current_position_is_skipped_as_reached() -> None:
    log = follow(start([wp(0, 0.0, 0.0), wp(1, 2.0, 0.0)]))
    assert log[0].events[:3] == (CurrentChanged(0), ItemReached(0), CurrentChanged(1))
    assert reached(log) == [0, 1]


def test_unsupported_do_items_are_skipped_with_a_text_naming_them() -> None:
    camera = MissionItem(1, 2, 2000, param1=NAN)
    log = follow(start([wp(0, 2.0, 0.0), camera, wp(2, 2.0, 2.0)]))
    assert reached(log) == [0, 2]
    texts = [(tick, e.text) for tick, e in events_of(log, MissionText)]
    assert len(texts) == 1 and "item 1" in texts[0][1] and "skipped" in texts[0][1]
    assert texts[0][0] == events_of(log, ItemReached)[0][0]  # said when the robot gets there


def test_a_robot_that_lags_reaches_items_only_when_close_or_at_the_segment_end() -> None:
    run = start([wp(0, 2.0, 0.0), wp(1, 2.0, 2.0)])
    stuck = START
    events, tick = [], 0
    while run.state == MISSION_STATE_ACTIVE:
        run, ref, ev = mission_step(run, tick, stuck)
        events.extend((tick, e) for e in ev if isinstance(e, ItemReached | MissionComplete))
        tick += 1
    # The robot never moved: both are "reached" when the reference comes to rest at the end, in order.
    assert [e for _, e in events] == [ItemReached(0), ItemReached(1), MissionComplete()]
    assert len({t for t, _ in events}) == 1
    assert math.dist((ref.x_m, ref.y_m), (2.0, 2.0)) < 1e-9


def test_the_next_segment_starts_from_where_the_robot_actually_is() -> None:
    run = start([wp(0, 2.0, 0.0, hold_s=0.5), wp(1, 2.0, 2.0)])
    short_of_item_0 = Posture(1.95, 0.0, 0.0)  # stopped 5 cm short, within the acceptance radius
    pose, tick, holding = START, 0, False
    while True:
        run, ref, events = mission_step(run, tick, short_of_item_0 if holding else pose)
        if CurrentChanged(1) in events:
            break
        holding = holding or ItemReached(0) in events
        pose, tick = ref.posture, tick + 1
    # Item 1's trajectory begins at rest where the robot is, not where the reference stopped.
    assert (ref.x_m, ref.y_m, ref.v_mps) == (1.95, 0.0, 0.0)
    assert run.target_xy_m == pytest.approx((2.0, 2.0))


# ---------------------------------------------------------------------------------------------- plan errors


@pytest.mark.parametrize(
    ("items", "home", "match"),
    [
        ([], (0.0, 0.0), "empty"),
        ([wp(0, 3.0, 0.0), wp(1, 0.0, 0.0)], None, "item 0 .*reverses direction"),
        ([wp(0, 3.0, 0.0), wp(1, 3.0, 0.0)], None, "items 0 and 1 are the same point"),
        ([wp(0, 3.0, 0.0), rtl(1)], None, "item 1: RETURN_TO_LAUNCH needs a home"),
        ([MissionItem(0, 7, 16, x=10000, y=0)], None, "item 0: LOCAL_OFFSET_NED"),
        ([wp(0, 3.0, 0.0), wp(1, 3.0, 0.02), wp(2, 6.0, 0.02)], None, "item 0 .* item 1 .*too short"),  # a 2 cm jog
        ([MissionItem(0, 4, 16)], None, "item 0: frame 4"),
    ],
)
def test_missions_that_cannot_be_driven_fail_before_moving(items, home, match: str) -> None:
    with pytest.raises(MissionPlanError, match=match) as info:
        start(items, home=home)
    assert "\n" not in str(info.value)


def test_a_first_seq_outside_the_mission_is_refused() -> None:
    with pytest.raises(MissionPlanError, match="no item 7"):
        start(SQUARE, first_seq=7)


def test_the_same_point_twice_is_fine_with_a_hold_between() -> None:
    log = follow(start([wp(0, 2.0, 0.0, hold_s=1.0), wp(1, 2.0, 0.0), wp(2, 2.0, 2.0)]))
    assert reached(log) == [0, 1, 2]


def test_a_corner_that_cannot_be_cut_from_the_actual_pose_is_driven_to_and_stopped_at() -> None:
    items = [wp(0, 2.0, 0.0, hold_s=0.5), wp(1, 4.0, 0.0, radius_m=0.01), wp(2, 4.0, 2.0)]
    run = start(items)  # planned from item 0: a 2 m leg to item 1 easily fits the corner there
    displaced = Posture(3.97, 0.0, 0.0)  # pushed during the hold to 3 cm before item 1: no room to turn
    pose, tick, holding, log = START, 0, False, []
    while run.state == MISSION_STATE_ACTIVE and tick < 100_000:
        run, ref, events = mission_step(run, tick, displaced if holding else pose)
        log.append(Tick(tick, pose, ref, events))
        holding = (holding or ItemReached(0) in events) and CurrentChanged(1) not in events
        pose, tick = ref.posture, tick + 1
    assert reached(log) == [0, 1, 2]
    (_, warning), *_ = events_of(log, MissionText)
    assert "stopping at item 1 first" in warning.text and "item 1" in warning.text
    # It came to rest at item 1 before turning to item 2.
    assert any(x == pytest.approx(4.0) and y == pytest.approx(0.0) for _, _, x, y in rest_spans(log))


# ---------------------------------------------------------------------------------------------- far and long

BUDGET = mission_run.PLAN_UNITS_PER_TICK
# The most one step may overrun the budget by: a step of the planner, or an O(waypoints) one for 500 of them.
LARGEST_STEP = max(max(UNIT_COST.values()), 500 * UNIT_COST["args"], 500 * 0.1)
MB = 2**20


def steps(run: MissionRun, ticks: int, tick: int = 0, pose: Posture = START):
    """Step ``ticks`` ticks from ``tick`` feeding the reference back as the pose: (run, [(tick, ref, events)])."""
    log = []
    for k in range(tick, tick + ticks):
        run, ref, events = mission_step(run, k, pose)
        log.append((k, ref, events, run.spent))
        pose = ref.posture
    return run, log


def planning_per_tick(log) -> list[float]:
    return [units for k, _, _, (spent_tick, units) in log if spent_tick == k]


def zigzag_items(n: int, leg_m: float, turn_deg: float) -> list[MissionItem]:
    items, heading, x, y = [], 0.0, 0.0, 0.0
    for i in range(n):
        x, y = x + leg_m * math.cos(heading), y + leg_m * math.sin(heading)
        items.append(wp(i, x, y))
        heading += math.radians(turn_deg if i % 2 else -turn_deg)
    return items


@pytest.mark.parametrize("distance_m", [1_000.0, 10_000.0])
def test_a_far_waypoint_is_planned_within_the_budget_and_memory_bound(distance_m: float) -> None:
    tracemalloc.start()
    try:
        run = start_run([wp(0, distance_m, 0.0)], 0, START, (0.0, 0.0), ORIGIN, LIMITS, CORNER_M, ACCEPT_M, DT_S,
                        0, max_dist_m=20_000.0)  # fmt: skip
        run, log = steps(run, 200)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 10 * MB, f"{peak / MB:.1f} MB"  # the bound on a far mission's memory
    assert max(planning_per_tick(log)) <= BUDGET + LARGEST_STEP
    assert log[-1][1].v_mps > 0.0 and run.target_xy_m == pytest.approx((distance_m, 0.0))


def test_a_500_waypoint_mission_is_checked_over_several_ticks_then_flown_as_one_trajectory() -> None:
    items = zigzag_items(500, 2.0, 60.0)
    run = start(items)
    assert run.checking, "500 waypoints do not fit one tick's planning"
    assert run.spent[1] <= BUDGET + LARGEST_STEP
    run, log = steps(run, 3000)
    assert max(planning_per_tick(log)) <= BUDGET + LARGEST_STEP
    moving = [k for k, ref, _, _ in log if ref.v_mps > 0.0]
    assert moving and moving[0] > 10, "the reference rests while the plan is computed"
    # The drive is the trajectory through all 500 waypoints, the same as planned in one call.
    points = [(0.0, 0.0), *((i.y / 1e4, i.x / 1e4) for i in items)]
    whole = waypoint_trajectory(points, LIMITS, 0.0, leg_speeds_mps=[LIMITS.v_max_mps] * 500,
                                corner_tolerance_m=CORNER_M, dt_s=DT_S)  # fmt: skip
    for k, ref, _, _ in log[moving[0] :: 97]:
        assert ref == whole.sample((k - moving[0] + 1) * DT_S)


def test_an_item_beyond_the_distance_limit_refuses_the_start_naming_it_and_the_limit() -> None:
    items = [wp(0, 3.0, 0.0), wp(1, 3.0, 1200.0)]
    with pytest.raises(MissionPlanError, match=r"item 1: 1,200 m from home, beyond NAV_MAX_DIST 1000 m"):
        start_run(items, 0, START, (0.0, 0.0), ORIGIN, LIMITS, CORNER_M, ACCEPT_M, DT_S, 0, max_dist_m=1000.0)


def test_a_long_mission_whose_check_fails_late_ends_with_mission_failed() -> None:
    items = [*zigzag_items(499, 2.0, 60.0), wp(499, 3.0, 1500.0)]
    run = start_run(items, 0, START, (0.0, 0.0), ORIGIN, LIMITS, CORNER_M, ACCEPT_M, DT_S, 0, max_dist_m=1000.0)
    assert run.checking
    run, log = steps(run, 200)
    failed = [(k, e) for k, _, events, _ in log for e in events if isinstance(e, MissionFailed)]
    assert len(failed) == 1 and "item 499" in failed[0][1].reason and "NAV_MAX_DIST" in failed[0][1].reason
    assert run.state == MISSION_STATE_NOT_STARTED
    assert all(ref.v_mps == 0.0 and (ref.x_m, ref.y_m) == (0.0, 0.0) for _, ref, _, _ in log), "it never moved"


@pytest.mark.parametrize("item", [delay(1, 1e9), wp(1, 3.0, 3.0, hold_s=3.4e38)], ids=["delay 1e9 s", "hold 3.4e38 s"])
def test_an_enormous_delay_or_hold_is_a_long_rest_not_a_crash(item: MissionItem) -> None:
    run = start([wp(0, 3.0, 0.0), item, wp(2, 0.0, 0.0)])
    run, log = steps(run, 4000)
    assert run.state == MISSION_STATE_ACTIVE
    rest = run.segment
    assert rest.until_tick is not None and rest.until_tick > 10**10
    _, ref, _, _ = log[-1]
    assert ref.v_mps == 0.0


def test_a_chain_of_zero_delays_and_reached_waypoints_spreads_over_ticks() -> None:
    items = [delay(i, 0.0) for i in range(250)] + [wp(250 + i, 0.0, 0.0) for i in range(250)]
    run, log = steps(start([*items, wp(500, 1.0, 0.0)]), 60)
    per_tick = [sum(isinstance(e, ItemReached) for e in events) for _, _, events, _ in log]
    # At most MAX_TRANSITIONS transitions a tick, and a segment's waypoints already reached end the tick after
    # MAX_TRANSITIONS of them.
    assert max(per_tick) <= 2 * mission_run.MAX_TRANSITIONS
    assert sum(per_tick) == 500 and run.state == MISSION_STATE_ACTIVE
