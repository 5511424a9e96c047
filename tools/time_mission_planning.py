"""How much a mission start costs the wmr's control loop: planning time per tick and extra memory.

Usage: ``.venv/bin/python tools/time_mission_planning.py [--json] [CASE ...]`` (default: every case).

Each case runs in a child process of its own (a fresh peak RSS) through the supervisor, as the firmware
does: boot at the origin, arm, store the mission, MISSION_START at tick 1000 (``start_ms``: that request),
then ``reference_for_tick`` every tick (``first_tick_ms``: the tick right after the request, in the same
control period; ``worst_tick_ms``: the slowest of the first 3000 ticks; ``planning_ticks``: ticks the
reference rests before it moves; ``worst_planning_tick_ms`` the slowest of those and the first moving one).
Times are the thread's CPU time (``time.thread_time``: a tick the OS preempted does not count), with the
cyclic garbage collector off as in the firmware's loop (``protocol.gc_pauses.no_gc_pauses``).
``rss_extra_mb``: peak RSS after the run minus before the request. ``sample_us_p50``: the median cost of one
``Trajectory.sample`` on the control grid of the paper trajectory.

Cases: ``wp100m``, ``wp1km``, ``wp10km`` (one NAV_WAYPOINT that far east, LOCAL_NED), ``zigzag500`` (500
waypoints, 2 m legs turning 60 degrees left and right), ``zigzag500tight`` (0.7 m legs, 30 degrees: the
corner speeds need about 1,600 fits, the slowest plan of this kind). NAV_MAX_DIST is raised to 20 km here so
that the 10 km case is flown rather than refused. It runs against whatever ``firmware`` is first on
``sys.path``, so the same script measures an older tree (``PYTHONPATH=old-tree``).
"""

from __future__ import annotations

import dataclasses
import gc
import json
import math
import resource
import statistics
import subprocess
import sys
import time

CASES = ("wp100m", "wp1km", "wp10km", "zigzag500", "zigzag500tight")
START_TICK = 1000
WATCH_TICKS = 3000


def _items(case: str) -> list:
    from firmware.common.core.mission import MissionItem

    def wp(seq: int, east_m: float, north_m: float) -> MissionItem:
        return MissionItem(seq, 1, 16, param2=math.nan, x=round(north_m * 1e4), y=round(east_m * 1e4))

    if case.startswith("wp"):
        distance = {"wp100m": 100.0, "wp1km": 1000.0, "wp10km": 10000.0}[case]
        return [wp(0, distance, 0.0)]
    leg_m, turn_deg = (2.0, 60.0) if case == "zigzag500" else (0.7, 30.0)
    points, heading, x, y = [], 0.0, 0.0, 0.0
    for i in range(500):
        x, y = x + leg_m * math.cos(heading), y + leg_m * math.sin(heading)
        points.append((x, y))
        heading += math.radians(turn_deg if i % 2 else -turn_deg)
    return [wp(i, east, north) for i, (east, north) in enumerate(points)]


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_case(case: str) -> dict:
    from firmware.common.core.tracking_error import Posture
    from firmware.wmr.core import supervisor as sv

    nav = sv.NavSettings()
    if any(f.name == "max_dist_m" for f in dataclasses.fields(nav)):
        nav = dataclasses.replace(nav, max_dist_m=20_000.0)
    origin = Posture(0.0, 0.0, 0.0)
    items = _items(case)

    def ctx(tick: int) -> sv.TickContext:
        return sv.TickContext(tick, origin, 0.0, 0.0, True, True, 0.001)

    sup = sv.initial_supervisor(origin, scenario=False)
    sup, _ = sv.replace_mission(sup, items)
    sup, _ = sv.request_arm(sup, ctx(START_TICK - 1), nav, force=True)
    gc.collect()  # as protocol.gc_pauses.no_gc_pauses runs the firmware's loop
    gc.freeze()
    gc.disable()
    rss_before = _rss_mb()
    started = time.thread_time()
    sup, reason, _ = sv.request_mission_start(sup, 0, ctx(START_TICK - 1), nav)
    start_ms = (time.thread_time() - started) * 1e3
    if reason is not None:
        return {"case": case, "refused": reason}
    ticks_ms, planning_ticks, pose = [], None, origin
    for tick in range(START_TICK, START_TICK + WATCH_TICKS):
        began = time.thread_time()
        sup, reference, _ = sv.reference_for_tick(sup, tick, pose)
        ticks_ms.append((time.thread_time() - began) * 1e3)
        if planning_ticks is None and reference.v_mps > 0.0:
            planning_ticks = tick - START_TICK
        pose = reference.posture
    planning = ticks_ms[: (planning_ticks or 0) + 1]
    return {
        "case": case,
        "start_ms": start_ms,
        "first_tick_ms": ticks_ms[0],
        "start_plus_first_tick_ms": start_ms + ticks_ms[0],
        "worst_planning_tick_ms": max(planning),
        "worst_tick_ms": max(ticks_ms),
        "median_tick_ms": statistics.median(ticks_ms),
        "planning_ticks": planning_ticks,
        "rss_extra_mb": _rss_mb() - rss_before,
    }


def sample_cost_us(repeat: int = 5) -> float:
    from firmware.common.core.trajectory import paper_trajectory

    traj = paper_trajectory(dt_s=0.001)
    times = [k * 0.001 for k in range(round(traj.duration_s / 0.001))]
    runs = []
    for _ in range(repeat):
        began = time.perf_counter()
        for t in times:
            traj.sample(t)
        runs.append((time.perf_counter() - began) / len(times) * 1e6)
    return statistics.median(runs)


def main(argv: list[str]) -> int:
    if argv[:1] == ["--child"]:
        result = run_case(argv[1]) if argv[1] != "sample" else {"sample_us_p50": sample_cost_us()}
        sys.stdout.write(json.dumps(result) + "\n")
        return 0
    as_json = "--json" in argv
    cases = [a for a in argv if a != "--json"] or list(CASES)
    results = {}
    for case in [*cases, "sample"]:
        child = subprocess.run(
            [sys.executable, __file__, "--child", case], capture_output=True, text=True, check=False, timeout=3600
        )
        if child.returncode != 0:
            results[case] = {"case": case, "failed": child.stderr.strip().splitlines()[-1:]}
        else:
            results[case] = json.loads(child.stdout)
    if as_json:
        sys.stdout.write(json.dumps(results, indent=1) + "\n")
    else:
        for case, result in results.items():
            sys.stdout.write(f"{case} {result}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
