"""The waypoint planner in bounded steps: the same trajectory however it is split, within each step's budget."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from firmware.common.core import waypoint_plan as wp
from firmware.common.core.trajectory import Trajectory

SQUARE = [(0.0, 0.0), (3.0, 0.0), (3.0, 3.0), (0.0, 3.0)]
LARGEST_STEP = max(wp.UNIT_COST.values())


def zigzag(n: int, leg_m: float, turn_deg: float) -> list[tuple[float, float]]:
    points, heading = [(0.0, 0.0)], 0.0
    for i in range(n):
        x, y = points[-1]
        points.append((x + leg_m * math.cos(heading), y + leg_m * math.sin(heading)))
        heading += math.radians(turn_deg if i % 2 else -turn_deg)
    return points


def assert_same(a: Trajectory, b: Trajectory) -> None:
    assert a.phases == b.phases
    assert a.origins_m == b.origins_m and a.checkpoints_m == b.checkpoints_m and a.pass_times_s == b.pass_times_s


@pytest.mark.parametrize("budget", [1.0, 37.0, 300.0])
def test_planning_in_steps_gives_the_one_call_trajectory_and_each_step_keeps_its_budget(budget: float) -> None:
    points = zigzag(40, 0.8, 35.0)  # short legs: the corner speeds need fits, over several sweeps
    whole = wp.waypoint_trajectory(points, start_heading_rad=1.0, dt_s=0.001)
    plan, steps = wp.plan_waypoints(points, start_heading_rad=1.0, dt_s=0.001), 0
    while not plan.done:
        plan, spent = wp.advance(plan, budget)
        assert spent <= budget + LARGEST_STEP
        steps += 1
    assert_same(plan.trajectory, whole)
    assert steps > 1


def test_the_sweep_over_changed_legs_fits_the_speeds_a_full_sweep_fits() -> None:
    def full_sweeps(plan: wp.WaypointPlan) -> list[float]:
        """The corner-speed loop as it was: every leg, every sweep, until a sweep changes nothing."""
        speeds = list(plan.speeds)
        for _ in range(1000):
            changed = False
            for j in range(plan.n_legs):
                if wp._need_m(plan, j, speeds[j], speeds[j + 1]) > plan.lengths[j]:
                    fit = wp._fit_leg(
                        lambda v0, v1, j=j: wp._need_m(plan, j, v0, v1),
                        plan.lengths[j],
                        speeds[j],
                        speeds[j + 1],
                        plan.request.min_turn_speed_mps,
                    )
                    speeds[j], speeds[j + 1] = fit
                    changed = True
            if not changed:
                return speeds
        raise AssertionError("no fit")

    rng, compared = random.Random(17), 0
    for _ in range(60):
        n = rng.randint(3, 40)
        points, heading = [(0.0, 0.0)], 0.0
        for _ in range(n):
            length = rng.uniform(0.5, 1.5)
            points.append((points[-1][0] + length * math.cos(heading), points[-1][1] + length * math.sin(heading)))
            heading += math.radians(rng.uniform(-100.0, 100.0))
        plan = wp.plan_waypoints(points, corner_tolerance_m=rng.choice([0.05, 0.1, 0.3]), dt_s=0.001)
        try:
            while plan.stage != "sweep":
                plan, _ = wp.advance(plan, 1.0)
        except wp.TrajectoryError:
            continue  # a corner too tight for the limits: nothing to sweep
        expected = full_sweeps(plan)
        while plan.stage == "sweep":
            plan, _ = wp.advance(plan, rng.choice([1.0, 50.0, 1e9]))
        assert list(plan.speeds) == expected
        compared += 1
    assert compared > 30


def test_a_sweep_visits_only_the_legs_next_to_a_change() -> None:
    # 500 short legs with tight corners: a lowered corner speed moves one leg back per sweep, so the sweeps
    # are many (391); visiting every leg in each would be O(legs x sweeps).
    plan, sweep_units = wp.plan_waypoints(zigzag(500, 0.7, 30.0), dt_s=0.001), 0.0
    while plan.stage != "plan":
        sweeping = plan.stage == "sweep"
        plan, spent = wp.advance(plan, 1.0)
        sweep_units += spent if sweeping else 0.0
    assert plan.sweep > 100
    every_leg_every_sweep = plan.sweep * plan.n_legs * wp.UNIT_COST["sweep"]
    assert sweep_units < every_leg_every_sweep / 4


def _distance(traj: Trajectory, t_s: float, point: tuple[float, float]) -> float:
    s = traj.sample(t_s)
    return math.hypot(s.x_m - point[0], s.y_m - point[1])


@pytest.mark.parametrize("points", [SQUARE, zigzag(6, 2.0, 70.0)], ids=["square", "zigzag"])
def test_a_pass_time_is_the_closest_approach_to_its_waypoint(points) -> None:
    traj = wp.waypoint_trajectory(points, dt_s=0.001)
    assert len(traj.pass_times_s) == len(points)
    assert traj.pass_times_s[0] == 0.0 and traj.pass_times_s[-1] == traj.duration_s
    assert list(traj.pass_times_s) == sorted(traj.pass_times_s)
    for point, t_pass in zip(points[1:-1], traj.pass_times_s[1:-1], strict=True):
        at_pass = _distance(traj, t_pass, point)
        nearby = np.linspace(t_pass - 1.0, t_pass + 1.0, 2001).tolist()
        assert at_pass <= min(_distance(traj, t, point) for t in nearby) + 1e-9
        assert at_pass <= traj.corner_tolerance_m + 1e-9


def test_a_straight_through_waypoint_is_passed_when_the_reference_reaches_it() -> None:
    traj = wp.waypoint_trajectory([(0.0, 0.0), (1.0, 0.0), (2.5, 0.0)], leg_speeds_mps=[0.5, 0.2], dt_s=0.001)
    assert traj.sample(traj.pass_times_s[1]).x_m == pytest.approx(1.0, abs=1e-12)
