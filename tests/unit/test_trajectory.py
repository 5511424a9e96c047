"""Path generator: continuity of p_r, q_r and dq_r/dt, limits, eq. (2) consistency, waypoints, bad input."""

from __future__ import annotations

import itertools
import math
import tracemalloc

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware.common.core import waypoint_plan
from firmware.common.core.trajectory import (
    ReferenceSample,
    Trajectory,
    TrajectoryError,
    TrajectoryLimits,
    paper_trajectory,
)
from firmware.common.core.waypoint_plan import waypoint_trajectory

LIMITS = TrajectoryLimits()
SQUARE = [(0.0, 0.0), (3.0, 0.0), (3.0, 3.0), (0.0, 3.0)]
X, Y, TH, V, W, VD, WD = range(7)


def assert_continuous_within_limits(traj: Trajectory, limits: TrajectoryLimits = LIMITS) -> None:
    """Per grid step, each quantity moves at most (bound on its derivative) x dt; values within the limits."""
    tab, dt, eps = traj.table, traj.dt_s, 1e-9
    step = np.diff(tab, axis=0)
    assert np.all(np.hypot(step[:, X], step[:, Y]) <= limits.v_max_mps * dt + eps)
    assert np.all(np.abs(step[:, TH]) <= limits.w_max_radps * dt + eps)
    assert np.all(np.abs(step[:, V]) <= limits.a_max_mps2 * dt + eps)
    assert np.all(np.abs(step[:, W]) <= limits.dw_max_radps2 * dt + eps)
    assert np.all(np.abs(step[:, VD]) <= limits.jerk_max_mps3 * dt + eps)
    assert np.all(np.abs(step[:, WD]) <= limits.ddw_max_radps3 * dt + eps)
    assert np.all(tab[:, V] >= -eps)  # forward only
    assert np.all(tab[:, V] <= limits.v_max_mps + eps)
    assert np.all(np.abs(tab[:, W]) <= limits.w_max_radps + eps)
    assert np.all(np.abs(tab[:, VD]) <= limits.a_max_mps2 + eps)
    assert np.all(np.abs(tab[:, WD]) <= limits.dw_max_radps2 + eps)


def assert_at_rest(sample: ReferenceSample) -> None:
    assert (sample.v_mps, sample.w_radps, sample.v_dot_mps2, sample.w_dot_radps2) == (0.0, 0.0, 0.0, 0.0)


def simpson_cumulative(f: np.ndarray, dt: float) -> np.ndarray:
    """Integral of the samples f from 0 to every even grid index (composite Simpson)."""
    pairs = dt / 3.0 * (f[0:-2:2] + 4.0 * f[1:-1:2] + f[2::2])
    return np.concatenate([[0.0], np.cumsum(pairs)])


def assert_kinematically_consistent(traj: Trajectory, tol: float = 1e-6) -> None:
    """x_dot = v cos(theta), y_dot = v sin(theta), theta_dot = w: integrate the sampled q, compare with p."""
    tab, dt = traj.table, traj.dt_s
    p0 = tab[0]
    even = tab[::2]
    np.testing.assert_allclose(p0[TH] + simpson_cumulative(tab[:, W], dt)[: len(even)], even[:, TH], atol=tol)
    vx, vy = tab[:, V] * np.cos(tab[:, TH]), tab[:, V] * np.sin(tab[:, TH])
    np.testing.assert_allclose(p0[X] + simpson_cumulative(vx, dt)[: len(even)], even[:, X], atol=tol)
    np.testing.assert_allclose(p0[Y] + simpson_cumulative(vy, dt)[: len(even)], even[:, Y], atol=tol)


def distance_to_polyline(points: np.ndarray, waypoints: list[tuple[float, float]]) -> np.ndarray:
    best = np.full(len(points), np.inf)
    for (x0, y0), (x1, y1) in itertools.pairwise(waypoints):
        a, d = np.array([x0, y0]), np.array([x1 - x0, y1 - y0])
        u = np.clip((points - a) @ d / (d @ d), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(points - (a + u[:, None] * d), axis=1))
    return best


