"""Path generator of paper 1: the reference p_r, q_r and dq_r/dt that every tracker follows.

Paper 1 (section 4) assumes "a predesigned path generator produces continuous desired trajectories p_r, q_r
and dq_r/dt"; Fig. 4 is a straight, a left curve, a straight, a right curve and a straight, from rest to
rest. This module builds such trajectories as a sequence of :class:`Phase` s, each with closed-form speed and
turn rate, so that every sample is exact (not interpolated):

- **Speed changes** are raised-cosine ramps on a straight, ``v = v0 + dv (1 - cos(pi u)) / 2`` with
  u = tau / T in [0, 1]: the acceleration ``dv pi / (2 T) sin(pi u)`` starts and ends at zero, so v and
  v_dot are continuous; T is the shortest that keeps |v_dot| <= a_max and the jerk <= jerk_max.
- **Turns** run at constant speed with a sin^2 turn-rate bump, ``w = w_p sin^2(pi u)``, w_p = 2 dtheta / T:
  w and w_dot start and end at zero, so the curvature kappa = w / v rises and falls smoothly (C1 in arc
  length, unlike a clothoid whose piecewise-linear curvature would make w_dot jump). T is the shortest that
  keeps |w| <= w_max, |w_dot| <= dw_max and the angular jerk <= ddw_max; it does not depend on the speed, so
  the turn's size scales with the speed (the turn radius is about v T / dtheta).
- **Spins** (turns at v = 0) align the robot when a start heading is given.

So p_r is C2, q_r is C1 and dq_r/dt is continuous everywhere, and all stay within :class:`TrajectoryLimits`.
The posture is the integral of eq. (2), x_dot = v cos(theta), y_dot = v sin(theta), theta_dot = w: theta in
closed form, x and y by 8-point Gauss-Legendre quadrature on each grid interval split at phase boundaries
(error far below 1e-12 m). theta_rad is continuous (not wrapped): it may leave (-pi, pi].

Corners of :func:`waypoint_trajectory` are **cut**: a symmetric turn starts on the incoming leg and ends on
the outgoing leg, and passes inside the waypoint at a distance of at most ``corner_tolerance_m``; the first
and last waypoints are reached exactly, at rest. The speed through each corner is the highest that keeps the
cut within the tolerance and lets the turns and speed ramps fit on the legs.

Frame: x forward, y left, theta counter-clockwise from the X axis; q = (v [m/s], w [rad/s]).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from functools import cached_property
from typing import NamedTuple

import numpy as np

from firmware.core.tracking_error import Posture, wrap_angle_rad


class TrajectoryError(ValueError):
    """A trajectory request that cannot be met (bad waypoints, limits or geometry); one line, says why."""


class ReferenceSample(NamedTuple):
    """The reference at one instant: p_r = (x, y, theta), q_r = (v, w) and dq_r/dt = (v_dot, w_dot)."""

    x_m: float
    y_m: float
    theta_rad: float  # continuous (unwrapped), CCW from X
    v_mps: float
    w_radps: float
    v_dot_mps2: float
    w_dot_radps2: float

    @property
    def posture(self) -> Posture:
        return Posture(self.x_m, self.y_m, self.theta_rad)


@dataclass(frozen=True)
class TrajectoryLimits:
    """Bounds the generated reference respects (defaults: a 20 kg, 0.5 m robot of Table 1, leisurely).

    The jerk bounds are what make dq_r/dt continuous with a known bound on its change per step.
    """

    v_max_mps: float = 0.5
    a_max_mps2: float = 0.5
    w_max_radps: float = 1.0
    dw_max_radps2: float = 2.0
    jerk_max_mps3: float = 1.0
    ddw_max_radps3: float = 4.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise TrajectoryError(f"TrajectoryLimits.{f.name} must be a positive finite number, not {value!r}")


@dataclass(frozen=True)
class Phase:
    """One closed-form piece: speed ramp v0 -> v0 + dv (raised cosine) and heading change dtheta (sin^2 rate).

    Either may be zero: a cruise has dv = dtheta = 0, a turn has dv = 0, a spin has v0 = dv = 0.
    """

    kind: str  # "accelerate", "decelerate", "cruise", "turn", "spin"
    t0_s: float
    duration_s: float
    theta0_rad: float
    v0_mps: float
    dv_mps: float
    dtheta_rad: float

    @property
    def t1_s(self) -> float:
        return self.t0_s + self.duration_s

    def evaluate(self, tau_s: float) -> tuple[float, float, float, float, float]:
        """(theta, v, w, v_dot, w_dot) at ``tau_s`` seconds into the phase, 0 <= tau_s <= duration_s."""
        T = self.duration_s
        u = tau_s / T
        w_p = 2.0 * self.dtheta_rad / T
        s1, s2 = math.sin(math.pi * u), math.sin(math.tau * u)
        theta = self.theta0_rad + w_p * (0.5 * tau_s - T / (2.0 * math.tau) * s2)
        v = self.v0_mps + self.dv_mps * 0.5 * (1.0 - math.cos(math.pi * u))
        return theta, v, w_p * s1 * s1, self.dv_mps * math.pi / (2.0 * T) * s1, w_p * math.pi / T * s2


# 8-point Gauss-Legendre rule on [-1, 1]: exact for polynomials of degree 15; on a 10 ms interval of these
# smooth integrands its error is far below double precision.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
_GL_PAIRS = tuple(zip(_GL_X.tolist(), _GL_W.tolist(), strict=True))


def _phase_arrays(phases: Sequence[Phase]) -> dict[str, np.ndarray]:
    return {
        name: np.array([getattr(p, name) for p in phases], dtype=float)
        for name in ("t0_s", "duration_s", "theta0_rad", "v0_mps", "dv_mps", "dtheta_rad")
    }


def _evaluate_arrays(arr: dict[str, np.ndarray], idx: np.ndarray, t_s: np.ndarray) -> tuple[np.ndarray, ...]:
    """Vectorised :meth:`Phase.evaluate` for times ``t_s`` in phases ``idx``."""
    T = arr["duration_s"][idx]
    tau = t_s - arr["t0_s"][idx]
    u = tau / T
    w_p = 2.0 * arr["dtheta_rad"][idx] / T
    dv = arr["dv_mps"][idx]
    s1, s2 = np.sin(np.pi * u), np.sin(2.0 * np.pi * u)
    theta = arr["theta0_rad"][idx] + w_p * (0.5 * tau - T / (4.0 * np.pi) * s2)
    v = arr["v0_mps"][idx] + dv * 0.5 * (1.0 - np.cos(np.pi * u))
    return theta, v, w_p * s1 * s1, dv * np.pi / (2.0 * T) * s1, w_p * np.pi / T * s2


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A reference trajectory from rest to rest, sampled exactly at any time.

    ``table`` holds the :class:`ReferenceSample` fields (columns in that order) at ``times_s`` = k dt_s,
    k = 0 .. n-1, with the last grid time at or after ``duration_s``; both arrays are read-only.
    :meth:`sample` returns a table row at a grid time and integrates from the row before otherwise.
    """

    dt_s: float
    phases: tuple[Phase, ...]
    times_s: np.ndarray
    table: np.ndarray
    waypoints_m: tuple[tuple[float, float], ...] = ()
    corner_tolerance_m: float = 0.0  # the largest distance the path passes from an interior waypoint

    @cached_property
    def duration_s(self) -> float:
        return self.phases[-1].t1_s

    @property
    def start(self) -> ReferenceSample:
        return self._rows[0]

    @property
    def end(self) -> ReferenceSample:
        """The final rest state, held for every t >= duration_s."""
        return self._rows[-1]

    def sample(self, t_s: float) -> ReferenceSample:
        """The reference at ``t_s`` [s] from the start; the start state before 0, the rest state after the end."""
        if not math.isfinite(t_s):
            raise TrajectoryError(f"sample time must be finite, not {t_s!r}")
        if t_s <= 0.0:
            return self.start
        if t_s >= self.duration_s:
            return self.end
        # The grid row at or before t_s (t_s / dt_s may round either way across a grid time).
        times = self._times
        k = min(int(t_s / self.dt_s), len(times) - 1)
        while k > 0 and times[k] > t_s:
            k -= 1
        while k + 1 < len(times) and times[k + 1] <= t_s:
            k += 1
        t_k = times[k]
        row = self._rows[k]
        if t_k == t_s:
            return row
        dx, dy = _advance(self.phases, t_k, t_s)
        phase = self.phases[max(bisect_right(self._starts, t_s) - 1, 0)]
        theta, v, w, v_dot, w_dot = phase.evaluate(t_s - phase.t0_s)
        return ReferenceSample(row.x_m + dx, row.y_m + dy, theta, v, w, v_dot, w_dot)

    @cached_property
    def _starts(self) -> tuple[float, ...]:
        return tuple(p.t0_s for p in self.phases)

    # The grid as Python floats and rows, built once: sample runs every control tick, and indexing numpy
    # arrays element by element costs more than the rest of it (the values are the same).
    @cached_property
    def _times(self) -> list[float]:
        return self.times_s.tolist()

    @cached_property
    def _rows(self) -> tuple[ReferenceSample, ...]:
        return tuple(ReferenceSample(*row) for row in self.table.tolist())


