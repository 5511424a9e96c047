"""Write the example missions in ``missions/`` (.plan and .waypoints) from local ENU waypoints.

Usage: ``.venv/bin/python tools/make_example_missions.py [--check]``. ``--check`` writes nothing and exits 1
if a checked-in file differs from what this script generates (tests run it).

The waypoints are in the world frame ENU of ``protocol.geo`` (x east, y north, metres from the origin) and
are converted to WGS84 on the tangent plane of the vehicle's default origin *as the vehicle holds it*: the
parameters ORIG_LAT/ORIG_LON are REAL32, so the origin in force is their float32 value (protocol/params.py).
The robot starts at the origin heading east (+x); home is the origin. Every mission first sets the cruise
speed to the paper's 0.4 m/s (DO_CHANGE_SPEED) and then drives NAV_WAYPOINTs in frame 3 (GLOBAL_RELATIVE_ALT,
altitude 0, as QGroundControl plans them) with a 0.2 m acceptance radius and no yaw (NaN).

The shapes are followable by a differential robot that cuts corners: no leg shorter than 0.5 m and no
turn of 180 degrees (checked here).
"""

from __future__ import annotations

import itertools
import math
import sys
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))

from groundstation.mission_files import Home, Mission, MissionItem, checked_item, mission_text  # noqa: E402
from protocol import params  # noqa: E402
from protocol.geo import Origin  # noqa: E402
from protocol.stepper_commands import HEIGHT_DETECT, MAV_CMD_STEP_TRAVERSE  # noqa: E402

MISSIONS_DIR = REPO_ROOT / "missions"
CRUISE_MPS = 0.4  # paper 1's nominal speed
ACCEPTANCE_RADIUS_M = 0.2
MIN_LEG_M = 0.5
MAX_TURN_DEG = 135.0  # well short of a reversal

MAV_CMD_NAV_WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT
MAV_CMD_DO_CHANGE_SPEED = mavlink.MAV_CMD_DO_CHANGE_SPEED
MAV_FRAME_MISSION = mavlink.MAV_FRAME_MISSION
MAV_FRAME_GLOBAL_RELATIVE_ALT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
SPEED_TYPE_GROUND = mavlink.SPEED_TYPE_GROUNDSPEED


def default_origin() -> Origin:
    """The origin the vehicle uses with default parameters (float32 latitude/longitude, as on the wire)."""
    return Origin(
        params.float32(params.spec("ORIG_LAT").default),
        params.float32(params.spec("ORIG_LON").default),
        params.spec("ORIG_ALT").default,
    )


def paper_path() -> list[tuple[float, float]]:
    """Paper 1's Fig. 4 shape as corners: 1.5 m straight, left 90 deg, straight, right 90 deg, straight.

    firmware/common/core/trajectory.py paper_trajectory turns on arcs of about 0.8 m mean radius; a corner-cutting
    robot following these corners turns there too: the corners sit one turn radius past the straights
    (1.5 + 0.8 = 2.3 m), and the end is near the built-in trajectory's (5.03, 2.97) m.
    """
    return [(2.3, 0.0), (2.3, 3.0), (5.0, 3.0)]


def square(side_m: float = 2.0) -> list[tuple[float, float]]:
    """Counter-clockwise square from the origin, back to it: four 90 degree left turns."""
    return [(side_m, 0.0), (side_m, side_m), (0.0, side_m), (0.0, 0.0)]


def figure_eight(radius_m: float = 1.0, points_per_loop: int = 7) -> list[tuple[float, float]]:
    """Two circles touching at the origin (tangent +x there): left loop north, then right loop south.

    Each loop is a regular polygon of ``points_per_loop`` corners ending at the origin, so every turn is
    360/7 = 51 degrees and every leg 2 r sin(pi/7) = 0.87 m (r = 1 m); through the origin the path goes
    straight from one loop into the other.
    """
    points = []
    for k in range(1, points_per_loop + 1):  # north loop, counter-clockwise, centre (0, r)
        phi = 2.0 * math.pi * k / points_per_loop
        points.append((radius_m * math.sin(phi), radius_m - radius_m * math.cos(phi)))
    for k in range(1, points_per_loop + 1):  # south loop, clockwise, centre (0, -r)
        phi = 2.0 * math.pi * k / points_per_loop
        points.append((radius_m * math.sin(phi), -radius_m + radius_m * math.cos(phi)))
    points[points_per_loop - 1] = (0.0, 0.0)  # exactly the origin (sin(2 pi) is 2e-16)
    points[-1] = (0.0, 0.0)
    return points


