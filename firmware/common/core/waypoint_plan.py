"""Waypoint trajectories with cut corners, planned in bounded steps so that no control tick plans for long.

Corners of :func:`waypoint_trajectory` are **cut**: a symmetric turn starts on the incoming leg and ends on
the outgoing leg, and passes inside the waypoint at a distance of at most ``corner_tolerance_m``; the first
and last waypoints are reached exactly, at rest. The speed through each corner is the highest that keeps the
cut within the tolerance and lets the turns and speed ramps fit on the legs (see
``firmware.common.core.trajectory`` for the phases and how they are evaluated).

Planning is O(waypoints). So that a long mission cannot stall the control loop, the same computation is
also a value, :class:`WaypointPlan`, that :func:`advance` takes a bounded number of *work units* further
(one unit is about a microsecond of this computation on the reference machine; each step's cost is an
estimate fixed here, so the split is deterministic and a lockstep run is reproducible).
:func:`waypoint_trajectory` runs a plan to its end in one call, with the same result.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

from firmware.common.core.tracking_error import wrap_angle_rad
from firmware.common.core.trajectory import (
    DEFAULT_LIMITS,
    TURN_PIECES,
    Phase,
    Planner,
    Point,
    Trajectory,
    TrajectoryError,
    TrajectoryLimits,
    check_dt,
    largest,
    phase_geometry,
    ramp_distance_m,
    turn_checkpoints,
    turn_duration_s,
)

# Work units (about microseconds, measured with tools/time_mission_planning.py on the 2-core reference machine)
# of one item of each stage. A turn's shape is 16 x 6 evaluations of the integrand; a leg's corner-speed fit
# and a straight's cruise speed are bisections; the rest is arithmetic.
UNIT_COST = {
    "points": 1,
    "args": 0.2,
    "legs": 2,
    "shapes": 90,
    "speeds": 2,
    "floor": 3,
    "sweep": 3,
    "fit": 60,
    "plan": 100,
    "build": 3,
    "build_turn": 12,
}


@dataclass(frozen=True)
class TurnShape:
    """A cut corner at unit speed; at speed v every length scales by v."""

    dtheta_rad: float
    duration_s: float
    t_in_m: float  # from the turn's start to the waypoint, along the incoming leg
    t_out_m: float  # from the waypoint to the turn's end, along the outgoing leg
    cut_m: float  # closest approach to the waypoint
    checkpoints: tuple[Point, ...] = ()  # the turn's checkpoints (firmware.common.core.trajectory) at unit speed


NO_TURN = TurnShape(0.0, 0.0, 0.0, 0.0, 0.0)


def turn_shape(dtheta_rad: float, limits: TrajectoryLimits) -> TurnShape:
    """The cut corner of a heading change ``dtheta_rad``; its closest approach is the turn's midpoint (by
    symmetry about the corner's bisector)."""
    T = turn_duration_s(dtheta_rad, limits)
    if T == 0.0:
        return NO_TURN
    points = turn_checkpoints(Phase("turn", 0.0, T, 0.0, 1.0, 0.0, dtheta_rad))
    (x_end, y_end), (x_mid, y_mid) = points[-1], points[TURN_PIECES // 2]
    # The incoming leg is the X axis, the waypoint (t_in, 0); the turn ends t_out along the outgoing leg.
    t_out = y_end / math.sin(dtheta_rad)
    t_in = x_end - t_out * math.cos(dtheta_rad)
    return TurnShape(dtheta_rad, T, t_in, t_out, math.hypot(x_mid - t_in, y_mid), points)


def _turn_geometry(phase: Phase, unit: Sequence[Point]) -> tuple[Point, tuple[Point, ...]]:
    """:func:`phase_geometry` of a constant-speed turn from its shape at unit speed heading along X: the same
    points scaled by the speed and rotated by the start heading."""
    v, c, s = phase.v0_mps, math.cos(phase.theta0_rad), math.sin(phase.theta0_rad)
    points = tuple((v * (c * x - s * y), v * (s * x + c * y)) for x, y in unit)
    return points[-1], points


def _finite_point(i: int, p: object) -> Point:
    try:
        x, y = p  # type: ignore[misc]
        x, y = float(x), float(y)
    except (TypeError, ValueError):
        raise TrajectoryError(f"waypoint {i} must be an (x_m, y_m) pair of numbers, not {p!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise TrajectoryError(f"waypoint {i} has a non-finite coordinate: ({x!r}, {y!r})")
    return x, y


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
            return largest(lambda v: need_m(v, v1) <= length_m, v1, v0), v1
    elif need_m(v0, v0) <= length_m:
        return v0, largest(lambda v: need_m(v0, v) <= length_m, v0, v1)
    # Both ends are corners here: a rest end would have made equal speeds (0, 0) fit.
    u = largest(lambda u: need_m(u, u) <= length_m, floor_mps, min(v0, v1))
    return u, u


@dataclass(frozen=True)
class _Request:
    waypoints: tuple
    limits: TrajectoryLimits
    start_heading_rad: float | None
    leg_speeds_mps: tuple | None
    corner_tolerance_m: float
    min_turn_speed_mps: float
    dt_s: float


class WaypointPlan(NamedTuple):
    """A :func:`waypoint_trajectory` being computed; :func:`advance` takes it further, ``trajectory`` is the
    result once ``done``. Each field is what the stages have computed so far (see :func:`advance`); a named
    tuple because every step makes a new one."""

    request: _Request
    stage: str = "points"
    index: int = 0  # the next item of the stage
    pts: tuple[Point, ...] = ()
    caps: tuple[float, ...] = ()
    lengths: tuple[float, ...] = ()
    bearings: tuple[float, ...] = ()
    shapes: tuple[TurnShape, ...] = ()
    speeds: tuple[float, ...] = ()
    sweep: int = 0
    dirty: tuple[int, ...] = ()  # legs the corner-speed sweep still checks (a heap), and in the next sweep
    dirty_next: tuple[int, ...] = ()
    phases: tuple[Phase, ...] = ()
    units: tuple[tuple[Point, ...], ...] = ()  # per phase: a turn's checkpoints at unit speed, else ()
    head: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the planner's time, heading and speed
    pass_times_s: tuple[float, ...] = ()
    origins: tuple[Point, ...] = ()
    checkpoints: tuple[tuple[Point, ...], ...] = ()
    trajectory: Trajectory | None = None

    @property
    def done(self) -> bool:
        return self.trajectory is not None

    @property
    def n_legs(self) -> int:
        return len(self.pts) - 1


def plan_waypoints(
    waypoints: Sequence[tuple[float, float]],
    limits: TrajectoryLimits = DEFAULT_LIMITS,
    start_heading_rad: float | None = None,
    *,
    leg_speeds_mps: Sequence[float] | None = None,
    corner_tolerance_m: float = 0.1,
    min_turn_speed_mps: float = 0.05,
    dt_s: float = 0.01,
) -> WaypointPlan:
    """The plan of :func:`waypoint_trajectory` with these arguments, nothing computed yet."""
    check_dt(dt_s)
    caps = None if leg_speeds_mps is None else tuple(leg_speeds_mps)
    request = _Request(tuple(waypoints), limits, start_heading_rad, caps, corner_tolerance_m, min_turn_speed_mps, dt_s)
    return WaypointPlan(request)


def advance(plan: WaypointPlan, budget: float) -> tuple[WaypointPlan, float]:
    """``plan`` taken further by about ``budget`` work units (at least one step): (plan, units spent).

    Raises :class:`TrajectoryError` when the request turns out impossible, in the order
    :func:`waypoint_trajectory` documents (bad input before any geometry is generated).
    """
    spent = 0.0
    while not plan.done and (spent == 0.0 or spent < budget):
        plan, cost = _STAGES[plan.stage](plan, budget - spent)
        spent += cost
    return plan, spent


def waypoint_trajectory(
    waypoints: Sequence[tuple[float, float]],
    limits: TrajectoryLimits = DEFAULT_LIMITS,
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
    to i + 1), each at most v_max; the hook for per-leg mission speeds. ``dt_s``: the trajectory's
    analysis grid (:attr:`Trajectory.table`).

    Raises :class:`TrajectoryError` (before generating anything) for fewer than 2 waypoints, non-finite or
    repeated consecutive waypoints, a reversal (180 degree corner), a corner or leg too tight for the limits,
    bad speed caps, tolerance or dt.
    """
    plan = plan_waypoints(
        waypoints,
        limits,
        start_heading_rad,
        leg_speeds_mps=leg_speeds_mps,
        corner_tolerance_m=corner_tolerance_m,
        min_turn_speed_mps=min_turn_speed_mps,
        dt_s=dt_s,
    )
    plan, _ = advance(plan, math.inf)
    assert plan.trajectory is not None
    return plan.trajectory


# ---------------------------------------------------------------------------------------------- stages
# Each takes the plan and the units left and returns (plan, units spent), after at least one item.


def _chunk(plan: WaypointPlan, budget: float, cost: str, count: int) -> range:
    """The items of this step: from ``plan.index``, as many as ``budget`` allows (at least one)."""
    first = plan.index
    return range(first, min(count, first + max(1, int(min(budget, 1e9) / UNIT_COST[cost]))))


def _stage_points(plan: WaypointPlan, budget: float) -> tuple[WaypointPlan, float]:
    raw, pts = plan.request.waypoints, list(plan.pts)
    items = _chunk(plan, budget, "points", len(raw))
    for i in items:
        pts.append(_finite_point(i, raw[i]))
    plan = plan._replace(pts=tuple(pts), index=items.stop)
    if items.stop == len(raw):
        plan = plan._replace(stage="args", index=0)
    return plan, len(items) * UNIT_COST["points"] + 1


def _stage_args(plan: WaypointPlan, _budget: float) -> tuple[WaypointPlan, float]:
    req, pts = plan.request, plan.pts
    if len(pts) < 2:
        raise TrajectoryError(f"a trajectory needs at least 2 waypoints, got {len(pts)}")
    for name, value in (("corner_tolerance_m", req.corner_tolerance_m), ("min_turn_speed_mps", req.min_turn_speed_mps)):
        if not (math.isfinite(value) and value > 0):
            raise TrajectoryError(f"{name} must be a positive finite number, not {value!r}")
    if req.start_heading_rad is not None and not math.isfinite(req.start_heading_rad):
        raise TrajectoryError(f"start_heading_rad must be finite or None, not {req.start_heading_rad!r}")
    n_legs, v_max = len(pts) - 1, req.limits.v_max_mps
    if req.leg_speeds_mps is None:
        caps = [v_max] * n_legs
    else:
        caps = [float(c) for c in req.leg_speeds_mps]
        if len(caps) != n_legs:
            raise TrajectoryError(f"leg_speeds_mps needs one speed per leg ({n_legs}), got {len(caps)}")
        for j, c in enumerate(caps):
            if not (math.isfinite(c) and 0 < c <= v_max):
                raise TrajectoryError(f"leg_speeds_mps[{j}] must be in (0, v_max={v_max:g}] m/s, not {c!r}")
    if n_legs > 1 and req.min_turn_speed_mps > min(caps):
        raise TrajectoryError(
            f"min_turn_speed_mps={req.min_turn_speed_mps:g} exceeds the lowest leg speed {min(caps):g} m/s"
        )
    return plan._replace(caps=tuple(caps), stage="legs", index=0), n_legs * UNIT_COST["args"] + 1


def _stage_legs(plan: WaypointPlan, budget: float) -> tuple[WaypointPlan, float]:
    pts, lengths, bearings = plan.pts, list(plan.lengths), list(plan.bearings)
    items = _chunk(plan, budget, "legs", plan.n_legs)
    for j in items:
        (x0, y0), (x1, y1) = pts[j], pts[j + 1]
        length = math.hypot(x1 - x0, y1 - y0)
        if length < 1e-6:
            raise TrajectoryError(f"waypoints {j} and {j + 1} coincide at ({x0:g}, {y0:g}); remove the duplicate")
        lengths.append(length)
        bearings.append(math.atan2(y1 - y0, x1 - x0))
    plan = plan._replace(lengths=tuple(lengths), bearings=tuple(bearings), index=items.stop)
    if items.stop == plan.n_legs:  # event i sits at waypoint i: rest at both ends, a cut corner in between
        plan = plan._replace(stage="shapes", index=1, shapes=(NO_TURN,))
    return plan, len(items) * UNIT_COST["legs"]


def _stage_shapes(plan: WaypointPlan, budget: float) -> tuple[WaypointPlan, float]:
    pts, bearings, shapes, i = plan.pts, plan.bearings, list(plan.shapes), plan.index
    start, spent = i, 0.0
    while i < plan.n_legs and (i == start or spent < budget):
        dtheta = wrap_angle_rad(bearings[i] - bearings[i - 1])
        if abs(dtheta) < 1e-12:
            dtheta = 0.0
        if abs(dtheta) > math.pi * (1.0 - 1e-9):
            raise TrajectoryError(
                f"waypoint {i} ({pts[i][0]:g}, {pts[i][1]:g}) reverses direction (180 degree corner); a corner-"
                "cutting turn cannot do that: add a waypoint to the side"
            )
        shapes.append(turn_shape(dtheta, plan.request.limits))
        spent += UNIT_COST["shapes"] if dtheta else UNIT_COST["speeds"]
        i += 1
    if i < plan.n_legs:
        return plan._replace(shapes=tuple(shapes), index=i), spent
    shapes.append(NO_TURN)
    return plan._replace(shapes=tuple(shapes), stage="speeds", index=1, speeds=(0.0,) * (plan.n_legs + 1)), spent + 1


def _stage_speeds(plan: WaypointPlan, budget: float) -> tuple[WaypointPlan, float]:
    req, pts, shapes, speeds = plan.request, plan.pts, plan.shapes, list(plan.speeds)
    items = _chunk(plan, budget, "speeds", plan.n_legs)
    for i in items:
        cap = min(plan.caps[i - 1], plan.caps[i])
        cut = shapes[i].cut_m
        if cut * req.min_turn_speed_mps > req.corner_tolerance_m:
            raise TrajectoryError(
                f"the {math.degrees(abs(shapes[i].dtheta_rad)):.1f} degree corner at waypoint {i} "
                f"({pts[i][0]:g}, {pts[i][1]:g}) is tighter than the limits allow: even at min_turn_speed_mps="
                f"{req.min_turn_speed_mps:g} it passes {cut * req.min_turn_speed_mps:.3f} m from the waypoint, "
                f"more than corner_tolerance_m={req.corner_tolerance_m:g}"
            )
        speeds[i] = min(cap, req.corner_tolerance_m / cut) if cut > 0 else cap
    cost = max(len(items), 1) * UNIT_COST["speeds"]
    if items.stop < plan.n_legs:
        return plan._replace(speeds=tuple(speeds), index=items.stop), cost
    return plan._replace(speeds=tuple(speeds), stage="floor", index=0), cost


def _need_m(plan: WaypointPlan, j: int, v0: float, v1: float) -> float:
    """Length leg j needs with speeds v0 at its start and v1 at its end."""
    shapes = plan.shapes
    return v0 * shapes[j].t_out_m + v1 * shapes[j + 1].t_in_m + ramp_distance_m(v0, v1, plan.request.limits)


def _floor(plan: WaypointPlan, i: int) -> float:
    return 0.0 if i in (0, plan.n_legs) else plan.request.min_turn_speed_mps


def _stage_floor(plan: WaypointPlan, budget: float) -> tuple[WaypointPlan, float]:
    pts = plan.pts
    items = _chunk(plan, budget, "floor", plan.n_legs)
    for j in items:
        need = _need_m(plan, j, _floor(plan, j), _floor(plan, j + 1))
        if need > plan.lengths[j]:
            raise TrajectoryError(
                f"leg {j} from waypoint {j} ({pts[j][0]:g}, {pts[j][1]:g}) to waypoint {j + 1} ({pts[j + 1][0]:g}, "
                f"{pts[j + 1][1]:g}) is {plan.lengths[j]:.3f} m long, too short for the turns at its ends even at "
                f"min_turn_speed_mps={plan.request.min_turn_speed_mps:g} (needs {need:.3f} m)"
            )
    cost = len(items) * UNIT_COST["floor"]
    if items.stop < plan.n_legs:
        return plan._replace(index=items.stop), cost
    return plan._replace(stage="sweep", index=0, sweep=0, dirty=tuple(range(plan.n_legs))), cost


def _stage_sweep(plan: WaypointPlan, budget: float) -> tuple[WaypointPlan, float]:
    """Lower corner speeds until every leg fits. Speeds only fall, and never below the floor because every leg
    fits at the floor (checked before); lowering one end can lengthen the neighbouring leg's speed ramp, so
    sweep the legs in order until nothing changes.

    A leg that fitted and whose end speeds have not changed since still fits, so a sweep visits only the legs
    next to a changed speed (``dirty``: this sweep's, in order; ``dirty_next``: legs behind a change, for the
    next sweep). The fits happen in the same order, with the same result, as sweeping every leg.
    """
    speeds, dirty, later = list(plan.speeds), list(plan.dirty), set(plan.dirty_next)
    spent, last = 0.0, plan.n_legs
    while dirty and (spent == 0.0 or spent < budget):
        j = heapq.heappop(dirty)
        while dirty and dirty[0] == j:
            heapq.heappop(dirty)
        spent += UNIT_COST["sweep"]
        if _need_m(plan, j, speeds[j], speeds[j + 1]) <= plan.lengths[j]:
            continue
        v0, v1 = _fit_leg(
            lambda v0, v1, j=j: _need_m(plan, j, v0, v1),
            plan.lengths[j],
            speeds[j],
            speeds[j + 1],
            plan.request.min_turn_speed_mps,
        )
        if v0 != speeds[j] and j > 0:
            later.add(j - 1)
        if v1 != speeds[j + 1] and j + 1 < last:
            heapq.heappush(dirty, j + 1)
        speeds[j], speeds[j + 1] = v0, v1
        spent += UNIT_COST["fit"]
    plan = plan._replace(speeds=tuple(speeds), dirty=tuple(dirty), dirty_next=tuple(sorted(later)))
    if dirty:
        return plan, spent
    if not later:
        return plan._replace(stage="plan", index=0), spent
    if plan.sweep + 1 >= 1000:  # pragma: no cover - the speeds fall monotonically to a fit; this guards the loop
        raise TrajectoryError("could not fit the corner speeds to the legs; space the waypoints further apart")
    return plan._replace(dirty=plan.dirty_next, dirty_next=(), sweep=plan.sweep + 1), spent


def _stage_plan(plan: WaypointPlan, budget: float) -> tuple[WaypointPlan, float]:
    req, limits, shapes, speeds = plan.request, plan.request.limits, plan.shapes, plan.speeds
    j, spent, times, units = plan.index, 0.0, list(plan.pass_times_s), list(plan.units)
    if j == 0:
        planner = Planner(plan.bearings[0] if req.start_heading_rad is None else req.start_heading_rad)
        if req.start_heading_rad is not None:
            spin = wrap_angle_rad(plan.bearings[0] - req.start_heading_rad)
            if abs(spin) > 1e-12:
                planner.turn(spin, limits)
            planner.theta_rad = req.start_heading_rad + spin  # heading along the first leg, modulo 2 pi
        times, units = [0.0], [()] * len(planner.phases)
    else:
        t_s, theta, v = plan.head
        planner = Planner(theta, t_s, v)
        planner.phases = list(plan.phases)
    start = j
    while j < plan.n_legs and (j == start or spent < budget):
        v0, v1 = speeds[j], speeds[j + 1]
        free = plan.lengths[j] - v0 * shapes[j].t_out_m - v1 * shapes[j + 1].t_in_m
        planner.straight(max(free, 0.0), v1, plan.caps[j], limits)
        units.extend([()] * (len(planner.phases) - len(units)))
        if j + 1 < plan.n_legs:
            # The cut turn is symmetric about the corner's bisector: it passes the waypoint at its midpoint.
            times.append(planner.t_s + 0.5 * shapes[j + 1].duration_s)
            planner.turn(shapes[j + 1].dtheta_rad, limits)
            if len(planner.phases) > len(units):
                units.append(shapes[j + 1].checkpoints)
        spent += UNIT_COST["plan"]
        j += 1
    head = (planner.t_s, planner.theta_rad, planner.v_mps)
    plan = plan._replace(phases=tuple(planner.phases), units=tuple(units), head=head, index=j)
    if j < plan.n_legs:
        return plan._replace(pass_times_s=tuple(times)), spent
    if not planner.phases:  # pragma: no cover - a leg always has a ramp up and down
        raise TrajectoryError("empty trajectory")
    times.append(planner.t_s)
    return plan._replace(pass_times_s=tuple(times), stage="build", index=0, origins=(plan.pts[0],)), spent


def _stage_build(plan: WaypointPlan, budget: float) -> tuple[WaypointPlan, float]:
    """Each phase's start position and a turn's checkpoints, once (what sampling needs)."""
    origins, checkpoints, k, spent = list(plan.origins), list(plan.checkpoints), plan.index, 0.0
    x, y = origins[-1]
    start = k
    while k < len(plan.phases) and (k == start or spent < budget):
        phase, unit = plan.phases[k], plan.units[k]
        (dx, dy), points = _turn_geometry(phase, unit) if unit else phase_geometry(phase)
        x, y = x + dx, y + dy
        origins.append((x, y))
        checkpoints.append(points)
        spent += UNIT_COST["build_turn"] if points else UNIT_COST["build"]
        k += 1
    plan = plan._replace(origins=tuple(origins), checkpoints=tuple(checkpoints), index=k)
    if k < len(plan.phases):
        return plan, spent
    req = plan.request
    trajectory = Trajectory(
        req.dt_s, plan.phases, plan.origins, plan.checkpoints, plan.pts, req.corner_tolerance_m, plan.pass_times_s
    )
    return plan._replace(trajectory=trajectory), spent


_STAGES: dict[str, Callable[[WaypointPlan, float], tuple[WaypointPlan, float]]] = {
    "points": _stage_points,
    "args": _stage_args,
    "legs": _stage_legs,
    "shapes": _stage_shapes,
    "speeds": _stage_speeds,
    "floor": _stage_floor,
    "sweep": _stage_sweep,
    "plan": _stage_plan,
    "build": _stage_build,
}