def _advance(phases: Sequence[Phase], ta_s: float, tb_s: float) -> tuple[float, float]:
    """Displacement (dx, dy) [m] between ``ta_s`` and ``tb_s``: eq. (2) integrated across phase boundaries."""
    dx = dy = 0.0
    for p in phases:
        a, b = max(ta_s, p.t0_s), min(tb_s, p.t1_s)
        if b <= a:
            continue
        mid, half = 0.5 * (a + b), 0.5 * (b - a)
        for x, w in _GL_PAIRS:
            theta, v, *_ = p.evaluate(mid + half * x - p.t0_s)
            dx += w * half * v * math.cos(theta)
            dy += w * half * v * math.sin(theta)
    return dx, dy


def _build(
    phases: Sequence[Phase],
    dt_s: float,
    start: tuple[float, float],
    waypoints_m: tuple[tuple[float, float], ...] = (),
    corner_tolerance_m: float = 0.0,
) -> Trajectory:
    duration_s = phases[-1].t1_s
    n = math.ceil(duration_s / dt_s - 1e-9) + 1
    times = np.arange(n, dtype=float) * dt_s
    arr = _phase_arrays(phases)
    starts = arr["t0_s"]

    # Quadrature of eq. (2) on every grid interval, split where a phase ends, so that each piece of the
    # integrand is analytic.
    breaks = np.union1d(times, np.concatenate([starts, [duration_s]]))
    breaks = breaks[breaks <= times[-1]]
    a, b = breaks[:-1], breaks[1:]
    mid, half = 0.5 * (a + b), 0.5 * (b - a)
    inside = mid < duration_s
    idx = np.clip(np.searchsorted(starts, mid, side="right") - 1, 0, len(phases) - 1)
    nodes = mid[:, None] + half[:, None] * _GL_X[None, :]
    node_idx = np.broadcast_to(idx[:, None], nodes.shape)
    theta_n, v_n, *_ = _evaluate_arrays(arr, node_idx, nodes)
    weights = (half[:, None] * _GL_W[None, :]) * inside[:, None]
    dx = np.sum(weights * v_n * np.cos(theta_n), axis=1)
    dy = np.sum(weights * v_n * np.sin(theta_n), axis=1)
    at = np.searchsorted(breaks, times)
    x = start[0] + np.concatenate([[0.0], np.cumsum(dx)])[at]
    y = start[1] + np.concatenate([[0.0], np.cumsum(dy)])[at]

    g_idx = np.clip(np.searchsorted(starts, times, side="right") - 1, 0, len(phases) - 1)
    theta, v, w, v_dot, w_dot = _evaluate_arrays(arr, g_idx, np.minimum(times, duration_s))
    after = times >= duration_s
    last = phases[-1]
    theta[after] = last.theta0_rad + last.dtheta_rad
    for column in (v, w, v_dot, w_dot):
        column[after] = 0.0
    # The ramps and bumps start at exactly zero; make the first sample an exact rest state too.
    v[0] = w[0] = v_dot[0] = w_dot[0] = 0.0
    table = np.column_stack([x, y, theta, v, w, v_dot, w_dot])
    times.flags.writeable = False
    table.flags.writeable = False
    return Trajectory(dt_s, tuple(phases), times, table, waypoints_m, corner_tolerance_m)


