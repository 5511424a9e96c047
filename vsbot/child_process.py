"""Children that end with their parent: ``vsbot up``, ``vsbot paper --processes`` and the benches start the
plant and the firmware as processes; if the parent dies without stopping them (SIGKILL, a crash, a closed
terminal), a real-time plant would go on burning a core and holding its bus port.

The parent passes its pid in the environment (:func:`popen`); the child, at start (vsbot.cli.main), asks the
Linux kernel for a SIGTERM when that parent dies (prctl PR_SET_PDEATHSIG), which the plant and the firmware
handle as Ctrl-C: they stop and write their records. Elsewhere (not Linux) nothing changes.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys

PARENT_PID_ENV = "VSBOT_PARENT_PID"
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def popen(args: list[str], **kwargs) -> subprocess.Popen:
    """subprocess.Popen for a ``vsbot`` child that is to end with this process."""
    env = dict(kwargs.pop("env", None) or os.environ)
    env[PARENT_PID_ENV] = str(os.getpid())
    return subprocess.Popen(args, env=env, **kwargs)


def end_with_parent() -> None:
    """In a child started by :func:`popen`: SIGTERM when the parent dies. Its own children do not inherit it."""
    parent = os.environ.pop(PARENT_PID_ENV, None)
    if parent is None or not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) != 0:
            return
    except (OSError, AttributeError):
        return
    if os.getppid() != int(parent):  # the parent died before the prctl: nobody would send the signal
        os.kill(os.getpid(), signal.SIGTERM)
