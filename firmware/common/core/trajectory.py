"""Path generator of paper 1: the reference p_r, q_r and dq_r/dt that every tracker follows.

Paper 1 assumes "a predesigned path generator produces continuous desired trajectories"; this module builds
them as a sequence of :class:`Phase` s with closed-form speed and turn rate (raised-cosine speed ramps,
sin^2 turn-rate bumps, spins at rest), so that p_r is C2, q_r is C1 and dq_r/dt is continuous, all within
:class:`TrajectoryLimits`, and every sample is exact rather than interpolated. The posture is evaluated on
demand from the phases (closed form on straights, Gauss-Legendre quadrature in turns), so memory and cost
do not grow with the distance. Waypoint trajectories are planned by ``firmware.common.core.waypoint_plan``.
The formulas and their reasons: docs/wmr.md, "The path generator".

Frame: x forward, y left, theta counter-clockwise from the X axis; q = (v [m/s], w [rad/s]).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np

from firmware.common.core.tracking_error import Posture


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


# ---------------------------------------------------------------------------------------------- geometry

# A turn's position is integrated from the nearest checkpoint at or before the sample: the turn is cut into
# TURN_PIECES equal pieces, whose ends are computed once per phase. A 6-point Gauss-Legendre rule on a
# sixteenth of a sin^2 turn of up to 180 degrees integrates eq. (2) to about 1e-16 of the turn's length
# (checked against 30-digit quadrature), and a sample costs 6 evaluations of the integrand.
TURN_PIECES = 16
_GL_X, _GL_W = np.polynomial.legendre.leggauss(6)
_GL_PAIRS = tuple(zip(_GL_X.tolist(), _GL_W.tolist(), strict=True))

Point = tuple[float, float]


def _straight_m(phase: Phase, tau_s: float) -> float:
    """Distance covered ``tau_s`` into a phase without a heading change (closed form of the ramp's integral)."""
    T = phase.duration_s
    return phase.v0_mps * tau_s + phase.dv_mps * 0.5 * (tau_s - T / math.pi * math.sin(math.pi * tau_s / T))


def _quadrature(phase: Phase, a_s: float, b_s: float) -> Point:
    """Displacement (dx, dy) [m] from ``a_s`` to ``b_s`` into ``phase``: eq. (2) by Gauss-Legendre."""
    T = phase.duration_s
    w_p = 2.0 * phase.dtheta_rad / T
    theta0, v0, dv = phase.theta0_rad, phase.v0_mps, phase.dv_mps
    mid, half = 0.5 * (a_s + b_s), 0.5 * (b_s - a_s)
    dx = dy = 0.0
    for x, w in _GL_PAIRS:
        tau = mid + half * x
        u = tau / T
        theta = theta0 + w_p * (0.5 * tau - T / (2.0 * math.tau) * math.sin(math.tau * u))
        v = v0 + dv * 0.5 * (1.0 - math.cos(math.pi * u)) if dv else v0
        dx += w * v * math.cos(theta)
        dy += w * v * math.sin(theta)
    return dx * half, dy * half


# The quadrature nodes of every piece as fractions of the turn's duration, and their weights (x 1/2 of a piece).
_PIECE_U = (np.arange(TURN_PIECES)[:, None] + 0.5 * (1.0 + _GL_X[None, :])) / TURN_PIECES
_PIECE_W = np.broadcast_to(_GL_W[None, :] * (0.5 / TURN_PIECES), _PIECE_U.shape)
_PIECE_SIN2 = np.sin(math.tau * _PIECE_U)  # what the heading and the speed need at the nodes, once
_PIECE_RAMP = 0.5 * (1.0 - np.cos(math.pi * _PIECE_U))


def turn_checkpoints(phase: Phase) -> tuple[Point, ...]:
    """Displacements from the phase's start to the ends of its TURN_PIECES pieces (TURN_PIECES + 1 points).

    The same rule as a sample's (:func:`phase_displacement`), all pieces at once.
    """
    T = phase.duration_s
    w_p = 2.0 * phase.dtheta_rad / T
    theta = phase.theta0_rad + (w_p * T) * (0.5 * _PIECE_U - _PIECE_SIN2 / (2.0 * math.tau))
    v = phase.v0_mps + phase.dv_mps * _PIECE_RAMP
    weight = _PIECE_W * (T * v)
    xs = np.concatenate([[0.0], np.cumsum(np.sum(weight * np.cos(theta), axis=1))])
    ys = np.concatenate([[0.0], np.cumsum(np.sum(weight * np.sin(theta), axis=1))])
    return tuple(zip(xs.tolist(), ys.tolist(), strict=True))


def phase_displacement(phase: Phase, tau_s: float, checkpoints: Sequence[Point]) -> Point:
    """Displacement [m] from the start of ``phase`` to ``tau_s`` into it (``checkpoints`` of a turn, else ())."""
    if not checkpoints:  # a straight or a spin
        s = _straight_m(phase, tau_s)
        return s * math.cos(phase.theta0_rad), s * math.sin(phase.theta0_rad)
    T = phase.duration_s
    j = min(int(tau_s / T * TURN_PIECES), TURN_PIECES - 1)
    a = T * j / TURN_PIECES
    if a > tau_s:  # tau_s / T rounded up across a piece's end
        j -= 1
        a = T * j / TURN_PIECES
    x, y = checkpoints[j]
    dx, dy = _quadrature(phase, a, tau_s)
    return x + dx, y + dy


def phase_geometry(phase: Phase) -> tuple[Point, tuple[Point, ...]]:
    """What a trajectory keeps of ``phase``: its whole displacement [m] and its checkpoints (a turn's, else ())."""
    if phase.dtheta_rad == 0.0:
        return phase_displacement(phase, phase.duration_s, ()), ()
    if phase.v0_mps == 0.0 and phase.dv_mps == 0.0:
        return (0.0, 0.0), ()  # a spin: it turns on the spot
    checkpoints = turn_checkpoints(phase)
    return checkpoints[-1], checkpoints


# ---------------------------------------------------------------------------------------------- trajectory


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A reference trajectory from rest to rest, evaluated exactly at any time from its phases.

    ``origins_m[k]`` is where phase k starts (the last entry: the end); ``checkpoints_m[k]`` a turn's points
    of :func:`turn_checkpoints` (() for a straight or a spin). Memory is O(number of phases), whatever the
    duration. ``pass_times_s[i]``: when the reference passes waypoint i (a cut corner's midpoint, on the
    corner's bisector; 0 for the first, the duration for the last); () when built without waypoints.
    ``dt_s`` is the grid of :attr:`times_s` and :attr:`table`, for analysis only.
    """

    dt_s: float
    phases: tuple[Phase, ...]
    origins_m: tuple[Point, ...]
    checkpoints_m: tuple[tuple[Point, ...], ...]
    waypoints_m: tuple[Point, ...] = ()
    corner_tolerance_m: float = 0.0  # the largest distance the path passes from an interior waypoint
    pass_times_s: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "_starts", tuple(p.t0_s for p in self.phases))

    @property
    def duration_s(self) -> float:
        return self.phases[-1].t1_s

    @property
    def start(self) -> ReferenceSample:
        x, y = self.origins_m[0]
        return ReferenceSample(x, y, self.phases[0].theta0_rad, 0.0, 0.0, 0.0, 0.0)

    @property
    def end(self) -> ReferenceSample:
        """The final rest state, held for every t >= duration_s."""
        x, y = self.origins_m[-1]
        last = self.phases[-1]
        return ReferenceSample(x, y, last.theta0_rad + last.dtheta_rad, 0.0, 0.0, 0.0, 0.0)

    def sample(self, t_s: float) -> ReferenceSample:
        """The reference at ``t_s`` [s] from the start; the start state before 0, the rest state after the end."""
        if not math.isfinite(t_s):
            raise TrajectoryError(f"sample time must be finite, not {t_s!r}")
        if t_s <= 0.0:
            return self.start
        if t_s >= self.duration_s:
            return self.end
        k = max(bisect_right(self._starts, t_s) - 1, 0)  # type: ignore[attr-defined]
        phase = self.phases[k]
        tau = t_s - phase.t0_s
        theta, v, w, v_dot, w_dot = phase.evaluate(tau)
        dx, dy = phase_displacement(phase, tau, self.checkpoints_m[k])
        x0, y0 = self.origins_m[k]
        return ReferenceSample(x0 + dx, y0 + dy, theta, v, w, v_dot, w_dot)

    # For analysis, plots and tests: the samples on the grid k dt_s (the last at or after the end), computed
    # at each access, O(duration / dt_s) memory. The firmware never uses these.
    @property
    def times_s(self) -> np.ndarray:
        n = math.ceil(self.duration_s / self.dt_s - 1e-9) + 1
        times = np.arange(n, dtype=float) * self.dt_s
        times.flags.writeable = False
        return times

    @property
    def table(self) -> np.ndarray:
        """The :class:`ReferenceSample` fields (columns in that order) at :attr:`times_s`; read-only."""
        table = np.array([self.sample(t) for t in self.times_s.tolist()], dtype=float)
        table.flags.writeable = False
        return table


def build(
    phases: Sequence[Phase],
    dt_s: float,
    start: Point,
    waypoints_m: tuple[Point, ...] = (),
    corner_tolerance_m: float = 0.0,
    pass_times_s: tuple[float, ...] = (),
) -> Trajectory:
    """The trajectory of ``phases`` from ``start`` [m]: each phase's start position and checkpoints, once."""
    origins, checkpoints = [start], []
    x, y = start
    for phase in phases:
        (dx, dy), points = phase_geometry(phase)
        x, y = x + dx, y + dy
        origins.append((x, y))
        checkpoints.append(points)
    return Trajectory(
        dt_s, tuple(phases), tuple(origins), tuple(checkpoints), waypoints_m, corner_tolerance_m, pass_times_s
    )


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


def ramp_distance_m(v0: float, v1: float, limits: TrajectoryLimits) -> float:
    return 0.5 * (v0 + v1) * ramp_duration_s(v1 - v0, limits)


class Planner:
    """Appends phases head to tail, carrying time, heading and speed."""

    def __init__(self, theta0_rad: float, t_s: float = 0.0, v_mps: float = 0.0) -> None:
        self.phases: list[Phase] = []
        self.t_s = t_s
        self.theta_rad = theta0_rad
        self.v_mps = v_mps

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
            return ramp_distance_m(v0, vc, limits) + ramp_distance_m(vc, v1, limits)

        v_c = largest(lambda vc: distance(vc) <= length_m, max(v0, v1), max(cap_mps, v0, v1))
        self.ramp_to(v_c, limits)
        self.cruise(length_m - distance(v_c))
        self.ramp_to(v1, limits)


def largest(fits: Callable[[float], bool], lo: float, hi: float) -> float:
    """The largest v in [lo, hi] with fits(v), for fits monotone and fits(lo) true (bisection).

    Stops when the interval cannot shrink any more (mid equals an end): the further halvings of a fixed
    100 would not change the result.
    """
    if fits(hi):
        return hi
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        lo, hi = (mid, hi) if fits(mid) else (lo, mid)
    return lo


def check_dt(dt_s: float) -> None:
    if not (isinstance(dt_s, int | float) and math.isfinite(dt_s) and dt_s > 0):
        raise TrajectoryError(f"dt_s must be a positive finite number of seconds, not {dt_s!r}")


# ---------------------------------------------------------------------------------------------- paper


PAPER_CRUISE_MPS = 0.4
PAPER_STRAIGHT_M = 1.5
PAPER_TURN_RAD = math.pi / 2.0


DEFAULT_LIMITS = TrajectoryLimits()


def paper_trajectory(limits: TrajectoryLimits = DEFAULT_LIMITS, dt_s: float = 0.01) -> Trajectory:
    """The built-in ``paper`` trajectory, in the spirit of paper 1's Fig. 4.

    From rest at the origin heading +x: speed up to 0.4 m/s (or v_max if lower), 1.5 m straight, a 90 degree
    left curve, 1.5 m straight, a 90 degree right curve, 1.5 m straight, slow down to rest (heading +x
    again). With the default limits: 20.3 s, ending at about (5.03, 2.97) m; each turn is 1.26 m of arc
    (mean radius 0.8 m, tightest 0.4 m where w reaches w_max).
    """
    check_dt(dt_s)
    v_c = min(PAPER_CRUISE_MPS, limits.v_max_mps)
    plan = Planner(0.0)
    plan.ramp_to(v_c, limits)
    plan.cruise(PAPER_STRAIGHT_M)
    plan.turn(+PAPER_TURN_RAD, limits)
    plan.cruise(PAPER_STRAIGHT_M)
    plan.turn(-PAPER_TURN_RAD, limits)
    plan.cruise(PAPER_STRAIGHT_M)
    plan.ramp_to(0.0, limits)
    return build(plan.phases, dt_s, (0.0, 0.0))
