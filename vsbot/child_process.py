"""Children that end with their parent; lockstep pairs with one-thread zenoh runtimes, pinned if asked.

``vsbot up``, ``vsbot paper --processes`` and the benches start the plant and the firmware as processes; if
the parent dies without stopping them (SIGKILL, a crash, a closed terminal), a real-time plant would go on
burning a core and holding its bus port. So the parent passes its pid in the environment (:func:`popen`)
and the child asks the Linux kernel for a SIGTERM when that parent dies (prctl PR_SET_PDEATHSIG), which
the plant and the firmware handle as Ctrl-C. Elsewhere (not Linux) nothing changes.

Lockstep pairs run zenoh's runtimes on one worker thread each (``ZENOH_RUNTIME``): the two take turns, so
more threads only add hand-overs. Pinning each to a CPU of its own (:func:`pair_cpus`,
:func:`pin_from_parent`) is opt-in (``--pin``, ``VSBOT_PIN=1``), since a pinned process cannot move away
from whatever else runs on its CPU; the measurements: docs/performance.md, "Pinning, measured again".
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import sys
from collections.abc import Iterator

from vsbot.stop_signals import STOP_SIGNALS

PARENT_PID_ENV = "VSBOT_PARENT_PID"
CPU_ENV = "VSBOT_CPU"  # the CPU a child pins itself to
PIN_ENV = "VSBOT_PIN"  # set (to anything but ""): launchers pin a lockstep pair as ``--pin`` does
_PR_SET_PDEATHSIG = 1  # linux/prctl.h
# zenoh's runtimes with one worker thread each, as its ZENOH_RUNTIME environment variable spells it (read
# when zenoh first uses a runtime): what a lockstep or pinned child runs with, unless the variable is set.
ONE_THREAD_ZENOH_RUNTIMES = (
    "(rx: (worker_threads: 1), tx: (worker_threads: 1), app: (worker_threads: 1), "
    "acc: (worker_threads: 1), net: (worker_threads: 1))"
)


def popen(args: list[str], *, cpu: int | None = None, lockstep: bool = False, **kwargs) -> subprocess.Popen:
    """subprocess.Popen for a ``vsbot`` child that is to end with this process (and to run on ``cpu``);
    ``lockstep``: one half of a lockstep pair (zenoh's runtimes on one thread each).

    The child starts with SIGINT and SIGTERM blocked (the mask survives fork and exec) and vsbot's main
    unblocks them once its handlers are set: a stop that arrives while the interpreter is still starting
    waits for them, where it used to hit Python's site import and end the child with code 1 and a traceback.
    """
    env = dict(kwargs.pop("env", None) or os.environ)
    env[PARENT_PID_ENV] = str(os.getpid())
    if cpu is not None:
        env[CPU_ENV] = str(cpu)
    if cpu is not None or lockstep:
        env.setdefault("ZENOH_RUNTIME", ONE_THREAD_ZENOH_RUNTIMES)
    held = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        return subprocess.Popen(args, env=env, **kwargs)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, held)


def popen_pair(
    firmware_args: list[str], plant_args: list[str], *, lockstep: bool, pin: bool = False, instance: int = 0, **kwargs
) -> tuple[subprocess.Popen, subprocess.Popen]:
    """(plant, firmware): ``vsbot firmware FIRMWARE_ARGS`` and then ``vsbot plant PLANT_ARGS`` (the plant waits
    for the firmware's heartbeat), each ending with this process; in lockstep with one-thread zenoh runtimes,
    and pinned to a CPU each (:func:`pair_cpus`) when ``pin`` or VSBOT_PIN asks, in lockstep only (a pinned
    process cannot move away from whatever else runs on its CPU). ``kwargs`` go to both Popens."""
    plant_cpu, firmware_cpu = pair_cpus(pin, instance) if lockstep else (None, None)
    command = [sys.executable, "-m", "vsbot"]
    firmware = popen([*command, "firmware", *firmware_args], cpu=firmware_cpu, lockstep=lockstep, **kwargs)
    plant = popen([*command, "plant", *plant_args], cpu=plant_cpu, lockstep=lockstep, **kwargs)
    return plant, firmware


def usable_cpus() -> int:
    """How many CPUs this process may run on (its affinity): the default number of worker processes."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def pair_cpus(pin: bool = False, instance: int = 0) -> tuple[int, int] | tuple[None, None]:
    """The CPUs to pin a (plant, firmware) pair to, when ``pin`` (``vsbot up --pin``) or ``VSBOT_PIN`` asks:
    of those this process may run on, the first two, or for robot ``instance`` N (``vsbot up --instance N``)
    the pair 2N, 2N + 1 round them, so that several robots spread over a larger machine; else, with fewer
    than two, or off Linux, (None, None): unpinned."""
    if not (pin or os.environ.get(PIN_ENV)) or not hasattr(os, "sched_getaffinity"):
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
    os.environ.setdefault("ZENOH_RUNTIME", ONE_THREAD_ZENOH_RUNTIMES)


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


@contextlib.contextmanager
def stop_signals_held() -> Iterator[None]:
    """Within: SIGINT and SIGTERM are held, and the first is handled as usual on leaving.

    For starting a stack: a stop that arrives between two ``popen`` calls (or inside one) would otherwise leave
    a child started that the launcher has no handle on. Handlers, not a signal mask, here: the children get
    their mask from :func:`popen`.
    """
    held: list[int] = []
    stops = (signal.SIGINT, signal.SIGTERM)
    previous = {signum: signal.signal(signum, lambda signum, _frame: held.append(signum)) for signum in stops}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        if held:
            handler = previous[held[0]]
            if callable(handler):
                handler(held[0], None)  # raises, as the handler vsbot's main installs does
            elif handler == signal.SIG_DFL:
                os.kill(os.getpid(), held[0])
