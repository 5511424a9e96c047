"""The parameter store: the values in force, from ``protocol.params`` defaults and a persisted file.

Every value is the float32 the wire carries (REAL32, see ``protocol/params.py``). ``param_index`` is the
position in :func:`protocol.params.params_for` for the vehicle, so it is stable as long as the table is.

The file is JSON, one object ``{"NAME": value, ...}`` holding only the values that differ from the table's
defaults (so a changed default reaches vehicles that never set that parameter). It is rewritten atomically
on every successful :meth:`ParamStore.set`: a temporary file in the same directory, written, fsynced, then
``os.replace``d over the old one; a crash leaves either the old or the new file, never half of one.
A process killed between the two leaves its temporary file behind: :func:`remove_stale_temps` (run when a
store opens its file, and before a process's first write of any file) removes those of dead writers only.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import re
import socket
import tempfile
import time
import zlib
from pathlib import Path

from protocol.params import ParamError, ParamSpec, check_value, float32, params_for
from protocol.params import spec as spec_by_name

__all__ = [
    "ParamError", "ParamFileError", "ParamSaveError", "ParamStore", "atomic_write_bytes", "remove_stale_temps",
]  # fmt: skip

log = logging.getLogger(__name__)


class ParamFileError(Exception):
    """The persisted parameter file cannot be used; the message names the file, the problem and the fix."""


class ParamSaveError(ParamError):
    """A valid value could not be written to the parameter file; the value in force is unchanged."""


# A temporary file of atomic_write_bytes: ".NAME.HOST-PID-RANDOM.tmp" beside NAME. HOST is a hash of this
# machine's name (several machines may share a folder), PID the writer's process id; RANDOM is mkstemp's.
_HOST = f"{zlib.crc32(socket.gethostname().encode()):08x}"
_TEMP = r"(?P<host>[0-9a-f]{8})-(?P<pid>[0-9]+)-[a-z0-9_]{8}\.tmp"
_OLD_TEMP = r"[a-z0-9_]{8}\.tmp"  # what writers before the HOST-PID names left: mkstemp's name alone
STALE_TEMP_AGE_S = 600.0  # a temp file no live writer here can own (other machine's, old name) after this
_swept: set[Path] = set()  # targets this process has swept already


def _temp_prefix(path: Path) -> str:
    return f".{path.name}.{_HOST}-{os.getpid()}-"


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except PermissionError:  # another user's process
        return True
    except (ProcessLookupError, OverflowError):  # none, or a pid the kernel cannot have given
        return False
    return True


def _stale(match: re.Match[str], temp: Path, now_s: float) -> bool:
    """Whether no live writer can own ``temp``: this process's own (it is not writing it now), or a
    dead process's on this machine; others' (other machines, the old names) once they are old."""
    if match.group("pid") is not None:
        pid = int(match.group("pid"))
        if match.group("host") == _HOST and (pid == os.getpid() or not _pid_alive(pid)):
            return True
    try:
        return now_s - temp.stat().st_mtime > STALE_TEMP_AGE_S
    except OSError:
        return False


def remove_stale_temps(path: Path) -> list[Path]:
    """Remove the temporary files that killed writers of ``path`` left beside it; returns those removed.

    Only files named as :func:`atomic_write_bytes` names its temporaries for ``path`` are looked at, and
    of those only the ones no live process can be writing (:func:`_stale`): another firmware saving the
    same file at this moment keeps its temporary file. Errors (a folder that cannot be read) are ignored.
    """
    pattern = re.compile(re.escape(f".{path.name}.") + f"(?:{_TEMP}|{_OLD_TEMP})$")
    removed = []
    now_s = time.time()
    try:
        entries = list(os.scandir(path.parent))
    except OSError:
        return removed
    for entry in entries:
        match = pattern.match(entry.name)
        temp = path.parent / entry.name
        if match is None or not entry.is_file(follow_symlinks=False) or not _stale(match, temp, now_s):
            continue
        with contextlib.suppress(FileNotFoundError):  # another process removed it first
            temp.unlink()
            removed.append(temp)
    if removed:
        log.info("removed %d stale temporary file(s) of %s", len(removed), path)
    return removed


def atomic_write_bytes(path: Path, data: bytes, mode: int = 0o644) -> None:
    """Replace ``path`` by ``data`` atomically (temp file + fsync + os.replace + directory fsync).

    On any failure the old file is untouched and the temporary file is removed; the OSError propagates.
    A process's first write of ``path`` first removes what killed writers left (:func:`remove_stale_temps`).
    """
    directory = path.parent
    if path not in _swept:
        remove_stale_temps(path)
        _swept.add(path)
    fd, tmp_name = tempfile.mkstemp(prefix=_temp_prefix(path), suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "wb") as tmp:
            tmp.write(data)
            tmp.flush()
            os.fsync(tmp.fileno())
        os.chmod(tmp_name, mode)
        os.replace(tmp_name, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp_name)
        raise
    # The rename itself is durable only once the directory entry is on disk.
    with contextlib.suppress(OSError):
        dir_fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)


class ParamStore:
    """The parameters of ``vehicle`` ("wmr" or "stepper") in force, persisted to ``path`` (None: memory only).

    Raises :class:`ParamFileError` when the file exists but is not valid JSON, is not an object, names a
    parameter the table never had, or holds a value out of the table's range.
    """

    def __init__(self, vehicle: str, path: Path | None) -> None:
        self.vehicle = vehicle
        self.path = path
        self._specs: tuple[ParamSpec, ...] = params_for(vehicle)
        if not self._specs:
            raise ValueError(f"no parameters for vehicle {vehicle!r}: choose wmr or stepper")
        self._index = {s.name: i for i, s in enumerate(self._specs)}
        self._defaults = {s.name: float32(s.default) for s in self._specs}
        self._values = dict(self._defaults)
        self._foreign: dict[str, float] = {}  # entries of retired or other-vehicle parameters, kept on save
        if path is not None:
            remove_stale_temps(path)  # what a firmware killed while saving left (the file itself is whole)
            _swept.add(path)
        if path is not None and path.exists():
            self._load(path)

    def _load(self, path: Path) -> None:
        try:
            raw = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:  # Recursion: too deep
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ParamFileError(
                f"parameter file {path} is unreadable ({reason}): fix it or delete it to start from defaults"
            ) from None
        if not isinstance(raw, dict):
            raise ParamFileError(
                f"parameter file {path} must hold a JSON object {{NAME: value}}, not {type(raw).__name__}: "
                "fix it or delete it"
            )
        for name, value in raw.items():
            if name not in self._index:
                try:
                    spec_by_name(name)
                except ParamError:
                    raise ParamFileError(
                        f"parameter file {path}: unknown parameter {name!r}: remove that entry"
                    ) from None
                # A retired parameter, or one of the other vehicle: kept in the file, not in force here.
                log.warning("parameter file %s: %s is not a %s parameter; ignored", path, name, self.vehicle)
                self._foreign[name] = value
                continue
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ParamFileError(f"parameter file {path}: {name} must be a finite number, not {value!r}")
            try:
                self._values[name] = check_value(self._specs[self._index[name]], float(value))
            except ParamError as exc:
                raise ParamFileError(f"parameter file {path}: {exc}: fix or remove that entry") from None

    # --- queries -------------------------------------------------------------------------------------

    @property
    def specs(self) -> tuple[ParamSpec, ...]:
        """The vehicle's parameters in index order."""
        return self._specs

    def __len__(self) -> int:
        return len(self._specs)

    def values(self) -> dict[str, float]:
        """All values in force (float32), in index order; a copy."""
        return dict(self._values)

    def get(self, name: str) -> float:
        if name not in self._index:
            raise ParamError(f"no parameter {name!r} for the {self.vehicle}")
        return self._values[name]

    def index_of(self, name: str) -> int:
        """The MAVLink param_index of ``name``; ParamError when the vehicle has no such parameter."""
        index = self._index.get(name)
        if index is None:
            raise ParamError(f"no parameter {name!r} for the {self.vehicle}")
        return index

    def name_at(self, index: int) -> str:
        if not 0 <= index < len(self._specs):
            raise ParamError(f"no parameter index {index}: the {self.vehicle} has 0..{len(self._specs) - 1}")
        return self._specs[index].name

    # --- changes -------------------------------------------------------------------------------------

    def set(self, name: str, value: float) -> float:
        """Set ``name`` to ``value``; returns the value now in force (float32).

        ParamError for an unknown name or a value out of range (nothing changes); ParamSaveError when the
        file could not be written (nothing changes either, in memory or on disk).
        """
        index = self.index_of(name)
        value32 = check_value(self._specs[index], value)
        if value32 == self._values[name]:
            return value32
        old = self._values[name]
        self._values[name] = value32
        try:
            self._save()
        except OSError as exc:
            self._values[name] = old
            raise ParamSaveError(f"{name} not saved to {self.path}: {exc.strerror or exc}; value unchanged") from None
        return value32

    def _save(self) -> None:
        if self.path is None:
            return
        changed = {**self._foreign, **{n: v for n, v in self._values.items() if v != self._defaults[n]}}
        data = (json.dumps(changed, indent=1, sort_keys=False) + "\n").encode("utf-8")
        atomic_write_bytes(self.path, data)
