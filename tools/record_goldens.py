"""Record the golden runs in ``tests/logs/`` that the suite replays (tests/integration/test_replay_goldens.py).

Usage: ``.venv/bin/python tools/record_goldens.py [--check] [NAME ...]``. Without ``--check`` it (re)writes
the run folders; with ``--check`` it writes nothing and exits 1 if a checked-in golden differs from what it
records now (so a changed firmware or plant shows up as a stale golden, not as a silent re-recording).

Each golden is a short run folder (vsbot/run_folder.py: run.json, firmware_config.json, inputs.json,
can.blf; params.json for the wmr's MAVLink one) recorded in one process, plant and firmware in lockstep over
the loop's in-process bus (vsbot/lockstep.py; python-can's virtual bus gives the same bytes), so the
CAN log is the same bytes run after run (simulated timestamps, seeded noise). ``started_utc`` in run.json
is the one field that is not reproduced; --check ignores it and a re-recording keeps the old one when
nothing else changed.

``stepper_traverse_abort`` is the stepper's (firmware/stepper/node.py behind its MAVLink vehicle, the MuJoCo
plant): armed, a traverse commanded, the operator's abort (DO_SET_MODE Safe) on the approach, the reset
(Hold in Safe) once at rest, and a second traverse - every kind of input the stepper's shell records but a
sensor loss; 3 s, so it stops before the swing-up (~3.7 s). ``stepper_traverse_on_top`` is the same vehicle
and plant armed and given one traverse (default face, height detected), run until all four wheels are on top
and held plus 0.3 s (13.7 s, ~550 KiB): the approach, swing-up, landing, hand-over, the rear's climb and the
height detection. Both are recorded by one function (``_record_stepper``) with their own ground station.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))

from firmware.common.core.mission import MissionItem  # noqa: E402
from firmware.stepper.node import StepperFirmwareNode  # noqa: E402
from firmware.stepper.vehicle import StepperVehicle  # noqa: E402
from firmware.wmr.node import WmrFirmwareNode  # noqa: E402
from firmware.wmr.vehicle import WmrVehicle, params_from_config  # noqa: E402
from protocol import params  # noqa: E402
from protocol.modes import HOLD, STEPPER_SAFE  # noqa: E402
from protocol.stepper_commands import HEIGHT_DETECT, MAV_CMD_STEP_TRAVERSE  # noqa: E402
from vsbot import run_folder, wmr_cases, wmr_run  # noqa: E402
from vsbot.lockstep import run_lockstep  # noqa: E402

LOGS_DIR = REPO_ROOT / "tests" / "logs"
SCENARIO_TICKS = 2500  # 2.5 s: the 0.5 s standstill, then 2 s of the paper trajectory
MISSION_TICKS = 3000
MISSION_AT_TICK = 600  # after the standstill that learns the gyro bias (pre-arm check)
# MISSION_ITEM_INT x = north [m] * 1e4, y = east [m] * 1e4 from home
FRAME_LOCAL_OFFSET_NED = mavlink.MAV_FRAME_LOCAL_OFFSET_NED
NAV_WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT

KANAYAMA = dataclasses.replace(
    wmr_cases.case("no_disturbance"),
    name="kanayama_no_disturbance",
    description="Kanayama baseline with computed torque, no disturbance",
    controller="kanayama",
)
SCENARIO_GOLDENS = {
    "vsc_no_disturbance": wmr_cases.case("no_disturbance"),
    "vsc_disturbance": wmr_cases.case("disturbance_small"),
    "kanayama_payload": wmr_cases.case("payload_kanayama"),
    "kanayama_no_disturbance": KANAYAMA,
}
MISSION_GOLDEN = "vehicle_mission"
STEPPER_GOLDEN = "stepper_traverse_abort"
STEPPER_TICKS = 3000
STEPPER_ARM_TICK = 500  # the traverse is commanded from here on, refused until the gyro bias is learnt
STEPPER_ABORT_TICK = 1500  # on the approach, driving towards the step on four wheels
STEPPER_SECOND_TRAVERSE_AFTER = 200  # ticks after the reset
STEPPER_ON_TOP_GOLDEN = "stepper_traverse_on_top"
STEPPER_ON_TOP_MAX_TICKS = 15_000  # a limit only: the run ends STEPPER_ON_TOP_HOLD_TICKS after on top
STEPPER_ON_TOP_HOLD_TICKS = 300  # on top and held: the robot coming to rest


def record_scenario(run_dir: Path, case: wmr_cases.WmrCase) -> None:
    """The paper scenario through the plain scenario node (no vehicle), as ``vsbot paper`` runs it."""
    run = wmr_run.run_inprocess(case, "paper", ticks=SCENARIO_TICKS)
    run_folder.write_firmware_records(run_dir, case, "paper", [], run.log, mavlink=False, params=None)
    _manifest(run_dir, case, "paper", SCENARIO_TICKS, diverged=bool(run.metrics["diverged"]))


def record_mission(run_dir: Path) -> None:
    """The MAVLink vehicle without a scenario (as ``vsbot firmware`` builds it, minus the link): a ground
    station's requests made between lockstep ticks and recorded by the vehicle with their tick - parameters
    before the first tick, then a one-waypoint mission uploaded, the robot armed and the mission started."""
    case = wmr_cases.case("no_disturbance")
    config = wmr_cases.firmware_config(case)
    timing = wmr_cases.firmware_timing()
    vehicle = WmrVehicle(config, timing.period_s, scenario=None)
    node = WmrFirmwareNode(config, None, timing, vehicle=vehicle)
    vehicle.node = node
    values = params.defaults("wmr") | {n: params.float32(v) for n, v in params_from_config(config).items()}
    vehicle.params_changed(values)  # what firmware/wmr/mavlink_firmware.build does with the parameter store's values
    waypoint = MissionItem(0, FRAME_LOCAL_OFFSET_NED, NAV_WAYPOINT, param2=0.05, x=500, y=2500)  # 0.05 N, 0.25 E

    def ground_station(tick: int) -> None:
        if tick == MISSION_AT_TICK:
            vehicle.mission_replaced([waypoint])
            if (reason := vehicle.arm(False)) is not None:
                raise RuntimeError(f"golden {MISSION_GOLDEN}: arm refused: {reason}")
            if (reason := vehicle.mission_start(0, None)) is not None:
                raise RuntimeError(f"golden {MISSION_GOLDEN}: mission start refused: {reason}")
        elif tick == MISSION_AT_TICK + 1000:
            vehicle.params_changed(values | {"VSC_K1": params.float32(2.0)})

    result = run_lockstep(wmr_run.make_plant(case), node, MISSION_TICKS, between_ticks=ground_station)
    status = vehicle.status()
    if status.x_m < 0.1:
        raise RuntimeError(f"golden {MISSION_GOLDEN}: the robot did not drive the mission (x = {status.x_m:.3f} m)")
    run_folder.write_firmware_records(
        run_dir, case, None, node.inputs, result.log, mavlink=True, params=values | {"VSC_K1": params.float32(2.0)}
    )
    _manifest(run_dir, case, "mavlink", MISSION_TICKS, diverged=False)


def _arm_then_traverse(
    golden: str, tick: int, vehicle: StepperVehicle, traverse: Callable[[], bool], done: dict[str, int]
) -> None:
    """Both stepper goldens' start: armed at STEPPER_ARM_TICK, the traverse asked for from then on until
    taken (it is refused until the gyro bias is learnt); ``done["traverse"]`` is the tick it was."""
    if tick == STEPPER_ARM_TICK and (reason := vehicle.arm(False)) is not None:
        raise RuntimeError(f"golden {golden}: arm refused: {reason}")
    if tick >= STEPPER_ARM_TICK and "traverse" not in done and traverse():
        done["traverse"] = tick


def record_stepper_abort(run_dir: Path) -> None:
    """Armed, a traverse, the operator's abort on the approach, the reset once at rest, a second traverse."""

    def ground_station(node: StepperFirmwareNode, vehicle: StepperVehicle, traverse: Callable[[], bool]):
        done: dict[str, int] = {}

        def between(tick: int) -> None:
            _arm_then_traverse(STEPPER_GOLDEN, tick, vehicle, traverse, done)
            if tick == STEPPER_ABORT_TICK:
                vehicle.set_mode(STEPPER_SAFE)
            # Hold in Safe is refused until four wheels are down and at rest
            if tick > STEPPER_ABORT_TICK and node.state.safe and "reset" not in done and vehicle.set_mode(HOLD) is None:
                done["reset"] = tick
            second = done.get("reset", STEPPER_TICKS) + STEPPER_SECOND_TRAVERSE_AFTER
            if tick >= second and "second" not in done and not node.state.safe and traverse():
                done["second"] = tick

        return between, None

    _record_stepper(
        run_dir, STEPPER_GOLDEN, "traverse-abort-reset", STEPPER_TICKS, ground_station,
        ["arm", "traverse", "abort", "reset", "traverse"],
    )  # fmt: skip


