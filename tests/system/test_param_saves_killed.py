"""Parameter saves under kill -9: a real ``vsbot firmware`` killed with SIGKILL while a ground station floods it
with PARAM_SET leaves, once the next firmware has started on the same file, an intact parameter file and no
temporary files beside it (firmware/common/mavlink/param_store.py: atomic writes, stale temporaries removed at start).
"""

from __future__ import annotations

import json
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from firmware.common.mavlink.param_store import ParamStore
from protocol.params import float32
from tests.system.stack import free_port, stop_process

KILLS = 12  # at least; about 43 % of kills land mid-save (a temporary file left): more until one did
MAX_KILLS = 30
VALUES = (0.3, 0.4)  # NAV_V_MAX alternates between these: every PARAM_SET changes the value, so every one saves


def _start_firmware(folder: Path, params: Path, tcp_port: int) -> subprocess.Popen:
    command = [
        sys.executable, "-m", "vsbot", "firmware", "--vehicle", "wmr", "--bus", f"virtual:kill-{tcp_port}",
        "--tcp-port", str(tcp_port), "--udp-out", f"127.0.0.1:{free_port(socket.SOCK_DGRAM)}",
        "--udp-any-local-port", "--params", str(params), "--telemetry-rate", "0",
    ]  # fmt: skip
    log = open(folder / "firmware.log", "ab")  # noqa: SIM115 - the child holds it; closed when this test ends
    return subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, cwd=folder)


def _connect(process: subprocess.Popen, tcp_port: int, log: Path):
    from pymavlink import mavutil

    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        assert process.poll() is None, log.read_text(errors="replace")[-2000:]
        try:
            socket.create_connection(("127.0.0.1", tcp_port), timeout=0.5).close()
            break
        except OSError:
            time.sleep(0.05)
    link = mavutil.mavlink_connection(f"tcp:127.0.0.1:{tcp_port}", source_system=255, source_component=190)
    assert link.wait_heartbeat(timeout=20) is not None, "no heartbeat from the firmware"
    return link


def _flood_then_kill(process: subprocess.Popen, link, echoes_before_kill: int) -> int:
    """PARAM_SET as fast as the link takes it; SIGKILL once the firmware has echoed (saved) this many."""
    echoes = sent = 0
    while echoes < echoes_before_kill:
        value = VALUES[sent % 2]
        link.mav.param_set_send(1, 1, b"NAV_V_MAX", value, 9)  # MAV_PARAM_TYPE_REAL32
        sent += 1
        while (msg := link.recv_match(type="PARAM_VALUE", blocking=False)) is not None:
            echoes += msg.param_id == "NAV_V_MAX"
    process.send_signal(signal.SIGKILL)  # with PARAM_SETs still arriving: mid-save, often
    process.wait(timeout=10)
    link.close()
    return sent


def test_a_firmware_killed_while_saving_leaves_nothing_behind_after_the_next_start(tmp_path: Path) -> None:
    params = tmp_path / "params.json"
    rng = random.Random(17)
    kills = mid_save = 0
    while kills < KILLS or (not mid_save and kills < MAX_KILLS):
        port = free_port()
        process = _start_firmware(tmp_path, params, port)
        try:
            link = _connect(process, port, tmp_path / "firmware.log")
            _flood_then_kill(process, link, echoes_before_kill=rng.randint(3, 40))
        finally:
            if process.poll() is None:
                process.kill()
                process.wait()
        kills += 1
        debris = sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".params.json."))
        mid_save += bool(debris)  # this kill left a temporary file (the next start is to remove it)
    assert mid_save, f"none of {kills} kills landed mid-save: the restart below would prove nothing"
    port = free_port()
    process = _start_firmware(tmp_path, params, port)
    try:
        link = _connect(process, port, tmp_path / "firmware.log")  # MAVLink up: the store has opened its file
        link.mav.param_request_read_send(1, 1, b"NAV_V_MAX", -1)
        echo = link.recv_match(type="PARAM_VALUE", blocking=True, timeout=10)
        link.close()
    finally:
        stop_process(process)
    left = sorted(p.name for p in tmp_path.iterdir() if p.name not in ("params.json", "firmware.log"))
    assert left == [], f"left after the restart: {left} ({mid_save} of {kills} kills landed mid-save)"
    saved = json.loads(params.read_text())  # whole JSON, the last value a save completed
    assert saved.keys() <= {"NAV_V_MAX"} and saved.get("NAV_V_MAX", 0.5) in {float32(v) for v in VALUES}
    assert echo is not None and float32(echo.param_value) == ParamStore("wmr", params).get("NAV_V_MAX")