# ---------------------------------------------------------------------------------------------- primitives


def ramp_duration_s(dv_mps: float, limits: TrajectoryLimits) -> float:
    """Shortest raised-cosine ramp for a speed change |dv| within a_max and jerk_max (0 for dv = 0).

    Peak acceleration pi |dv| / (2 T), peak jerk pi^2 |dv| / (2 T^2).
    """
    dv = abs(dv_mps)
    if dv == 0.0:
        return 0.0
    return max(math.pi * dv / (2.0 * limits.a_max_mps2), math.pi * math.sqrt(dv / (2.0 * limits.jerk_max_mps3)))


def turn_duration_s(dtheta_rad: float, limits: TrajectoryLimits) -> float:
    """Shortest sin^2 turn-rate bump for a heading change |dtheta| within w_max, dw_max and ddw_max.

    Peak rate 2 |dtheta| / T, peak rate change 2 pi |dtheta| / T^2, peak angular jerk 4 pi^2 |dtheta| / T^3.
    """
    a = abs(dtheta_rad)
    if a == 0.0:
        return 0.0
    return max(
        2.0 * a / limits.w_max_radps,
        math.sqrt(math.tau * a / limits.dw_max_radps2),
        (2.0 * math.tau * math.pi * a / limits.ddw_max_radps3) ** (1.0 / 3.0),
    )


