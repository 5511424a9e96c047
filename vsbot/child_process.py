"""Children that end with their parent, each on a CPU of its own.

``vsbot up``, ``vsbot paper --processes`` and the benches start the plant and the firmware as processes; if
the parent dies without stopping them (SIGKILL, a crash, a closed terminal), a real-time plant would go on
burning a core and holding its bus port.

The parent passes its pid in the environment (:func:`popen`); the child, at start (vsbot.cli.main), asks the
Linux kernel for a SIGTERM when that parent dies (prctl PR_SET_PDEATHSIG), which the plant and the firmware
handle as Ctrl-C: they stop and write their records. Elsewhere (not Linux) nothing changes.

**A pair on two CPUs.** In lockstep the launchers start the plant on one CPU and the firmware on another
(:func:`pair_cpus`: the first two this process may use, the next two for ``vsbot up --instance 1`` and so on,
round the CPUs there are; none with fewer than two, or with ``VSBOT_NO_PIN`` set): the
child pins itself, and so every thread it starts, at start (:func:`pin_from_parent`, ``VSBOT_CPU``), and
runs zenoh's runtimes on one worker thread each (``ZENOH_RUNTIME``, unless set). In lockstep the two take
turns, so each has a CPU to itself; the likely reason it is faster: a frame's hand-over from zenoh's
receiving thread to the Python thread then stays on one CPU instead of crossing to the other (an
inter-processor wake-up, dear in a VM).
Measured (the wmr paper case as two processes over zenoh, 8 s of it, 8 runs each, pinned and unpinned
alternating, 2-core machine): 2.81x real time unpinned (``VSBOT_NO_PIN=1``), 3.10x pinned, medians; in an
earlier round pinned alone gave +3 % and one-thread runtimes alone +0-5 %, both together +14 %. Real-time
runs are not pinned: there it gained nothing (`vsbot demo`, one run each: 1.9-2.0 % deadline misses pinned
against 1.2-2.1 % unpinned), and a pinned process cannot move away from whatever else runs on its CPU.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys

PARENT_PID_ENV = "VSBOT_PARENT_PID"
CPU_ENV = "VSBOT_CPU"  # the CPU a child pins itself to
NO_PIN_ENV = "VSBOT_NO_PIN"  # set (to anything but ""): launchers leave their children unpinned
_PR_SET_PDEATHSIG = 1  # linux/prctl.h
# zenoh's runtimes with one worker thread each, as its ZENOH_RUNTIME environment variable spells it (read
# when zenoh first uses a runtime): what a pinned child runs with, unless the variable is set already.
ONE_CPU_ZENOH_RUNTIMES = (
    "(rx: (worker_threads: 1), tx: (worker_threads: 1), app: (worker_threads: 1), "
    "acc: (worker_threads: 1), net: (worker_threads: 1))"
)


def popen(args: list[str], *, cpu: int | None = None, **kwargs) -> subprocess.Popen:
    """subprocess.Popen for a ``vsbot`` child that is to end with this process (and to run on ``cpu``)."""
    env = dict(kwargs.pop("env", None) or os.environ)
    env[PARENT_PID_ENV] = str(os.getpid())
    if cpu is not None:
        env[CPU_ENV] = str(cpu)
        env.setdefault("ZENOH_RUNTIME", ONE_CPU_ZENOH_RUNTIMES)
    return subprocess.Popen(args, env=env, **kwargs)


def usable_cpus() -> int:
    """How many CPUs this process may run on (its affinity): the default number of worker processes."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def pair_cpus(pin: bool = True, instance: int = 0) -> tuple[int, int] | tuple[None, None]:
    """The CPUs for a (plant, firmware) pair: of those this process may run on, the first two, or for robot
    ``instance`` N (``vsbot up --instance N``) the pair 2N, 2N + 1 round them, so that several robots spread
    over a larger machine; (None, None) with fewer than two, off Linux, with ``VSBOT_NO_PIN`` set, or ``pin``
    False (``vsbot up --no-pin``)."""
    if not pin or os.environ.get(NO_PIN_ENV) or not hasattr(os, "sched_getaffinity"):
        return None, None
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return None, None
    first = (2 * instance) % len(cpus)
    return cpus[first], cpus[(first + 1) % len(cpus)]


def pin_from_parent() -> None:
    """In a child started by :func:`popen` with a ``cpu`` (or by hand with ``VSBOT_CPU=N``): this process, and
    every thread it starts from now on (zenoh's among them), runs on that CPU only, and zenoh's runtimes get
    one worker thread each."""
    cpu = os.environ.pop(CPU_ENV, None)
    if cpu is None or not hasattr(os, "sched_setaffinity"):
        return
    try:
        os.sched_setaffinity(0, {int(cpu)})
    except (ValueError, OSError):  # not a CPU this process may use (e.g. a cgroup changed): run unpinned
        return
    os.environ.setdefault("ZENOH_RUNTIME", ONE_CPU_ZENOH_RUNTIMES)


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