SHAPES = {"paper": paper_path, "square": square, "figure_eight": figure_eight}


def check_followable(name: str, points: list[tuple[float, float]]) -> None:
    """Legs >= 0.5 m and turns < 135 degrees, starting from the origin heading east."""
    path = [(-1.0, 0.0), (0.0, 0.0), *points]  # the robot starts at the origin heading +x
    for a, b in itertools.pairwise(path[1:]):
        if math.dist(a, b) < MIN_LEG_M:
            raise SystemExit(f"{name}: leg {a} -> {b} is shorter than {MIN_LEG_M} m")
    for a, b, c in zip(path, path[1:], path[2:], strict=False):
        heading_in = math.atan2(b[1] - a[1], b[0] - a[0])
        heading_out = math.atan2(c[1] - b[1], c[0] - b[0])
        turn = math.degrees(abs(math.atan2(math.sin(heading_out - heading_in), math.cos(heading_out - heading_in))))
        if turn > MAX_TURN_DEG:
            raise SystemExit(f"{name}: turn of {turn:.0f} deg at {b}")


def mission_of(points: list[tuple[float, float]], origin: Origin) -> Mission:
    speed = checked_item(
        "speed", MAV_CMD_DO_CHANGE_SPEED, MAV_FRAME_MISSION, [SPEED_TYPE_GROUND, CRUISE_MPS, -1, 0, 0, 0, 0], True
    )
    items: list[MissionItem] = [speed]
    for i, (x_east_m, y_north_m) in enumerate(points):
        lat_deg, lon_deg = origin.to_global(x_east_m, y_north_m)
        params7 = [0, ACCEPTANCE_RADIUS_M, 0, None, lat_deg, lon_deg, 0]
        items.append(checked_item(f"waypoint {i}", MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_RELATIVE_ALT, params7, True))
    return Mission(tuple(items), Home.quantized(origin.lat_deg, origin.lon_deg, origin.alt_m))


# The stepper's: pass the default step (its face 0.75 m ahead of the front tyre at the start), the height
# left to the robot to detect.
STEPPER_STEP_FACE_AHEAD_M = 0.75


def stepper_step(origin: Origin) -> Mission:
    params7 = [STEPPER_STEP_FACE_AHEAD_M, HEIGHT_DETECT, 0, 0, 0, 0, 0]
    item = checked_item("step traverse", MAV_CMD_STEP_TRAVERSE, MAV_FRAME_MISSION, params7, True)
    return Mission((item,), Home.quantized(origin.lat_deg, origin.lon_deg, origin.alt_m))


def generated() -> dict[Path, str]:
    origin = default_origin()
    files = {}
    for name, shape in SHAPES.items():
        points = shape()
        check_followable(name, points)
        mission = mission_of(points, origin)
        for suffix in (".plan", ".waypoints"):
            path = MISSIONS_DIR / f"{name}{suffix}"
            files[path] = mission_text(mission, path)
    for suffix in (".plan", ".waypoints"):
        path = MISSIONS_DIR / f"stepper_step{suffix}"
        files[path] = mission_text(stepper_step(origin), path)
    return files


def main(argv: list[str]) -> int:
    files = generated()
    if "--check" in argv:
        stale = [p.name for p, text in files.items() if not p.exists() or p.read_text(encoding="utf-8") != text]
        if stale:
            sys.stderr.write(f"stale example missions: {', '.join(stale)}: run tools/make_example_missions.py\n")
            return 1
        return 0
    MISSIONS_DIR.mkdir(exist_ok=True)
    for path, text in files.items():
        path.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