def record_stepper_on_top(run_dir: Path) -> None:
    """Armed, one traverse (height detected), run until all four wheels are on top and held, plus a little:
    the approach, swing-up, landing, hand-over and the rear's climb that the abort golden stops short of."""

    def ground_station(node: StepperFirmwareNode, vehicle: StepperVehicle, traverse: Callable[[], bool]):
        done: dict[str, int] = {}

        def between(tick: int) -> None:
            _arm_then_traverse(STEPPER_ON_TOP_GOLDEN, tick, vehicle, traverse, done)
            state = node.state.traverse
            if "on_top" not in done and state is not None and state.on_top_held:
                done["on_top"] = tick
            if node.state.safe:
                raise RuntimeError(f"golden {STEPPER_ON_TOP_GOLDEN}: SAFE at tick {tick}: {node.state.safe_reason}")

        def until() -> bool:  # checked after between(tick), so last_tick is that tick
            return "on_top" in done and node.last_tick >= done["on_top"] + STEPPER_ON_TOP_HOLD_TICKS

        return between, until

    _record_stepper(
        run_dir, STEPPER_ON_TOP_GOLDEN, "traverse-on-top", STEPPER_ON_TOP_MAX_TICKS, ground_station,
        ["arm", "traverse"], must_end_early=True,
    )  # fmt: skip