def _ramp_distance_m(v0: float, v1: float, limits: TrajectoryLimits) -> float:
    return 0.5 * (v0 + v1) * ramp_duration_s(v1 - v0, limits)


class _Planner:
    """Appends phases head to tail, carrying time and heading."""

    def __init__(self, theta0_rad: float) -> None:
        self.phases: list[Phase] = []
        self.t_s = 0.0
        self.theta_rad = theta0_rad
        self.v_mps = 0.0

    def _add(self, kind: str, duration_s: float, dv_mps: float = 0.0, dtheta_rad: float = 0.0) -> None:
        if duration_s <= 0.0:
            return
        self.phases.append(Phase(kind, self.t_s, duration_s, self.theta_rad, self.v_mps, dv_mps, dtheta_rad))
        self.t_s += duration_s
        self.theta_rad += dtheta_rad
        self.v_mps += dv_mps

    def ramp_to(self, v1_mps: float, limits: TrajectoryLimits) -> None:
        dv = v1_mps - self.v_mps
        self._add("accelerate" if dv > 0 else "decelerate", ramp_duration_s(dv, limits), dv_mps=dv)
        self.v_mps = v1_mps  # exact, whatever the rounding of v0 + dv

    def cruise(self, length_m: float) -> None:
        # A bisection leaves slivers of about 1e-16 m; a cruise shorter than a nanometre is no phase.
        if length_m > 1e-9 and self.v_mps > 0.0:
            self._add("cruise", length_m / self.v_mps)

    def turn(self, dtheta_rad: float, limits: TrajectoryLimits) -> None:
        self._add("turn" if self.v_mps > 0.0 else "spin", turn_duration_s(dtheta_rad, limits), dtheta_rad=dtheta_rad)

    def straight(self, length_m: float, v_end_mps: float, cap_mps: float, limits: TrajectoryLimits) -> None:
        """Cover ``length_m`` on a straight from the current speed to ``v_end_mps``, as fast as ``cap_mps``.

        Needs length_m >= the direct ramp's distance (checked by the caller).
        """
        v0, v1 = self.v_mps, v_end_mps

        def distance(vc: float) -> float:
            return _ramp_distance_m(v0, vc, limits) + _ramp_distance_m(vc, v1, limits)

        v_c = _largest(lambda vc: distance(vc) <= length_m, max(v0, v1), max(cap_mps, v0, v1))
        self.ramp_to(v_c, limits)
        self.cruise(length_m - distance(v_c))
        self.ramp_to(v1, limits)


def _largest(fits: Callable[[float], bool], lo: float, hi: float) -> float:
    """The largest v in [lo, hi] with fits(v), for fits monotone and fits(lo) true (bisection)."""
    if fits(hi):
        return hi
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if fits(mid) else (lo, mid)
    return lo


