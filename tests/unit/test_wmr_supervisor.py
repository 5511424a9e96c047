"""The wmr supervisor: pre-arm checks, every mode request and its guards, and missions driven to the end.

Plain numbers: a context with the pose the test chooses; missions are real MissionItems.
"""

from __future__ import annotations

import math

import pytest

from firmware.common.core.mission import MissionItem
from firmware.common.core.tracking_error import Posture
from firmware.common.core.vehicle_api import (
    MISSION_STATE_ACTIVE,
    MISSION_STATE_COMPLETE,
    MISSION_STATE_NO_MISSION,
    MISSION_STATE_NOT_STARTED,
)
from firmware.wmr.core import supervisor as sv
from protocol import modes

DT = 0.001
NAV = sv.NavSettings()
NAN = math.nan


ORIGIN_POSE = Posture(0.0, 0.0, 0.0)


def ctx(tick=1000, pose=ORIGIN_POSE, v=0.0, w=0.0, sensors_ok=True, bias_ready=True) -> sv.TickContext:
    return sv.TickContext(tick, pose, v, w, sensors_ok, bias_ready, DT)


def local_waypoint(seq: int, north_m: float, east_m: float, hold_s: float = 0.0) -> MissionItem:
    """NAV_WAYPOINT in MAV_FRAME_LOCAL_NED (x north, y east, metres x 1e4 on the wire)."""
    return MissionItem(
        seq=seq, frame=1, command=16, current=int(seq == 0), autocontinue=1,
        param1=hold_s, param2=NAN, param3=NAN, param4=NAN,
        x=round(north_m * 1e4), y=round(east_m * 1e4), z=0.0, mission_type=0,
    )  # fmt: skip


SQUARE = tuple(local_waypoint(i, n, e) for i, (n, e) in enumerate([(0.0, 1.0), (1.0, 1.0), (1.0, 0.0), (0.0, 0.0)]))


def booted() -> sv.Supervisor:
    return sv.initial_supervisor(Posture(0.0, 0.0, 0.0), scenario=False)


def test_boots_disarmed_in_hold_and_scenario_boots_armed():
    sup = booted()
    assert (sup.mode, sup.armed, sup.mission_state) == (modes.HOLD, False, MISSION_STATE_NO_MISSION)
    scenario = sv.initial_supervisor(Posture(0.0, 0.0, 0.0), scenario=True)
    assert (scenario.mode, scenario.armed) == (modes.SCENARIO, True)


@pytest.mark.parametrize(
    ("context", "reason"),
    [
        (ctx(sensors_ok=False), "encoder or gyro"),
        (ctx(bias_ready=False), "gyro bias"),
        (ctx(v=0.3), "moving"),
    ],
)
def test_prearm_checks_refuse_with_a_reason_and_change_nothing(context, reason):
    sup = booted()
    new, refused = sv.request_arm(sup, context, NAV, force=False)
    assert refused is not None and refused.startswith("PreArm:") and reason in refused
    assert new == sup


def test_force_arm_skips_the_checks():
    sup, refused = sv.request_arm(booted(), ctx(sensors_ok=False), NAV, force=True)
    assert refused is None and sup.armed


def test_arming_sets_a_missing_home_and_holds_where_it_stands():
    pose = Posture(1.0, 2.0, 0.5)
    sup, refused = sv.request_arm(booted()._replace(home_xy_m=None), ctx(pose=pose), NAV, force=False)
    assert refused is None and sup.armed and sup.home_xy_m == (1.0, 2.0) and sup.hold == pose
    _, reference, _ = sv.reference_for_tick(sup, 1001, pose)
    assert (reference.x_m, reference.y_m, reference.theta_rad, reference.v_mps) == (1.0, 2.0, 0.5, 0.0)


def test_mission_mode_needs_a_mission():
    sup, refused, events = sv.request_mode(booted(), modes.MISSION, ctx(), NAV)
    assert "needs a mission" in refused and sup.mode is modes.HOLD and events == ()
    sup, events = sv.replace_mission(booted(), SQUARE)
    assert sup.mission_state == MISSION_STATE_NOT_STARTED
    sup, refused, _ = sv.request_mode(sup, modes.MISSION, ctx(), NAV)
    assert refused is None and sup.mode is modes.MISSION and sup.run is None  # starts when armed


def test_arm_in_mission_without_mission_is_refused():
    sup = booted()._replace(mode=modes.MISSION)
    _, refused = sv.request_arm(sup, ctx(), NAV, force=False)
    assert "no mission" in refused


def test_home_is_where_it_boots():
    assert sv.initial_supervisor(Posture(1.0, -2.0, 0.3), scenario=False).home_xy_m == (1.0, -2.0)


def test_return_needs_home_and_armed():
    _, refused, _ = sv.request_mode(booted()._replace(home_xy_m=None), modes.RETURN, ctx(), NAV)
    assert "home" in refused
    sup, _ = sv.set_home(booted(), (0.0, 0.0), ctx(), NAV)
    _, refused, _ = sv.request_mode(sup, modes.RETURN, ctx(), NAV)
    assert "armed" in refused


def test_failsafe_latches_disarmed_and_refuses_everything():
    sup, _ = sv.request_arm(booted(), ctx(), NAV, force=False)
    sup = sv.enter_failsafe(sup)
    assert (sup.mode, sup.armed) == (modes.FAILSAFE, False)
    assert "Failsafe" in sv.request_arm(sup, ctx(), NAV, force=False)[1]
    assert "Failsafe" in sv.request_mode(sup, modes.HOLD, ctx(), NAV)[1]
    assert "Failsafe" in sv.request_mission_start(sv.replace_mission(sup, SQUARE)[0], 0, ctx(), NAV)[1]


