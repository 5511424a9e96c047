"""Failsafes of the wmr, by killing the other process mid-run (DESIGN.md: real processes, real sockets).

- Firmware killed: the plant stops waiting for commands after its lockstep timeout, and its motor
  driver's watchdog zeroes the torque ``watchdog_s`` (20 ms of plant time) after the last command.
- Plant killed: the firmware sees no valid frame for ``sensor_timeout_s`` of wall time (0.5 s in lockstep), enters
  FAILSAFE and commands zero torque with the driver disabled.
"""

from __future__ import annotations

import json
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from plant_sim.wmr_physics import WmrBody, wheel_rates_radps
from plant_sim.wmr_plant import MotorDriver
from protocol.bus import open_bus
from protocol.codec import Codec
from vsbot import wmr_records

RUN_TICKS = 60000  # long enough that the kill always lands mid-run; without a firmware the plant races on
MOVING_COMMANDS = 200  # commands with torque before the kill: 0.2 s of the trajectory, the robot under way


def _start(role: str, endpoint: str, channel: str, out: Path, *extra: str) -> subprocess.Popen:
    args = [sys.executable, "-m", "vsbot", role, "--vehicle", "wmr", "--scenario", "paper"]
    args += ["--bus", f"zenoh:{endpoint}", "--channel", channel, "--ticks", str(RUN_TICKS), "--out", str(out), *extra]
    if role == "firmware":
        args.append("--no-mavlink")  # no ports to share with parallel runs
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _first_line(process: subprocess.Popen, timeout_s: float = 60.0) -> str:
    """The process's first line of output (its banner: it prints it once its bus is open), read by a thread
    so a silent process cannot hang the test."""
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: lines.put(process.stdout.readline()), daemon=True).start()
    try:
        return lines.get(timeout=timeout_s)
    except queue.Empty:
        raise AssertionError(f"no banner from {process.args[3]} within {timeout_s} s") from None


def _wait_banners(processes: tuple[subprocess.Popen, ...]) -> None:
    """Both buses open: the processes' banners (start-up takes seconds on a loaded machine)."""
    for process in processes:
        assert _first_line(process), process.stderr.read() if process.stderr else ""


def _wait_moving(processes: tuple[subprocess.Popen, ...], endpoint: str, channel: str, timeout_s: float = 60.0) -> None:
    """Until the firmware has commanded torque for ``MOVING_COMMANDS`` ticks, as seen on the bus itself: a
    fixed wait after the banners killed the firmware before its first torque on a loaded machine (the plant
    and the firmware still meeting, or the firmware still learning the gyro's bias at rest)."""
    codec = Codec()
    command_id = codec.frame("WMR_DRIVE_CMD").frame_id
    moving = 0
    deadline = time.monotonic() + timeout_s
    with open_bus(f"zenoh:{endpoint}", channel=channel) as bus:  # only receives: the pair runs as without it
        while moving < MOVING_COMMANDS:
            assert time.monotonic() < deadline, f"{moving} commands with torque within {timeout_s} s"
            for process in processes:
                assert process.poll() is None, process.stderr.read() if process.stderr else ""
            message = bus.recv(0.1)
            if message is not None and message.arbitration_id == command_id:
                values = codec.decode(message.arbitration_id, message.data).values
                moving += values["TorqueLeft_Nm"] != 0.0 or values["TorqueRight_Nm"] != 0.0


def _brake_torques(v_mps: float, w_radps: float) -> tuple[float, float]:
    """What the default driver's brake applies at that speed (plant_sim.wmr_plant.MotorDriver)."""
    driver, rates = MotorDriver(), wheel_rates_radps(v_mps, w_radps, WmrBody())
    limit = driver.torque_limit_nm
    return tuple(max(-limit, min(limit, -driver.brake_nm_per_radps * rate)) for rate in rates)


def _finish(process: subprocess.Popen, timeout: float = 120.0) -> None:
    try:
        process.communicate(timeout=timeout)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


def test_killing_the_firmware_trips_the_plants_watchdog(tmp_path, endpoint, channel) -> None:
    firmware = _start("firmware", endpoint, channel, tmp_path / "fw")
    plant = _start("plant", endpoint, channel, tmp_path / "plant", "--lockstep")
    try:
        _wait_banners((firmware, plant))
        _wait_moving((firmware, plant), endpoint, channel)
        firmware.send_signal(signal.SIGKILL)
        _finish(plant)
    finally:
        for process in (firmware, plant):
            if process.poll() is None:
                process.kill()
                process.wait()
    assert plant.returncode == 0
    stats = json.loads((tmp_path / "plant" / "plant.json").read_text())
    assert stats["ticks"] == RUN_TICKS, "the plant runs on without its firmware"
    # One lockstep timeout when the firmware died (a loaded machine may add one at the start), then the
    # plant stops waiting.
    assert 1 <= stats["command_timeouts"] <= 2
    trip = stats["watchdog_trip_tick"]
    assert trip is not None
    truth = wmr_records.load(tmp_path / "plant" / "truth.npz")
    tau = truth[:, wmr_records.TRUTH_COLUMNS.index("tau_r_nm")], truth[:, wmr_records.TRUTH_COLUMNS.index("tau_l_nm")]
    assert np.any(tau[0] != 0) or np.any(tau[1] != 0), "the firmware was killed before it commanded any torque"
    # The driver applied the last command until its 20 ms watchdog ran out, then only braked (issue 17: the
    # robot no longer coasts on): every torque after the trip is the shorted motor's, and the robot stops.
    column = wmr_records.TRUTH_COLUMNS.index
    brake = [_brake_torques(v, w) for v, w in zip(truth[:, column("v_mps")], truth[:, column("w_radps")], strict=True)]
    braking = np.array([(tau[0][k], tau[1][k]) == brake[k] for k in range(len(brake))])
    assert braking[trip:].all()
    last_command_tick = int(np.nonzero(~braking)[0][-1])
    assert trip - last_command_tick <= 21
    assert abs(truth[-1, column("v_mps")]) < 0.01


def test_killing_the_plant_puts_the_firmware_in_failsafe(tmp_path, endpoint, channel) -> None:
    firmware = _start("firmware", endpoint, channel, tmp_path / "fw")
    plant = _start("plant", endpoint, channel, tmp_path / "plant", "--lockstep")
    try:
        _wait_banners((firmware, plant))
        _wait_moving((firmware, plant), endpoint, channel)
        plant.send_signal(signal.SIGKILL)
        _finish(firmware, timeout=30.0)
    finally:
        for process in (firmware, plant):
            if process.poll() is None:
                process.kill()
                process.wait()
    assert firmware.returncode == 0
    stats = json.loads((tmp_path / "fw" / "firmware.json").read_text())
    assert stats["failsafe"] is True
    assert stats["stopped_by"] == "sensor frames lost"
    # Reaction from the last valid frame to the zero command: the 0.1 s timeout plus at most one poll.
    assert stats["failsafe_reaction_s"] >= 0.1
    assert "sensor frames lost: FAILSAFE" in stats["events"]
