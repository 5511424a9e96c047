"""A wmr firmware and plant as two ``vsbot`` processes on a test's private zenoh bus: start, wait, finish."""

from __future__ import annotations

import queue
import subprocess
import sys
import threading
import time
from pathlib import Path

from plant_sim.wmr.physics import WmrBody, wheel_rates_radps
from plant_sim.wmr.plant import MotorDriver
from protocol.bus import open_bus
from protocol.codec import Codec

MOVING_COMMANDS = 200  # commands with torque before "moving": 0.2 s of the trajectory, the robot under way


def start(role: str, endpoint: str, channel: str, out: Path, ticks: int, *extra: str) -> subprocess.Popen:
    """``vsbot firmware`` or ``vsbot plant`` of the paper scenario for ``ticks`` ticks (firmware without
    MAVLink: no ports to share with parallel runs)."""
    args = [sys.executable, "-m", "vsbot", role, "--vehicle", "wmr", "--scenario", "paper"]
    args += ["--bus", f"zenoh:{endpoint}", "--channel", channel, "--ticks", str(ticks), "--out", str(out), *extra]
    if role == "firmware":
        args.append("--no-mavlink")
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def first_line(process: subprocess.Popen, timeout_s: float = 60.0) -> str:
    """The process's first line of output (its banner: it prints it once its bus is open), read by a thread
    so a silent process cannot hang the test."""
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: lines.put(process.stdout.readline()), daemon=True).start()
    try:
        return lines.get(timeout=timeout_s)
    except queue.Empty:
        raise AssertionError(f"no banner from {process.args[3]} within {timeout_s} s") from None


def wait_banners(processes: tuple[subprocess.Popen, ...]) -> None:
    """Both buses open: the processes' banners (start-up takes seconds on a loaded machine)."""
    for process in processes:
        assert first_line(process), process.stderr.read() if process.stderr else ""


def _watch(processes, endpoint: str, channel: str, timeout_s: float, done, what: str):
    """Receive on a bus of its own (the pair runs as without it) until ``done(message)`` gives a result; both
    processes must keep running meanwhile."""
    deadline = time.monotonic() + timeout_s
    with open_bus(f"zenoh:{endpoint}", channel=channel) as bus:
        while True:
            assert time.monotonic() < deadline, f"{what} within {timeout_s} s"
            for process in processes:
                assert process.poll() is None, f"{process.args[3]} ended before {what}: " + (
                    process.stderr.read() if process.stderr else ""
                )
            message = bus.recv(0.1)
            result = None if message is None else done(message)
            if result is not None:
                return result


def wait_moving(processes: tuple[subprocess.Popen, ...], endpoint: str, channel: str, timeout_s: float = 60.0) -> None:
    """Until the firmware has commanded torque for ``MOVING_COMMANDS`` ticks, as seen on the bus itself: a
    fixed wait after the banners killed the firmware before its first torque on a loaded machine (the plant
    and the firmware still meeting, or the firmware still learning the gyro's bias at rest)."""
    codec = Codec()
    command_id = codec.frame("WMR_DRIVE_CMD").frame_id
    moving = 0

    def done(message):
        nonlocal moving
        if message.arbitration_id == command_id:
            values = codec.decode(command_id, message.data).values
            moving += values["TorqueLeft_Nm"] != 0.0 or values["TorqueRight_Nm"] != 0.0
        return True if moving >= MOVING_COMMANDS else None

    _watch(processes, endpoint, channel, timeout_s, done, f"{MOVING_COMMANDS} commands with torque")


def wait_tick(processes: tuple[subprocess.Popen, ...], endpoint: str, channel: str, tick: int) -> int:
    """Until a PLANT_TICK of ``tick`` or later is on the bus (returned): the run is that far, whenever this
    observer's bus got routed (in real time on a loaded machine that can take seconds)."""
    codec = Codec()
    tick_id = codec.frame("PLANT_TICK").frame_id

    def done(message):
        if message.arbitration_id != tick_id:
            return None
        seen = int(codec.decode(tick_id, message.data).values["Tick"])
        return seen if seen >= tick else None

    return _watch(processes, endpoint, channel, 120.0, done, f"PLANT_TICK {tick}")


def finish(process: subprocess.Popen, timeout: float = 120.0) -> None:
    """Wait for ``process`` to end (killed after ``timeout``)."""
    try:
        process.communicate(timeout=timeout)
    finally:
        kill(process)


def kill(*processes: subprocess.Popen) -> None:
    for process in processes:
        if process.poll() is None:
            process.kill()
            process.wait()


def brake_torques(v_mps: float, w_radps: float) -> tuple[float, float]:
    """What the default driver's brake applies at that speed (plant_sim.wmr.plant.MotorDriver)."""
    driver, rates = MotorDriver(), wheel_rates_radps(v_mps, w_radps, WmrBody())
    limit = driver.torque_limit_nm
    return tuple(max(-limit, min(limit, -driver.brake_nm_per_radps * rate)) for rate in rates)
