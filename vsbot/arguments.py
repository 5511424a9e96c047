"""The argparse types of every vsbot option: each value is checked as the command line is parsed.

A bad value is argparse's one-line usage error (``vsbot X: error: argument --opt: ...``, exit 2), never a
traceback and never an error after the command has started its work. Each type returns the value the
command uses (an int, a float, a Path, the checked text). Only the standard library is imported here at
module level: ``vsbot gcs`` must start without the firmware, the plant or numpy.
"""

from __future__ import annotations

import argparse
import ipaddress
import math
import os
import re
from collections.abc import Callable
from pathlib import Path

PORT_MAX = 65535
MAVLINK_PARAM_ID_LEN = 16  # PARAM_SET.param_id is char[16]
SEED_MAX = 2**32 - 1  # what every seeded generator here takes (numpy's legacy one: below 2**32)

Type = Callable[[str], object]


def _fail(text: str, why: str) -> argparse.ArgumentTypeError:
    return argparse.ArgumentTypeError(f"{text!r} {why}")


# -- numbers ---------------------------------------------------------------------------------------------


def whole(lo: int | None = None, hi: int | None = None, what: str = "") -> Callable[[str], int]:
    """A whole number in ``lo..hi`` (either end open when None); ``what`` names the range in the error."""

    def check(text: str) -> int:
        try:
            value = int(text.strip(), 10)
        except ValueError:
            raise _fail(text, "is not a whole number") from None
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            if what:
                raise _fail(text, f"is not {what}")
            if hi is None:
                raise _fail(text, "must be positive" if lo == 1 else f"must be at least {lo}")
            raise _fail(text, f"must be in {lo}..{hi}")
        return value

    check.__name__ = "whole"
    return check


positive_int = whole(1)
non_negative_int = whole(0, what="0 or more")
seed = whole(0, SEED_MAX, what=f"a seed in 0..{SEED_MAX}")
port = whole(1, PORT_MAX, what=f"a port in 1..{PORT_MAX}")
port_or_any = whole(0, PORT_MAX, what=f"a port in 1..{PORT_MAX} (or 0: any free port)")
mission_seq = whole(0, 65535, what="an item number in 0..65535")
mavlink_id = whole(1, 255, what="a MAVLink id in 1..255")


def vehicle_id(text: str) -> int:
    """A vehicle's MAVLink system id: 1..254 except 245 (MAVSDK's) and 255 (ground stations')."""
    value = whole(1, 254, what="a vehicle id in 1..254")(text)
    if value == 245:
        raise _fail(text, "is MAVSDK's system id: choose another in 1..254")
    return value