def test_mission_start_of_a_missing_item_is_refused():
    sup, _ = sv.replace_mission(booted(), SQUARE)
    new, refused, _ = sv.request_mission_start(sup, 7, ctx(), NAV)
    assert "no item 7" in refused and new == sup


def drive(sup: sv.Supervisor, tick: int, max_ticks: int) -> tuple[sv.Supervisor, list[sv.Event], int]:
    """Feed the reference's own posture back as the estimate (perfect tracking) until Hold."""
    pose = Posture(0.0, 0.0, 0.0)
    events: list[sv.Event] = []
    for tick in range(tick, tick + max_ticks):  # noqa: B020 - the last tick is returned
        sup, reference, new = sv.reference_for_tick(sup, tick, pose)
        events.extend(new)
        pose = reference.posture
        if sup.mode is modes.HOLD:
            break
    return sup, events, tick


def test_a_square_mission_runs_to_complete_and_holds_at_its_end():
    sup, _ = sv.replace_mission(booted(), SQUARE)
    sup, refused = sv.request_arm(sup, ctx(), NAV, force=False)
    assert refused is None
    sup, refused, events = sv.request_mission_start(sup, 0, ctx(), NAV)
    assert refused is None and sup.mode is modes.MISSION and sup.mission_state == MISSION_STATE_ACTIVE
    sup, events, _ = drive(sup, 1001, 200_000)
    reached = [e.seq for e in events if e.kind == "item_reached"]
    assert reached == [0, 1, 2, 3]
    assert sup.mode is modes.HOLD and sup.mission_state == MISSION_STATE_COMPLETE
    assert any(e.kind == "text" and "complete" in e.text for e in events)
    assert math.hypot(sup.hold.x_m, sup.hold.y_m) < 1e-6  # the square ends where it started


def test_return_drives_home_then_holds():
    sup, _ = sv.request_arm(booted(), ctx(), NAV, force=False)  # home (0, 0)
    away = Posture(2.0, 1.0, 0.0)
    sup, refused, _ = sv.request_mode(sup, modes.RETURN, ctx(pose=away), NAV)
    assert refused is None and sup.mode is modes.RETURN
    pose = away
    for tick in range(1001, 100_000):
        sup, reference, _ = sv.reference_for_tick(sup, tick, pose)
        pose = reference.posture
        if sup.mode is modes.HOLD:
            break
    assert sup.mode is modes.HOLD and math.hypot(pose.x_m, pose.y_m) < 1e-6


def test_replacing_a_running_mission_stops_it():
    sup, _ = sv.replace_mission(booted(), SQUARE)
    sup, _ = sv.request_arm(sup, ctx(), NAV, force=False)
    sup, _, _ = sv.request_mission_start(sup, 0, ctx(), NAV)
    sup, events = sv.replace_mission(sup, SQUARE[:2])
    assert sup.mode is modes.HOLD and sup.run is None and len(sup.items) == 2
    assert any("replaced" in e.text for e in events)


def test_disarm_pauses_the_mission():
    sup, _ = sv.replace_mission(booted(), SQUARE)
    sup, _ = sv.request_arm(sup, ctx(), NAV, force=False)
    sup, _, _ = sv.request_mission_start(sup, 0, ctx(), NAV)
    sup, _ = sv.request_disarm(sup, ctx())
    assert not sup.armed and sup.run is None
    _, reference, _ = sv.reference_for_tick(sup, 2000, Posture(0.0, 0.0, 0.0))
    assert reference.v_mps == 0.0


def test_a_home_farther_than_nav_max_dist_from_the_robot_is_refused_and_kept():
    nav = sv.NavSettings(max_dist_m=100.0)
    sup = booted()
    far, reason = sv.set_home(sup, (0.0, 101.0), ctx(), nav)
    assert far is sup and "NAV_MAX_DIST 100 m" in reason
    _, reason = sv.set_home(sup, (NAN, 0.0), ctx(), nav)
    assert "finite" in reason
    near, reason = sv.set_home(sup, (60.0, 80.0), ctx(pose=Posture(0.0, 0.0, 0.0)), nav)
    assert reason is None and near.home_xy_m == (60.0, 80.0)


def test_a_mission_whose_check_fails_after_the_start_was_accepted_holds_with_a_text():
    # 500 items are checked over several ticks; the far one at the end is found after the start was accepted.
    items = [local_waypoint(i, 0.0, 2.0 + 2.0 * i) for i in range(499)] + [local_waypoint(499, 0.0, 1500.0)]
    sup, _ = sv.replace_mission(booted(), items)
    sup, _ = sv.request_arm(sup, ctx(), NAV, force=False)
    sup, reason, _ = sv.request_mission_start(sup, 0, ctx(), NAV)
    assert reason is None and sup.mode is modes.MISSION
    texts = []
    for tick in range(1001, 1200):
        sup, reference, events = sv.reference_for_tick(sup, tick, ORIGIN_POSE)
        texts += [e.text for e in events if e.kind == "text"]
        assert reference.v_mps == 0.0
    assert sup.mode is modes.HOLD and sup.run is None and sup.mission_state == MISSION_STATE_NOT_STARTED
    assert any("mission cannot start" in t and "item 499" in t and "NAV_MAX_DIST" in t for t in texts)