def closest_approach_m(traj: Trajectory, point: tuple[float, float]) -> float:
    """Closest distance of the path to ``point``: the nearest grid sample, refined by a ternary search on sample()."""

    def dist(t: float) -> float:
        s = traj.sample(t)
        return math.hypot(s.x_m - point[0], s.y_m - point[1])

    k = int(np.argmin(np.hypot(traj.table[:, X] - point[0], traj.table[:, Y] - point[1])))
    lo, hi = float(traj.times_s[max(k - 1, 0)]), float(traj.times_s[min(k + 1, len(traj.times_s) - 1)])
    for _ in range(80):
        a, b = lo + (hi - lo) / 3.0, hi - (hi - lo) / 3.0
        lo, hi = (lo, b) if dist(a) < dist(b) else (a, hi)
    return min(dist(lo), float(np.min(np.hypot(traj.table[:, X] - point[0], traj.table[:, Y] - point[1]))))


def assert_passes_waypoints(traj: Trajectory, waypoints: list[tuple[float, float]], tol_m: float) -> None:
    assert traj.start.posture[:2] == pytest.approx(waypoints[0], abs=1e-12)
    assert traj.end.posture[:2] == pytest.approx(waypoints[-1], abs=1e-9)
    for wp in waypoints[1:-1]:
        assert closest_approach_m(traj, wp) <= tol_m + 1e-9
    assert np.max(distance_to_polyline(traj.table[:, :2], waypoints)) <= tol_m + 1e-9


# ---------------------------------------------------------------------------------------------- paper


@pytest.fixture(scope="module")
def paper() -> Trajectory:
    return paper_trajectory()


def test_paper_is_continuous_and_within_limits(paper: Trajectory) -> None:
    assert_continuous_within_limits(paper)


def test_paper_is_kinematically_consistent(paper: Trajectory) -> None:
    assert_kinematically_consistent(paper)