def _fit_leg(
    need_m: Callable[[float, float], float], length_m: float, v0: float, v1: float, floor_mps: float
) -> tuple[float, float]:
    """End speeds (v0, v1) lowered until ``need_m(v0, v1) <= length_m``.

    A rest end (speed 0) stays 0. The need grows with the faster end's speed, so that end comes down towards
    the slower one first; if even equal speeds do not fit, both come down together (the need then only
    holds the turns, growing with the common speed), not below ``floor_mps``.
    """
    if v0 > v1:
        if need_m(v1, v1) <= length_m:
            return _largest(lambda v: need_m(v, v1) <= length_m, v1, v0), v1
    elif need_m(v0, v0) <= length_m:
        return v0, _largest(lambda v: need_m(v0, v) <= length_m, v0, v1)
    # Both ends are corners here: a rest end would have made equal speeds (0, 0) fit.
    u = _largest(lambda u: need_m(u, u) <= length_m, floor_mps, min(v0, v1))
    return u, u


def _check_dt(dt_s: float) -> None:
    if not (isinstance(dt_s, int | float) and math.isfinite(dt_s) and dt_s > 0):
        raise TrajectoryError(f"dt_s must be a positive finite number of seconds, not {dt_s!r}")


# ---------------------------------------------------------------------------------------------- paper


PAPER_CRUISE_MPS = 0.4
PAPER_STRAIGHT_M = 1.5
PAPER_TURN_RAD = math.pi / 2.0


def paper_trajectory(limits: TrajectoryLimits = TrajectoryLimits(), dt_s: float = 0.01) -> Trajectory:
    """The built-in ``paper`` trajectory, in the spirit of paper 1's Fig. 4.

    From rest at the origin heading +x: speed up to 0.4 m/s (or v_max if lower), 1.5 m straight, a 90 degree
    left curve, 1.5 m straight, a 90 degree right curve, 1.5 m straight, slow down to rest (heading +x
    again). With the default limits: 20.3 s, ending at about (5.03, 2.97) m; each turn is 1.26 m of arc
    (mean radius 0.8 m, tightest 0.4 m where w reaches w_max).
    """
    _check_dt(dt_s)
    v_c = min(PAPER_CRUISE_MPS, limits.v_max_mps)
    plan = _Planner(0.0)
    plan.ramp_to(v_c, limits)
    plan.cruise(PAPER_STRAIGHT_M)
    plan.turn(+PAPER_TURN_RAD, limits)
    plan.cruise(PAPER_STRAIGHT_M)
    plan.turn(-PAPER_TURN_RAD, limits)
    plan.cruise(PAPER_STRAIGHT_M)
    plan.ramp_to(0.0, limits)
    return _build(plan.phases, dt_s, (0.0, 0.0))


# ---------------------------------------------------------------------------------------------- waypoints


@dataclass(frozen=True)
class _TurnShape:
    """A cut corner at unit speed; at speed v every length scales by v."""

    dtheta_rad: float
    duration_s: float
    t_in_m: float  # from the turn's start to the waypoint, along the incoming leg
    t_out_m: float  # from the waypoint to the turn's end, along the outgoing leg
    cut_m: float  # closest approach to the waypoint


def _turn_shape(dtheta_rad: float, limits: TrajectoryLimits) -> _TurnShape:
    T = turn_duration_s(dtheta_rad, limits)
    if T == 0.0:
        return _TurnShape(0.0, 0.0, 0.0, 0.0, 0.0)
    phase = Phase("turn", 0.0, T, 0.0, 1.0, 0.0, dtheta_rad)
    arr = _phase_arrays([phase])
    n_sub = 256
    edges = np.linspace(0.0, T, n_sub + 1)
    mid, half = 0.5 * (edges[:-1] + edges[1:]), 0.5 * (edges[1:] - edges[:-1])
    nodes = mid[:, None] + half[:, None] * _GL_X[None, :]
    theta, v, *_ = _evaluate_arrays(arr, np.zeros(nodes.shape, dtype=int), nodes)
    wts = half[:, None] * _GL_W[None, :]
    xs = np.concatenate([[0.0], np.cumsum(np.sum(wts * v * np.cos(theta), axis=1))])
    ys = np.concatenate([[0.0], np.cumsum(np.sum(wts * v * np.sin(theta), axis=1))])
    # The incoming leg is the X axis, the waypoint (t_in, 0); the turn ends t_out along the outgoing leg.
    t_out = ys[-1] / math.sin(dtheta_rad)
    t_in = xs[-1] - t_out * math.cos(dtheta_rad)
    cut = float(np.min(np.hypot(xs - t_in, ys)))
    return _TurnShape(dtheta_rad, T, float(t_in), float(t_out), cut)


