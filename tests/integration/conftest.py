"""Fixtures of the bus integration tests: a private zenoh endpoint per test, and child processes
that are always killed in teardown.

Every test meets on its own free loopback port (never the default 7447), so a vsbot stack running on
this machine neither disturbs the tests nor sees their frames, and tests do not see each other.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
CHILD_BUS = HERE / "child_bus.py"


def free_port() -> int:
    """A TCP port of 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.fixture
def endpoint() -> str:
    """This test's own zenoh meeting endpoint on a free loopback port."""
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def channel() -> str:
    """A CAN channel name no other test uses (a second guard besides the private endpoint).

    It ends in letters: python-can's log writers turn a channel name's trailing digits into the
    file's channel number (``can.util.channel2int``), and the BLF writer fails on one above 65535.
    """
    return f"it-{uuid.uuid4().hex[:8]}-bus"


class Child:
    """A child process whose stdout lines are read by a thread, so reads can time out."""

    def __init__(self, args: list[str], name: str, log_dir: Path, env: dict[str, str] | None = None) -> None:
        self.name = name
        self.stderr_path = log_dir / f"{name}-{uuid.uuid4().hex[:6]}.stderr"
        self._stderr = self.stderr_path.open("wb")
        full_env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        self.process = subprocess.Popen(
            args,
            cwd=REPO,
            env=full_env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            text=True,
        )
        self._lines: queue.Queue[str | None] = queue.Queue()
        self._reader = threading.Thread(target=self._read, name=f"{name}-stdout", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self._lines.put(line)
        self._lines.put(None)

    def stderr_tail(self) -> str:
        self._stderr.flush()
        text = self.stderr_path.read_text(errors="replace").strip().splitlines()
        return " | ".join(text[-5:]) if text else "(no stderr)"

    def line(self, timeout: float) -> str:
        """The next stdout line; fails the test if none comes within ``timeout`` s."""
        try:
            line = self._lines.get(timeout=timeout)
        except queue.Empty:
            pytest.fail(f"{self.name}: no output within {timeout:.0f} s; stderr: {self.stderr_tail()}")
        if line is None:
            self.process.wait(timeout=5)
            pytest.fail(f"{self.name} exited ({self.process.returncode}) early; stderr: {self.stderr_tail()}")
        return line.rstrip("\n")

    def json(self, timeout: float) -> dict:
        """The next stdout line that is a JSON object."""
        deadline = time.monotonic() + timeout
        while True:
            line = self.line(max(0.01, deadline - time.monotonic()))
            if line.startswith("{"):
                return json.loads(line)

    def wait_for_text(self, text: str, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while True:
            line = self.line(max(0.01, deadline - time.monotonic()))
            if text in line:
                return line

    def close_stdin(self) -> None:
        if self.process.stdin and not self.process.stdin.closed:
            with contextlib.suppress(OSError):
                self.process.stdin.close()

    def wait(self, timeout: float) -> int:
        try:
            return self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            tail = self.stderr_tail()  # before kill() closes the file
            self.kill()
            pytest.fail(f"{self.name} did not exit within {timeout:.0f} s; stderr: {tail}")

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
        try:
            self.process.wait(timeout=10)
        finally:
            self.close_stdin()
            if self.process.stdout:
                self.process.stdout.close()
            self._stderr.close()


@pytest.fixture
def spawn(tmp_path: Path) -> Iterator:
    """``spawn(args, name, env=None) -> Child``; every child is killed when the test ends."""
    children: list[Child] = []

    def _spawn(args: list[str], name: str, env: dict[str, str] | None = None) -> Child:
        child = Child(args, name, tmp_path, env)
        children.append(child)
        return child

    yield _spawn
    for child in children:
        child.kill()


@pytest.fixture
def child_bus(spawn):
    """``child_bus(role, endpoint, channel, *args) -> Child`` running tests/integration/child_bus.py."""

    def _child_bus(role: str, endpoint: str, channel: str, *args: str | int) -> Child:
        return spawn(
            [sys.executable, str(CHILD_BUS), role, endpoint, channel, *map(str, args)],
            f"child_bus-{role}",
        )

    return _child_bus


@pytest.fixture
def buses() -> Iterator[list]:
    """A list the test appends its buses to; each is shut down at teardown (a second shutdown is harmless)."""
    opened: list = []
    yield opened
    for bus in reversed(opened):
        bus.shutdown()