StepperGroundStation = Callable[
    [StepperFirmwareNode, StepperVehicle, Callable[[], bool]],
    tuple[Callable[[int], None], Callable[[], bool] | None],
]


def _record_stepper(
    run_dir: Path,
    name: str,
    scenario: str,
    ticks: int,
    ground_station: StepperGroundStation,
    expected_requests: list[str],
    *,
    must_end_early: bool = False,
) -> None:
    """The stepper behind its MAVLink vehicle (as ``firmware/stepper/mavlink_firmware.build`` composes it, minus the
    link) on its default plant (step 0.12 m at 1 m, seed 0): a ground station's requests between lockstep
    ticks, recorded by the node with the tick after which they applied. ``ground_station(node, vehicle,
    traverse)`` gives the between-ticks driver and an optional ``until`` that ends the run before ``ticks``
    (``must_end_early``: it has to); ``traverse()`` commands the default traverse (face from the plant's
    default, height detected) and says whether it was taken."""
    from plant_sim.stepper.plant import StepperPlant, StepperPlantConfig
    from vsbot.stepper_launch import default_traverse as _default_traverse

    node = StepperFirmwareNode()
    vehicle = StepperVehicle(node)  # boots disarmed
    # what vsbot replay starts the node with (a parameter set would change the timing later, as its own input)
    armed_at_start, timing_at_start = node.armed, node.timing
    face_m = float(_default_traverse())

    def traverse() -> bool:  # refused (and not recorded) until the gyro bias is learnt
        return vehicle.command(MAV_CMD_STEP_TRAVERSE, (face_m, HEIGHT_DETECT)) is None

    between, until = ground_station(node, vehicle, traverse)
    plant = StepperPlant(StepperPlantConfig(seed=0))
    result = run_lockstep(plant, node, ticks, between_ticks=between, until=until)
    if must_end_early and result.ticks >= ticks:
        raise RuntimeError(f"golden {name}: the run did not reach its end within {ticks} ticks")
    requests = [request for _, request, _ in node.inputs]
    if requests != expected_requests:
        raise RuntimeError(f"golden {name}: the ground station's requests were not all taken: {requests}")
    run_folder.write_stepper_firmware_records(
        run_dir, node.inputs, mavlink=True, armed=armed_at_start, timing=timing_at_start, log=result.log
    )
    run_folder.write_manifest(
        run_dir, vehicle="stepper", scenario=scenario, case="seed0", duration_s=None,
        sim_s=result.ticks * timing_at_start.period_s, result="ok", can_log=run_folder.CAN_LOG_FORMATS["blf"],
        argv=["tools/record_goldens.py"], recorded="in-process lockstep (deterministic; timestamps = tick x 1 ms)",
    )  # fmt: skip


