"""Shared test fixtures: the repository root, and a vsbot CLI runner that runs the real command."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


def pytest_configure(config: pytest.Config) -> None:
    # A runner started in the background by a non-interactive shell (``pytest &``, nohup) inherits SIGINT
    # ignored, and an ignored signal stays ignored across exec: every child the tests stop with SIGINT, as a
    # user's Ctrl-C would (python-can's logger, vsbot up), would then never stop. A handler is not inherited.
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO_ROOT


def run_vsbot(*args: str, timeout: float = 120.0, env: dict | None = None) -> subprocess.CompletedProcess:
    """Run ``python -m vsbot ARGS`` as a user would, capturing its output."""
    return subprocess.run(
        [sys.executable, "-m", "vsbot", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=REPO_ROOT,
        env=env,
    )
