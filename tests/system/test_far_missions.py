"""Far missions against the real wmr firmware and plant (two processes, lockstep, MAVLink on loopback).

Issue 17: a waypoint 1 km away stalled the firmware's loop for 19 s and took 1.7 GB (the trajectory was
sampled at 1 ms up front, in the loop); a far one, or a far home then Return, ended it with MemoryError.
A waypoint within NAV_MAX_DIST (default 1000 m) must now be flown with the loop ticking on and RSS growing
at most 10 MB; one beyond it, and a home that far, are refused with the result that says why.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mav

from tests.system.stack import VehicleStack, command, recv

pytestmark = pytest.mark.slow

RSS_GROWTH_MAX_MB = 10.0  # the bound on a far mission's extra memory
WINDOW_S = 4.0  # watched after the MISSION_START ACK
VEHICLE_TIME_MIN_S = 1.0  # the vehicle's clock must advance at least this much in that window (lockstep)


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    vehicle = VehicleStack(tmp_path_factory.mktemp("far")).start().wait_ready()
    yield vehicle
    vehicle.stop()


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise AssertionError("no VmRSS")


def upload(link, items: list[tuple[int, int, int, int]]):
    """MISSION_ITEM_INTs (frame, command, x, y) in order; the final MISSION_ACK (None if none came)."""
    link.mav.mission_count_send(1, 1, len(items), 0)
    while True:
        msg = recv(link, ["MISSION_REQUEST_INT", "MISSION_ACK"], 5.0)
        if msg is None or msg.get_type() == "MISSION_ACK":
            return msg
        frame, command_id, x, y = items[msg.seq]
        link.mav.mission_item_int_send(
            1, 1, msg.seq, frame, command_id, int(msg.seq == 0), 1, 0, math.nan, 0, math.nan, x, y, 0.0, 0
        )


def text_matching(link, needle: str, timeout_s: float = 3.0):
    return recv(link, "STATUSTEXT", timeout_s, lambda m: needle in m.text)


def test_a_far_waypoint_within_the_limit_is_flown_with_the_loop_ticking_and_memory_bounded(stack):
    link = stack.mavlink()
    try:
        east_900_m = (mav.MAV_FRAME_LOCAL_NED, mav.MAV_CMD_NAV_WAYPOINT, 0, 900 * 10_000)
        assert upload(link, [east_900_m]).type == mav.MAV_MISSION_ACCEPTED
        ack, texts = command(link, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED, texts
        before_mb = rss_mb(stack.firmware.pid)
        ack, texts = command(link, mav.MAV_CMD_MISSION_START, 0, 0)
        assert ack is not None, "no COMMAND_ACK within 5 s: the firmware's loop stalled"
        assert ack.result == mav.MAV_RESULT_ACCEPTED, texts
        first = recv(link, "ATTITUDE", 2.0)
        assert first is not None
        deadline, last, moving = time.monotonic() + WINDOW_S, first, None
        while time.monotonic() < deadline:
            msg = recv(link, ["ATTITUDE", "NAV_CONTROLLER_OUTPUT"], 1.0)
            assert msg is not None, "the vehicle fell silent: its loop stalled"
            if msg.get_type() == "ATTITUDE":
                last = msg
            else:
                moving = msg
        advanced_s = (last.time_boot_ms - first.time_boot_ms) / 1000.0
        assert advanced_s >= VEHICLE_TIME_MIN_S, f"the vehicle's clock advanced {advanced_s:.2f} s in {WINDOW_S} s"
        assert moving is not None and moving.wp_dist > 800, "it drives to the waypoint 900 m east"
        growth = rss_mb(stack.firmware.pid) - before_mb
        assert growth <= RSS_GROWTH_MAX_MB, f"RSS grew {growth:.1f} MB"
        assert stack.firmware.poll() is None
    finally:
        command(link, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
        link.close()


def test_a_waypoint_beyond_the_limit_is_refused_at_upload_with_the_coordinate(stack):
    link = stack.mavlink()
    try:
        east_1500_m = (mav.MAV_FRAME_LOCAL_NED, mav.MAV_CMD_NAV_WAYPOINT, 0, 1500 * 10_000)
        ack = upload(link, [east_1500_m])
        assert ack is not None and ack.type == mav.MAV_MISSION_INVALID_PARAM6_Y  # east is y
        assert text_matching(link, "NAV_MAX_DIST") is not None
        # The issue's .waypoints item: lat 0.0000001, lon 0 (home near 47.4 N): thousands of km south.
        near_null_island = (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_CMD_NAV_WAYPOINT, 1, 0)
        ack = upload(link, [near_null_island])
        assert ack is not None and ack.type == mav.MAV_MISSION_INVALID_PARAM5_X  # latitude is off most
        assert stack.firmware.poll() is None
    finally:
        link.close()


def test_a_home_far_from_the_robot_is_refused_and_return_stays_possible(stack):
    link = stack.mavlink()
    try:
        home_before = recv(link, "HOME_POSITION", 5.0)
        assert home_before is not None
        # p5 = p6 = -1: about 5,500 km from the robot (was accepted; Return then ended the firmware).
        ack, texts = command(link, mav.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, -1.0, -1.0, 0)
        assert ack is not None and ack.result == mav.MAV_RESULT_DENIED
        assert any("NAV_MAX_DIST" in t for t in texts) or text_matching(link, "NAV_MAX_DIST") is not None
        # The same as COMMAND_INT (lat/lon * 1e7, a global frame).
        link.mav.command_int_send(
            1, 1, mav.MAV_FRAME_GLOBAL, mav.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 0, 0, -10_000_000, -10_000_000, 0
        )
        ack = recv(link, "COMMAND_ACK", 5.0, lambda m: m.command == mav.MAV_CMD_DO_SET_HOME)
        assert ack is not None and ack.result == mav.MAV_RESULT_DENIED
        home = recv(link, "HOME_POSITION", 5.0)
        assert (home.latitude, home.longitude) == (home_before.latitude, home_before.longitude)
        ack, texts = command(link, mav.MAV_CMD_DO_SET_HOME, 1)  # "use current": always near
        assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED, texts
        assert stack.firmware.poll() is None
    finally:
        link.close()