def _manifest(run_dir: Path, case: wmr_cases.WmrCase, scenario: str, ticks: int, *, diverged: bool) -> None:
    run_folder.write_manifest(
        run_dir, vehicle="wmr", scenario=scenario, case=case.name, duration_s=None, sim_s=ticks * wmr_cases.PERIOD_S,
        result="diverged" if diverged else "ok", can_log=run_folder.CAN_LOG_FORMATS["blf"],
        argv=["tools/record_goldens.py"], recorded="in-process lockstep (deterministic; timestamps = tick x 1 ms)",
    )  # fmt: skip


GOLDENS: dict[str, Callable[[Path], None]] = {
    **{name: (lambda d, c=case: record_scenario(d, c)) for name, case in SCENARIO_GOLDENS.items()},
    MISSION_GOLDEN: record_mission,
    STEPPER_GOLDEN: record_stepper_abort,
    STEPPER_ON_TOP_GOLDEN: record_stepper_on_top,
}


def _comparable(run_dir: Path) -> dict[str, bytes]:
    """The folder's files, run.json without the wall-clock start."""
    files = {}
    for path in sorted(run_dir.iterdir()):
        data = path.read_bytes()
        if path.name == run_folder.MANIFEST:
            manifest = json.loads(data)
            manifest.pop("started_utc", None)
            data = json.dumps(manifest, sort_keys=True).encode()
        files[path.name] = data
    return files


def main(argv: list[str]) -> int:
    check = "--check" in argv
    names = [a for a in argv if not a.startswith("--")] or list(GOLDENS)
    unknown = [n for n in names if n not in GOLDENS]
    if unknown:
        sys.stderr.write(f"unknown golden(s) {', '.join(unknown)}: choose from {', '.join(GOLDENS)}\n")
        return 2
    stale = []
    with tempfile.TemporaryDirectory(prefix="vsbot-goldens-") as tmp:
        for name in names:
            fresh = Path(tmp) / name
            fresh.mkdir()
            GOLDENS[name](fresh)
            target = LOGS_DIR / name
            same = target.is_dir() and _comparable(target) == _comparable(fresh)
            if check:
                if not same:
                    stale.append(name)
                continue
            if same:
                sys.stderr.write(f"{name}: unchanged\n")
                continue
            shutil.rmtree(target, ignore_errors=True)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copytree(fresh, target)
            size = sum(p.stat().st_size for p in target.iterdir())
            sys.stderr.write(f"{name}: recorded ({size / 1024:.0f} KiB)\n")
    if stale:
        sys.stderr.write(
            f"stale goldens in tests/logs: {', '.join(stale)}: the firmware or plant changed; if on purpose, "
            "re-record with .venv/bin/python tools/record_goldens.py\n"
        )
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
