"""MAVProxy, a stock ground station, against the real firmware: connect, load a .waypoints file, list the
parameters, set modes by name with vsbot's installed mode map, and arm.

MAVProxy runs as its own process on a pipe (its non-interactive use: commands on stdin); HOME points at a
temporary folder, where ``vsbot gcs mode-map --install`` writes pymavlink's custom mode map.
"""

from __future__ import annotations

import os
import queue
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from protocol.params import params_for
from tests.conftest import REPO_ROOT
from tests.system.stack import VehicleStack

pytestmark = pytest.mark.slow
MAVPROXY = shutil.which("mavproxy.py", path=str(Path(sys.executable).parent)) or shutil.which("mavproxy.py")


class Console:
    """MAVProxy on a pipe: send a command line, wait for a line that contains some text."""

    def __init__(self, connect: str, home: Path, state: Path) -> None:
        env = {**os.environ, "HOME": str(home)}
        self.process = subprocess.Popen(
            [MAVPROXY, "--master", connect, "--state-basedir", str(state), "--nowait", "--default-modules",
             "wp,param,mode,arm,cmdlong,misc,link,log,signing"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
        )  # fmt: skip
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self.lines.put(line.rstrip("\n"))

    def send(self, command: str) -> None:
        assert self.process.stdin is not None
        self.process.stdin.write(command + "\n")
        self.process.stdin.flush()

    def expect(self, text: str, timeout_s: float = 20.0) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.1)
            except queue.Empty:
                continue
            self.seen.append(line)
            if text in line:
                return line
        raise AssertionError(f"MAVProxy never printed {text!r}; it printed:\n" + "\n".join(self.seen[-40:]))

    def close(self) -> None:
        if self.process.poll() is None:
            self.send("exit")
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()


@pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy is not installed (pip install -e '.[test]')")
def test_mavproxy_loads_a_mission_lists_parameters_sets_modes_and_arms(tmp_path):
    home = tmp_path / "home"
    home.mkdir()
    installed = subprocess.run(
        [sys.executable, "-m", "vsbot", "gcs", "mode-map", "--install"],
        capture_output=True, text=True, env={**os.environ, "HOME": str(home)}, cwd=REPO_ROOT, timeout=60,
    )  # fmt: skip
    assert installed.returncode == 0, installed.stderr
    stack = VehicleStack(tmp_path / "vehicle").start()
    console = Console(stack.connect, home, tmp_path / "mavproxy")
    try:
        console.expect("Detected vehicle 1:1")
        console.expect("Mode HOLD")  # the heartbeat's custom_mode named through the installed map
        console.expect(f"Received {len(params_for('wmr'))} parameters", timeout_s=30)
        console.send(f"wp load {REPO_ROOT / 'missions' / 'square.waypoints'}")
        console.expect("Sent all")
        console.expect("ACCEPTED")
        console.send("param show VSC_K1")
        assert console.expect("VSC_K1").split()[-1] == "1.0"
        console.send("mode MISSION")
        console.expect("Mode MISSION")
        console.send("arm throttle")
        console.expect("ARMED")
        console.send("mode HOLD")
        console.expect("Mode HOLD")
    finally:
        console.close()
        stack.stop()