def number(
    lo: float | None = None, hi: float | None = None, *, above: bool = False, what: str = ""
) -> Callable[[str], float]:
    """A finite float, at least ``lo`` (above it with ``above``) and at most ``hi``; NaN and inf refused."""

    def check(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise _fail(text, "is not a number") from None
        if not math.isfinite(value):
            raise _fail(text, f"must be {what or 'a finite number'}")
        if (lo is not None and (value < lo or (above and value == lo))) or (hi is not None and value > hi):
            raise _fail(text, f"must be {what}")
        return value

    check.__name__ = "number"
    return check


finite_float = number()
positive_float = number(0.0, above=True, what="a positive finite number")
non_negative_float = number(0.0, what="0 or a positive finite number")
seconds = positive_float  # a timeout, a wait


# -- text ---------------------------------------------------------------------------------------------------


def non_empty(what: str) -> Callable[[str], str]:
    def check(text: str) -> str:
        if not text.strip():
            raise argparse.ArgumentTypeError(f"empty {what}")
        return text

    check.__name__ = "non_empty"
    return check


def name_list(what: str) -> Callable[[str], list[str]]:
    """``A,B,...``: one or more non-empty names (blanks around them ignored)."""

    def check(text: str) -> list[str]:
        names = [name.strip() for name in text.split(",")]
        if not text.strip() or not all(names):
            raise _fail(text, f"is not a list of {what}: write A or A,B,...")
        return names

    check.__name__ = "name_list"
    return check


def zenoh_chunk(what: str) -> Callable[[str], str]:
    """One zenoh key chunk (a CAN channel, a robot id): letters, digits, ``_ . -``."""

    def check(text: str) -> str:
        from protocol.zenoh_keys import check_chunk

        try:
            return check_chunk(text, what)
        except ValueError as error:
            raise argparse.ArgumentTypeError(str(error)) from None

    check.__name__ = "zenoh_chunk"
    return check


def zenoh_endpoint(text: str) -> str:
    from protocol.zenoh_session import ZenohEndpointError, check_endpoint

    try:
        return check_endpoint(text)
    except ZenohEndpointError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def bus_spec(text: str) -> str:
    """A ``--bus`` spec (protocol.bus), checked; the text itself is what the command passes on."""
    from protocol.bus import BusSpecError, parse_bus_spec

    try:
        parse_bus_spec(text)
    except BusSpecError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return text


_LABEL = r"[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?"
_HOSTNAME = re.compile(rf"(?=.{{1,253}}$){_LABEL}(\.{_LABEL})*")


def host(text: str) -> str:
    """An IP address or a host name (no empty text: that would mean every interface)."""
    try:
        ipaddress.ip_address(text)
        return text
    except ValueError:
        pass
    if re.fullmatch(r"[0-9.]+", text) or not _HOSTNAME.fullmatch(text):
        raise _fail(text, "is not an IP address or host name")
    return text


def host_port(text: str) -> str:
    """``HOST:PORT`` with a port in 1..65535 (a destination: port 0 is none)."""
    address, _, port_text = text.rpartition(":")
    if not address or not port_text:
        raise _fail(text, "is not HOST:PORT")
    host(address)
    port(port_text)
    return text


def mavlink_connection(text: str) -> str:
    """A pymavlink connection string the ground station opens (groundstation.mavlink_socket)."""
    from groundstation.mavlink_socket import SCHEMES, split_url

    try:
        split_url(text)
    except ValueError as error:
        schemes = ", ".join(f"{scheme}:HOST:PORT" for scheme in SCHEMES)
        raise argparse.ArgumentTypeError(f"connection {text!r} is not supported ({error}): use {schemes}") from None
    return text


def param_name(text: str) -> str:
    """A MAVLink parameter name: 1 to 16 printable ASCII characters (PARAM_SET's param_id)."""
    if not text or not text.isascii() or not text.isprintable() or " " in text:
        raise _fail(text, "is not a parameter name: printable ASCII letters, digits and '_'")
    if len(text) > MAVLINK_PARAM_ID_LEN:
        raise _fail(text, f"has {len(text)} characters: a MAVLink parameter name has at most {MAVLINK_PARAM_ID_LEN}")
    return text


def waypoints(text: str) -> str:
    """``X,Y;X,Y;...`` in metres, refused as a mission would be (:func:`vsbot.wmr_run.parse_waypoints`)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("empty waypoint list: write X,Y;X,Y;... in metres")
    from vsbot.wmr_run import parse_waypoints

    try:
        parse_waypoints(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return text


def numbers(count: tuple[int, ...], what: str) -> Callable[[str], str]:
    """``A[,B]``: this many comma-separated finite numbers (the text is passed on unchanged)."""

    def check(text: str) -> str:
        parts = text.split(",")
        try:
            values = [float(part) for part in parts]
        except ValueError:
            raise _fail(text, f"is not {what}") from None
        if len(values) not in count or not all(math.isfinite(v) for v in values):
            raise _fail(text, f"is not {what}")
        return text

    check.__name__ = "numbers"
    return check


# -- files and folders ------------------------------------------------------------------------------------


def _writable_dir(folder: Path) -> bool:
    return folder.is_dir() and os.access(folder, os.W_OK | os.X_OK)


def _nearest_existing(path: Path) -> Path:
    path = path.absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def output_dir(text: str) -> Path:
    """A folder to write into: an existing writable one, or one that can be created (its nearest existing
    parent a writable folder). An existing file, or a folder under one, is refused."""
    if not text:
        raise argparse.ArgumentTypeError("empty folder name")
    path = Path(text)
    if path.exists():
        if not path.is_dir():
            raise _fail(text, "exists and is not a folder: give a folder (or a new name)")
        if not _writable_dir(path):
            raise _fail(text, "is a folder this user cannot write into")
        return path
    parent = _nearest_existing(path)
    if not parent.is_dir():
        raise _fail(text, f"cannot be created: {parent} is a file, not a folder")
    if not _writable_dir(parent):
        raise _fail(text, f"cannot be created: this user cannot write into {parent}")
    return path


def output_file(text: str) -> Path:
    """A file to (over)write in an existing writable folder: not a folder, not under a file."""
    return _output_file(text, make_parents=False)


def creatable_file(text: str) -> Path:
    """A file to (over)write whose missing parent folders the command creates."""
    return _output_file(text, make_parents=True)


def _output_file(text: str, *, make_parents: bool) -> Path:
    if not text:
        raise argparse.ArgumentTypeError("empty file name")
    path = Path(text).expanduser()
    if path.is_dir():
        raise _fail(text, "is a folder: give a file name")
    if path.exists() and not os.access(path, os.W_OK):
        raise _fail(text, "exists and this user cannot write it")
    parent = path.absolute().parent
    if make_parents:
        output_dir(str(parent))
    elif not parent.is_dir():
        raise _fail(text, f"cannot be written: no folder {parent}")
    elif not _writable_dir(parent):
        raise _fail(text, f"cannot be written: this user cannot write into {parent}")
    return path


def input_file(text: str) -> Path:
    """An existing, readable regular file."""
    path = Path(text).expanduser()
    if not path.exists():
        raise _fail(text, "does not exist")
    if not path.is_file():
        raise _fail(text, "is not a regular file")
    if not os.access(path, os.R_OK):
        raise _fail(text, "cannot be read by this user")
    return path


def input_path(text: str) -> Path:
    """An existing file or folder that can be read."""
    path = Path(text).expanduser()
    if not text or not path.exists():
        raise _fail(text, "does not exist")
    if not os.access(path, os.R_OK):
        raise _fail(text, "cannot be read by this user")
    return path


def folder_to_read(text: str) -> Path:
    """A folder to read from; one that does not exist (yet) is empty, a file is refused."""
    path = Path(text).expanduser()
    if not text or (path.exists() and not path.is_dir()):
        raise _fail(text, "is not a folder")
    return path


# -- vehicle vocabulary ------------------------------------------------------------------------------------


def mode_name(text: str) -> str:
    """A mode of protocol/modes.py by name (any case)."""
    from protocol.modes import ModeError, mode_by_name

    try:
        mode_by_name(text)
    except ModeError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return text


def selectable_mode(text: str) -> str:
    """A mode a ground station may select (``gcs mode``)."""
    from protocol.modes import mode_by_name, selectable_names

    mode_name(text)
    if not mode_by_name(text).user_selectable:
        names = ", ".join(selectable_names())
        raise argparse.ArgumentTypeError(f"mode {mode_by_name(text).name} cannot be selected: choose one of {names}")
    return text


def case_name(text: str) -> str:
    """A wmr case of vsbot/wmr_cases.py by name."""
    from vsbot import wmr_cases

    try:
        return wmr_cases.case(text.strip()).name
    except wmr_cases.UnknownCaseError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