def _finite_point(i: int, p: object) -> tuple[float, float]:
    try:
        x, y = p  # type: ignore[misc]
        x, y = float(x), float(y)
    except (TypeError, ValueError):
        raise TrajectoryError(f"waypoint {i} must be an (x_m, y_m) pair of numbers, not {p!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise TrajectoryError(f"waypoint {i} has a non-finite coordinate: ({x!r}, {y!r})")
    return x, y


def waypoint_trajectory(
    waypoints: Sequence[tuple[float, float]],
    limits: TrajectoryLimits = TrajectoryLimits(),
    start_heading_rad: float | None = None,
    *,
    leg_speeds_mps: Sequence[float] | None = None,
    corner_tolerance_m: float = 0.1,
    min_turn_speed_mps: float = 0.05,
    dt_s: float = 0.01,
) -> Trajectory:
    """Through ``waypoints`` [(x_m, y_m), ...] in order, from rest at the first to rest at the last.

    Corners are cut (see the module docstring): the path passes within ``corner_tolerance_m`` [m] of every
    interior waypoint, on the inside of the corner, and runs exactly along the legs between the turns.
    Each corner is taken at constant speed, the highest that keeps the cut within the tolerance, keeps below
    the caps of both adjacent legs, and lets the turns and speed ramps fit on the legs; it must not need
    less than ``min_turn_speed_mps`` (otherwise the corner is tighter than the limits allow, and this
    raises). The trajectory starts heading along the first leg; a ``start_heading_rad`` [rad, CCW from X]
    that differs from it adds a spin on the spot, at rest, before the first leg.

    ``leg_speeds_mps``: optional cruise-speed cap per leg (len(waypoints) - 1 values, leg i from waypoint i
    to i + 1), each at most v_max; the hook for per-leg mission speeds.

    Raises :class:`TrajectoryError` (before generating anything) for fewer than 2 waypoints, non-finite or
    repeated consecutive waypoints, a reversal (180 degree corner), a corner or leg too tight for the limits,
    bad speed caps, tolerance or dt.
    """
    _check_dt(dt_s)
    pts = [_finite_point(i, p) for i, p in enumerate(waypoints)]
    if len(pts) < 2:
        raise TrajectoryError(f"a trajectory needs at least 2 waypoints, got {len(pts)}")
    for name, value in (("corner_tolerance_m", corner_tolerance_m), ("min_turn_speed_mps", min_turn_speed_mps)):
        if not (math.isfinite(value) and value > 0):
            raise TrajectoryError(f"{name} must be a positive finite number, not {value!r}")
    if start_heading_rad is not None and not math.isfinite(start_heading_rad):
        raise TrajectoryError(f"start_heading_rad must be finite or None, not {start_heading_rad!r}")
    n_legs = len(pts) - 1
    if leg_speeds_mps is None:
        caps = [limits.v_max_mps] * n_legs
    else:
        caps = [float(c) for c in leg_speeds_mps]
        if len(caps) != n_legs:
            raise TrajectoryError(f"leg_speeds_mps needs one speed per leg ({n_legs}), got {len(caps)}")
        for j, c in enumerate(caps):
            if not (math.isfinite(c) and 0 < c <= limits.v_max_mps):
                raise TrajectoryError(f"leg_speeds_mps[{j}] must be in (0, v_max={limits.v_max_mps:g}] m/s, not {c!r}")
    if n_legs > 1 and min_turn_speed_mps > min(caps):
        raise TrajectoryError(
            f"min_turn_speed_mps={min_turn_speed_mps:g} exceeds the lowest leg speed {min(caps):g} m/s"
        )

    lengths, bearings = [], []
    for j in range(n_legs):
        (x0, y0), (x1, y1) = pts[j], pts[j + 1]
        length = math.hypot(x1 - x0, y1 - y0)
        if length < 1e-6:
            raise TrajectoryError(f"waypoints {j} and {j + 1} coincide at ({x0:g}, {y0:g}); remove the duplicate")
        lengths.append(length)
        bearings.append(math.atan2(y1 - y0, x1 - x0))

    # Event i sits at waypoint i: rest at both ends, a cut corner in between.
    shapes = [_TurnShape(0.0, 0.0, 0.0, 0.0, 0.0)]
    for i in range(1, n_legs):
        dtheta = wrap_angle_rad(bearings[i] - bearings[i - 1])
        if abs(dtheta) < 1e-12:
            dtheta = 0.0
        if abs(dtheta) > math.pi * (1.0 - 1e-9):
            raise TrajectoryError(
                f"waypoint {i} ({pts[i][0]:g}, {pts[i][1]:g}) reverses direction (180 degree corner); a corner-"
                "cutting turn cannot do that: add a waypoint to the side"
            )
        shapes.append(_turn_shape(dtheta, limits))
    shapes.append(_TurnShape(0.0, 0.0, 0.0, 0.0, 0.0))

    speeds = [0.0] * (n_legs + 1)
    for i in range(1, n_legs):
        cap = min(caps[i - 1], caps[i])
        cut = shapes[i].cut_m
        if cut * min_turn_speed_mps > corner_tolerance_m:
            raise TrajectoryError(
                f"the {math.degrees(abs(shapes[i].dtheta_rad)):.1f} degree corner at waypoint {i} "
                f"({pts[i][0]:g}, {pts[i][1]:g}) is tighter than the limits allow: even at min_turn_speed_mps="
                f"{min_turn_speed_mps:g} it passes {cut * min_turn_speed_mps:.3f} m from the waypoint, more than "
                f"corner_tolerance_m={corner_tolerance_m:g}"
            )
        speeds[i] = min(cap, corner_tolerance_m / cut) if cut > 0 else cap

    def need_m(j: int, v0: float, v1: float) -> float:
        """Length leg j needs with speeds v0 at its start and v1 at its end."""
        return v0 * shapes[j].t_out_m + v1 * shapes[j + 1].t_in_m + _ramp_distance_m(v0, v1, limits)

    def floor(i: int) -> float:
        return 0.0 if i in (0, n_legs) else min_turn_speed_mps

    for j in range(n_legs):
        need = need_m(j, floor(j), floor(j + 1))
        if need > lengths[j]:
            raise TrajectoryError(
                f"leg {j} from waypoint {j} ({pts[j][0]:g}, {pts[j][1]:g}) to waypoint {j + 1} ({pts[j + 1][0]:g}, "
                f"{pts[j + 1][1]:g}) is {lengths[j]:.3f} m long, too short for the turns at its ends even at "
                f"min_turn_speed_mps={min_turn_speed_mps:g} (needs {need:.3f} m)"
            )

    # Lower corner speeds until every leg fits. Speeds only fall, and never below the floor because every leg
    # fits at the floor (checked above); lowering one end can lengthen the neighbouring leg's speed ramp, so
    # sweep until nothing changes.
    for _ in range(1000):
        changed = False
        for j in range(n_legs):
            if need_m(j, speeds[j], speeds[j + 1]) > lengths[j]:
                speeds[j], speeds[j + 1] = _fit_leg(
                    lambda v0, v1, j=j: need_m(j, v0, v1), lengths[j], speeds[j], speeds[j + 1], min_turn_speed_mps
                )
                changed = True
        if not changed:
            break
    else:  # pragma: no cover - the speeds fall monotonically to a fit; this guards the loop
        raise TrajectoryError("could not fit the corner speeds to the legs; space the waypoints further apart")

    theta0 = bearings[0]
    plan = _Planner(theta0 if start_heading_rad is None else start_heading_rad)
    if start_heading_rad is not None:
        spin = wrap_angle_rad(bearings[0] - start_heading_rad)
        if abs(spin) > 1e-12:
            plan.turn(spin, limits)
        plan.theta_rad = start_heading_rad + spin  # heading along the first leg, modulo 2 pi
    for j in range(n_legs):
        v0, v1 = speeds[j], speeds[j + 1]
        free = lengths[j] - v0 * shapes[j].t_out_m - v1 * shapes[j + 1].t_in_m
        plan.straight(max(free, 0.0), v1, caps[j], limits)
        if j + 1 < n_legs:
            plan.turn(shapes[j + 1].dtheta_rad, limits)
    if not plan.phases:  # pragma: no cover - a leg always has a ramp up and down
        raise TrajectoryError("empty trajectory")
    return _build(plan.phases, dt_s, pts[0], tuple(pts), corner_tolerance_m)
