"""The parameter micro-service from the ground station's side: list, get, set.

Every vsbot parameter is REAL32 on the wire; values are returned as the float32 the vehicle holds.
A list completes even when values are lost or the vehicle is busy with other readers: what is missing
once the stream ends (its last index arrived) or pauses for ``LIST_GAP_S`` is asked for by index, a
batch at a time, as QGroundControl does, until every index is in or the time is up.
Failures are :class:`ParamTransferError` (a LinkError: exit code 1) with the vehicle's PARAM_ERROR code or
STATUSTEXT reason.
"""

from __future__ import annotations

import time

from groundstation.connection import LinkError, VehicleLink, mavlink, short_enum_name
from groundstation.mission_files import float32

REQUEST_TIMEOUT_S = 1.0
RETRIES = 3
# PARAM_REQUEST_LIST streams are paced by the vehicle; a gap this long means the rest was lost.
LIST_GAP_S = 1.0
READ_BATCH = 10  # missing indices asked for at once


class ParamTransferError(LinkError):
    """The vehicle did not answer, has no such parameter, or kept another value."""


def _name_of(msg) -> str:
    name = msg.param_id
    if isinstance(name, bytes):
        name = name.decode("ascii", "replace")
    return name.rstrip("\x00")


def _encode_name(name: str) -> bytes:
    return name.encode("ascii")


def list_params(link: VehicleLink, timeout_s: float = 20.0) -> dict[str, float]:
    """Every parameter of the vehicle, in param_index order: name -> value."""
    by_index: dict[int, tuple[str, float]] = {}
    count: int | None = None
    deadline = time.monotonic() + timeout_s
    request_list = link.mav.param_request_list_encode(link.target_system, link.vehicle_compid)
    link.send(request_list)
    list_tries = 1
    streaming = True  # the vehicle's stream may still bring what is missing
    asked: set[int] = set()  # the indices last asked for one by one
    while count is None or len(by_index) < count:
        if time.monotonic() >= deadline:
            got = f"{len(by_index)} of {count}" if count is not None else "none"
            raise ParamTransferError(f"parameter list incomplete after {timeout_s:g} s: got {got}")
        wait_s = LIST_GAP_S if streaming else REQUEST_TIMEOUT_S
        msg = link.wait_for(["PARAM_VALUE"], min(wait_s, deadline - time.monotonic()))
        if msg is not None:
            count = msg.param_count
            if 0 <= msg.param_index < count:
                by_index[msg.param_index] = (_name_of(msg), msg.param_value)
                streaming = streaming and msg.param_index != count - 1  # the stream's last value: it is over
                if not streaming and len(by_index) < count and asked <= by_index.keys():
                    asked = _request_missing(link, by_index, count)  # the next batch, at once
            continue
        if count is None:
            if list_tries >= RETRIES:
                raise ParamTransferError(f"no PARAM_VALUE from the vehicle after {RETRIES} PARAM_REQUEST_LISTs")
            link.send(request_list)
            list_tries += 1
            continue
        # A gap: the stream is over (or lost), or requests went unanswered: ask again for what is missing.
        streaming = False
        asked = _request_missing(link, by_index, count)
    return {name: value for _, (name, value) in sorted(by_index.items())}


def _request_missing(link: VehicleLink, by_index: dict[int, tuple[str, float]], count: int) -> set[int]:
    """PARAM_REQUEST_READ by index for the first READ_BATCH missing indices; returns them."""
    missing = [i for i in range(count) if i not in by_index][:READ_BATCH]
    for index in missing:
        link.send(link.mav.param_request_read_encode(link.target_system, link.vehicle_compid, b"", index))
    return set(missing)


def _check_name(name: str) -> None:
    if not name or len(name) > 16 or not name.isascii():
        raise ValueError(f"parameter name {name!r} must be 1..16 ASCII characters (MAVLink's limit)")


def get_param(link: VehicleLink, name: str) -> float:
    """The value the vehicle holds for ``name``."""
    _check_name(name)
    request = link.mav.param_request_read_encode(link.target_system, link.vehicle_compid, _encode_name(name), -1)
    for _ in range(RETRIES):
        link.send(request)
        msg = link.wait_for(["PARAM_VALUE", "PARAM_ERROR"], REQUEST_TIMEOUT_S, lambda m: _name_of(m) == name)
        if msg is None:
            continue
        if msg.get_type() == "PARAM_ERROR":
            raise ParamTransferError(
                f"vehicle has no parameter {name}: {short_enum_name('MAV_PARAM_ERROR', msg.error)}"
            )
        return msg.param_value
    raise ParamTransferError(f"no answer for parameter {name} after {RETRIES} requests (does the vehicle have it?)")


def set_param(link: VehicleLink, name: str, value: float) -> float:
    """Set ``name`` to ``value`` (REAL32); returns the value in force, or raises if the vehicle kept another."""
    _check_name(name)
    first_text = len(link.texts)
    wanted = float32(value)
    message = link.mav.param_set_encode(
        link.target_system, link.vehicle_compid, _encode_name(name), value, mavlink.MAV_PARAM_TYPE_REAL32
    )
    error = None
    for _ in range(RETRIES):
        link.send(message)
        deadline = time.monotonic() + REQUEST_TIMEOUT_S
        echo = None
        while time.monotonic() < deadline:
            msg = link.wait_for(
                ["PARAM_VALUE", "PARAM_ERROR"], deadline - time.monotonic(), lambda m: _name_of(m) == name
            )
            if msg is None:
                break
            if msg.get_type() == "PARAM_ERROR":
                error = short_enum_name("MAV_PARAM_ERROR", msg.error)
                continue  # the vehicle also sends the value in force
            echo = msg
            break
        if echo is None:
            if error is not None:
                break
            continue
        if echo.param_value == wanted:
            return echo.param_value
        if error is None:
            link.drain(0.2)  # a STATUSTEXT may follow the echo
            texts = link.texts_since(first_text)
            error = "; ".join(texts) if texts else None
        reason = f": {error}" if error else ""
        raise ParamTransferError(f"vehicle kept {name}={echo.param_value:g}, refusing {value:g}{reason}")
    if error is not None:
        raise ParamTransferError(f"vehicle refused {name}={value:g}: {error}")
    raise ParamTransferError(f"no PARAM_VALUE echo for {name} after {RETRIES} tries (does the vehicle have it?)")