def test_paper_starts_at_rest_at_origin_heading_x_and_ends_at_rest(paper: Trajectory) -> None:
    assert paper.start == ReferenceSample(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert_at_rest(paper.end)
    assert 15.0 <= paper.duration_s <= 30.0
    assert paper.end.theta_rad == pytest.approx(0.0, abs=1e-12)  # left 90, right 90


def test_paper_holds_rest_after_the_end_and_start_before_zero(paper: Trajectory) -> None:
    assert paper.sample(paper.duration_s) == paper.end
    assert paper.sample(paper.duration_s + 100.0) == paper.end
    assert paper.sample(-1.0) == paper.start
    with pytest.raises(TrajectoryError, match="finite"):
        paper.sample(math.nan)


def test_paper_has_straights_a_left_and_a_right_curve_in_that_order(paper: Trajectory) -> None:
    kinds = [(p.kind, math.copysign(1.0, p.dtheta_rad) if p.dtheta_rad else 0.0) for p in paper.phases]
    assert kinds == [
        ("accelerate", 0.0),
        ("cruise", 0.0),
        ("turn", 1.0),
        ("cruise", 0.0),
        ("turn", -1.0),
        ("cruise", 0.0),
        ("decelerate", 0.0),
    ]
    tab = paper.table
    moving_straight = (tab[:, V] > 0.3) & (tab[:, W] == 0.0)
    assert moving_straight.sum() * paper.dt_s > 9.0  # three straights of 3.75 s
    left, right = np.flatnonzero(tab[:, W] > 0.5), np.flatnonzero(tab[:, W] < -0.5)
    assert left.size and right.size and left.max() < right.min()
    assert tab[:, Y].max() > 2.0  # the left curve moved it sideways


def test_sample_is_a_function_of_time_alone_and_the_table_is_its_grid(paper: Trajectory) -> None:
    times = paper.times_s.tolist()
    table = paper.table
    for k in (0, 1, 140, 600, 1300, 1900, 2030, len(times) - 1):
        assert paper.sample(times[k]) == ReferenceSample(*table[k].tolist())
    # No state between calls: any order of samples gives the same values.
    forward = [paper.sample(t) for t in times[::7]]
    backward = [paper.sample(t) for t in reversed(times[::7])]
    assert forward == backward[::-1]
    # Between grid points the same closed form: it agrees with a grid twice as fine.
    fine = paper_trajectory(dt_s=paper.dt_s / 2.0)
    fine_table = fine.table
    for k in (140, 600, 1300, 1900, 2030):
        mid = paper.sample(0.5 * (times[k] + times[k + 1]))
        np.testing.assert_allclose(mid, fine_table[2 * k + 1], rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(paper.sample(times[901] - 1e-12), table[901], rtol=0.0, atol=1e-11)


def _posture_by_mpmath(traj: Trajectory, t_s: float) -> tuple[float, float]:
    """Eq. (2) integrated phase by phase to 30 digits (mpmath), independently of the module's rules."""
    import mpmath as mp

    mp.mp.dps = 30
    x, y = (mp.mpf(c) for c in traj.start.posture[:2])
    for p in traj.phases:
        if p.t0_s >= t_s:
            break
        T, th0, v0, dv = mp.mpf(p.duration_s), mp.mpf(p.theta0_rad), mp.mpf(p.v0_mps), mp.mpf(p.dv_mps)
        w_p = 2 * mp.mpf(p.dtheta_rad) / T

        def theta(t, T=T, th0=th0, w_p=w_p):
            return th0 + w_p * (t / 2 - T / (4 * mp.pi) * mp.sin(2 * mp.pi * t / T))

        def v(t, T=T, v0=v0, dv=dv):
            return v0 + dv / 2 * (1 - mp.cos(mp.pi * t / T))

        end = min(T, mp.mpf(t_s) - mp.mpf(p.t0_s))
        x += mp.quad(lambda t, v=v, theta=theta: v(t) * mp.cos(theta(t)), [0, end / 2, end])
        y += mp.quad(lambda t, v=v, theta=theta: v(t) * mp.sin(theta(t)), [0, end / 2, end])
    return float(x), float(y)


@pytest.mark.parametrize("t_s", [0.7, 3.0, 5.3, 6.01, 6.7262, 7.9, 10.0, 12.5, 14.9, 17.0, 19.5, 20.3])
def test_positions_match_a_30_digit_quadrature(paper: Trajectory, t_s: float) -> None:
    # A requirement of the lazy evaluation (issue 17): as accurate as the 1 ms table was, ~1e-9 m or better.
    sample = paper.sample(t_s)
    assert (sample.x_m, sample.y_m) == pytest.approx(_posture_by_mpmath(paper, t_s), abs=1e-12)


def test_a_slow_long_turn_is_as_accurate() -> None:
    # NAV_W_MAX at its lowest (0.01 rad/s): a 90 degree turn of 314 s, one phase of 16 checkpoints.
    traj = paper_trajectory(TrajectoryLimits(w_max_radps=0.01))
    turn = next(p for p in traj.phases if p.kind == "turn")
    assert turn.duration_s > 300.0
    for t_s in (turn.t0_s + 0.3 * turn.duration_s, turn.t0_s + 0.77 * turn.duration_s, traj.duration_s - 1.0):
        sample = traj.sample(t_s)
        assert (sample.x_m, sample.y_m) == pytest.approx(_posture_by_mpmath(traj, t_s), abs=1e-10)


# Regression pin (2026-12-23): rows of the 1 ms table the firmware sampled before issue 17 (commit d5da167,
# ``paper_trajectory(dt_s=0.001).table[k]``), to the tolerance for the lazy evaluation (1e-9 m; the
# largest difference measured over the whole trajectory is 5.2e-13 m, the table's own accumulated rounding).
OLD_PAPER_ROWS = [
    (500, 0.019569337278444194, 0.0, 0.0),  # accelerate
    (1767, 0.42580741075837514, 0.0, 0.0),  # cruise
    (6500, 2.3047416526417455, 0.08399257075100357, 0.5634354262895697),  # left turn
    (7900, 2.5145753756949567, 0.5757724141036964, 1.5506534354445967),  # left turn
    (12000, 2.515382581214749, 2.215767752053792, 1.5707963267948966),  # cruise
    (13200, 2.564327646022088, 2.69009191747002, 1.1793485547165887),  # right turn
    (19800, 5.00596612857537, 2.9687799839460394, 0.0),  # decelerate
    (20343, 5.030765162429702, 2.9687799839460394, 0.0),  # the end
]


@pytest.mark.parametrize(("k", "x_m", "y_m", "theta_rad"), OLD_PAPER_ROWS)
def test_matches_the_old_per_millisecond_table(k: int, x_m: float, y_m: float, theta_rad: float) -> None:
    sample = paper_trajectory(dt_s=0.001).sample(k * 0.001)
    assert (sample.x_m, sample.y_m, sample.theta_rad) == pytest.approx((x_m, y_m, theta_rad), abs=1e-9)


def test_a_10_km_straight_is_built_and_sampled_without_a_table_over_its_duration() -> None:
    # 20,000 s at the 1 kHz control rate: a per-millisecond table of 7 doubles would be 1.1 GB.
    tracemalloc.start()
    try:
        traj = waypoint_trajectory([(0.0, 0.0), (10_000.0, 0.0)], dt_s=0.001)
        samples = [traj.sample(t) for t in np.linspace(0.0, traj.duration_s, 1001).tolist()]
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert traj.duration_s > 20_000.0
    assert peak < 10 * 2**20, f"peak {peak / 2**20:.1f} MB"  # the bound on a far mission's memory
    assert samples[-1].x_m == pytest.approx(10_000.0, abs=1e-9) and samples[500].x_m == pytest.approx(5_000.0)
    # What it keeps does not depend on the distance: the same phases as a 10 m straight's.
    assert len(traj.phases) == len(waypoint_trajectory([(0.0, 0.0), (10.0, 0.0)]).phases) == 3


def test_same_request_same_trajectory() -> None:
    a, b = paper_trajectory(), paper_trajectory()
    assert np.array_equal(a.table, b.table)
    assert a.phases == b.phases
    assert not a.table.flags.writeable


def test_paper_respects_lower_limits() -> None:
    slow = TrajectoryLimits(v_max_mps=0.2, a_max_mps2=0.2, w_max_radps=0.5, dw_max_radps2=0.5)
    traj = paper_trajectory(slow)
    assert_continuous_within_limits(traj, slow)
    assert_kinematically_consistent(traj)


# ---------------------------------------------------------------------------------------------- waypoints


def test_square_passes_its_waypoints_within_the_tolerance() -> None:
    traj = waypoint_trajectory(SQUARE)
    assert_continuous_within_limits(traj)
    assert_kinematically_consistent(traj)
    assert_passes_waypoints(traj, SQUARE, traj.corner_tolerance_m)
    assert traj.corner_tolerance_m == 0.1
    assert_at_rest(traj.start)
    assert_at_rest(traj.end)
    assert traj.end.theta_rad == pytest.approx(math.pi, abs=1e-12)  # two left turns
    # The corner cut uses the whole tolerance: the turn speed is the highest that keeps within it.
    assert closest_approach_m(traj, SQUARE[1]) == pytest.approx(0.1, abs=1e-6)


def test_a_looser_tolerance_takes_corners_faster() -> None:
    tight = waypoint_trajectory(SQUARE, corner_tolerance_m=0.05)
    loose = waypoint_trajectory(SQUARE, corner_tolerance_m=0.25)
    turn_speed = [next(p.v0_mps for p in t.phases if p.kind == "turn") for t in (tight, loose)]
    assert turn_speed[0] < turn_speed[1]
    assert loose.duration_s < tight.duration_s
    assert_passes_waypoints(loose, SQUARE, 0.25)


def test_two_waypoints_are_a_straight_from_rest_to_rest() -> None:
    traj = waypoint_trajectory([(1.0, 2.0), (1.0, 0.5)])
    assert [p.kind for p in traj.phases] == ["accelerate", "cruise", "decelerate"]
    assert np.all(traj.table[:, TH] == -math.pi / 2)
    assert np.allclose(traj.table[:, X], 1.0, atol=1e-15)
    assert_passes_waypoints(traj, [(1.0, 2.0), (1.0, 0.5)], 0.0)


def test_a_short_leg_has_no_cruise() -> None:
    traj = waypoint_trajectory([(0.0, 0.0), (0.1, 0.0)])
    assert [p.kind for p in traj.phases] == ["accelerate", "decelerate"]
    assert traj.table[:, V].max() < LIMITS.v_max_mps
    assert_passes_waypoints(traj, [(0.0, 0.0), (0.1, 0.0)], 0.0)


def test_collinear_waypoint_is_passed_straight_through() -> None:
    pts = [(0.0, 0.0), (1.0, 1.0), (2.0, 2.0)]
    traj = waypoint_trajectory(pts)
    assert "turn" not in [p.kind for p in traj.phases]
    assert_passes_waypoints(traj, pts, 1e-9)


def test_start_heading_spins_on_the_spot_first() -> None:
    pts = [(0.0, 0.0), (0.0, 2.0), (2.0, 2.0)]
    traj = waypoint_trajectory(pts, start_heading_rad=0.0)
    first = traj.phases[0]
    assert (first.kind, first.dtheta_rad, first.v0_mps) == ("spin", pytest.approx(math.pi / 2), 0.0)
    spin = traj.table[traj.times_s <= first.t1_s]
    assert np.all(spin[:, V] == 0.0) and np.all(spin[:, X] == 0.0) and np.all(spin[:, Y] == 0.0)
    assert traj.start.theta_rad == 0.0
    assert_continuous_within_limits(traj)
    assert_kinematically_consistent(traj)
    assert_passes_waypoints(traj, pts, 0.1)


def test_leg_speed_caps_the_cruise_of_that_leg() -> None:
    traj = waypoint_trajectory(SQUARE, leg_speeds_mps=[0.5, 0.2, 0.5])
    cruise = [p.v0_mps for p in traj.phases if p.kind == "cruise"]
    assert cruise == [0.5, 0.2, 0.5]
    assert_continuous_within_limits(traj)
    assert_passes_waypoints(traj, SQUARE, 0.1)


def test_close_corners_slow_down_to_fit() -> None:
    # Legs of 0.6 m cannot hold two full-speed cut corners; the corners slow down until the turns fit.
    pts = [(0.0, 0.0), (2.0, 0.0), (2.0, 0.6), (2.6, 0.6), (2.6, 2.0)]
    traj = waypoint_trajectory(pts, corner_tolerance_m=0.3)
    assert_continuous_within_limits(traj)
    assert_kinematically_consistent(traj)
    assert_passes_waypoints(traj, pts, 0.3)


# ---------------------------------------------------------------------------------------------- bad input


BAD_REQUESTS = {
    "no waypoints": (dict(waypoints=[]), "at least 2 waypoints, got 0"),
    "one waypoint": (dict(waypoints=[(0.0, 0.0)]), "at least 2 waypoints, got 1"),
    "duplicate": (dict(waypoints=[(0.0, 0.0), (1.0, 0.0), (1.0, 0.0), (2.0, 1.0)]), r"waypoints 1 and 2 coincide"),
    "nan": (dict(waypoints=[(0.0, 0.0), (math.nan, 1.0)]), "waypoint 1 has a non-finite coordinate"),
    "inf": (dict(waypoints=[(0.0, 0.0), (1.0, math.inf)]), "waypoint 1 has a non-finite coordinate"),
    "not a pair": (dict(waypoints=[(0.0, 0.0), (1.0,)]), r"waypoint 1 must be an \(x_m, y_m\) pair"),
    "reversal": (dict(waypoints=[(0.0, 0.0), (2.0, 0.0), (1.0, 0.0)]), "reverses direction"),
    "sharp corner": (
        dict(waypoints=[(0.0, 0.0), (3.0, 0.0), (3.0 + 3.0 * math.cos(2.8), 3.0 * math.sin(2.8))]),
        r"160\.4 degree corner at waypoint 1 \(3, 0\) is tighter than the limits allow",
    ),
    "corner too tight for a slow turn rate": (
        dict(waypoints=SQUARE, limits=TrajectoryLimits(w_max_radps=0.2)),
        "90.0 degree corner at waypoint 1 .* tighter than the limits allow",
    ),
    "leg too short for its turns": (
        dict(waypoints=[(0.0, 0.0), (2.0, 0.0), (2.0, 0.1), (0.0, 0.1)]),
        r"leg 1 from waypoint 1 \(2, 0\) to waypoint 2 \(2, 0.1\) is 0.100 m long, too short for the turns",
    ),
    "first leg too short for the turn": (
        dict(waypoints=[(0.0, 0.0), (0.05, 0.0), (0.05, 2.0)]),
        "leg 0 .* too short for the turns at its ends",
    ),
    "leg speeds count": (dict(waypoints=SQUARE, leg_speeds_mps=[0.3]), r"one speed per leg \(3\), got 1"),
    "leg speed too high": (dict(waypoints=SQUARE, leg_speeds_mps=[0.3, 0.9, 0.3]), r"leg_speeds_mps\[1\]"),
    "leg speed zero": (dict(waypoints=SQUARE, leg_speeds_mps=[0.3, 0.0, 0.3]), r"leg_speeds_mps\[1\]"),
    "tolerance": (dict(waypoints=SQUARE, corner_tolerance_m=0.0), "corner_tolerance_m must be a positive"),
    "min turn speed": (dict(waypoints=SQUARE, min_turn_speed_mps=-1.0), "min_turn_speed_mps must be a positive"),
    "dt": (dict(waypoints=SQUARE, dt_s=0.0), "dt_s must be a positive"),
    "start heading": (dict(waypoints=SQUARE, start_heading_rad=math.inf), "start_heading_rad must be finite"),
}


@pytest.mark.parametrize("case", list(BAD_REQUESTS))
def test_bad_waypoint_request_raises_one_clear_line_before_generating(case: str, monkeypatch) -> None:
    kwargs, message = BAD_REQUESTS[case]

    def never(*args, **kwargs):
        raise AssertionError("generated a trajectory for a bad request")

    monkeypatch.setattr(waypoint_plan, "phase_geometry", never)
    monkeypatch.setattr(waypoint_plan, "Trajectory", never)
    with pytest.raises(TrajectoryError, match=message) as info:
        waypoint_trajectory(**kwargs)
    assert "\n" not in str(info.value)
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize("name", [f.name for f in TrajectoryLimits.__dataclass_fields__.values()])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_non_positive_or_non_finite_limits_raise(name: str, value: float) -> None:
    with pytest.raises(TrajectoryError, match=f"TrajectoryLimits.{name} must be a positive finite number"):
        TrajectoryLimits(**{name: value})


def test_paper_rejects_bad_dt() -> None:
    with pytest.raises(TrajectoryError, match="dt_s"):
        paper_trajectory(dt_s=-0.01)


# ---------------------------------------------------------------------------------------------- hypothesis


@st.composite
def feasible_waypoints(draw) -> list[tuple[float, float]]:
    """3-6 waypoints: legs of 1-4 m, corners of at most 110 degrees either way."""
    n = draw(st.integers(3, 6))
    heading = draw(st.floats(-math.pi, math.pi))
    pts = [(draw(st.floats(-5.0, 5.0)), draw(st.floats(-5.0, 5.0)))]
    for i in range(n - 1):
        if i:
            heading += math.radians(draw(st.floats(-110.0, 110.0)))
        length = draw(st.floats(1.0, 4.0))
        pts.append((pts[-1][0] + length * math.cos(heading), pts[-1][1] + length * math.sin(heading)))
    return pts


@settings(max_examples=40, deadline=None)
@given(pts=feasible_waypoints(), tol=st.sampled_from([0.05, 0.1, 0.3]))
def test_random_feasible_waypoints_stay_continuous_within_limits(pts: list[tuple[float, float]], tol: float) -> None:
    # 110 degrees is within reach of the tightest tolerance: the sharpest corner 0.05 m allows is ~112 degrees.
    traj = waypoint_trajectory(pts, corner_tolerance_m=tol)
    assert_continuous_within_limits(traj)
    assert_kinematically_consistent(traj)
    assert_at_rest(traj.start)
    assert_at_rest(traj.end)
    assert_passes_waypoints(traj, pts, tol)
