"""``open_bus(spec)``: the one way vsbot processes get a CAN bus.

Bus specs (the ``--bus`` option of every vsbot command):

===========================  ====================================================================
``zenoh``                    the default: :class:`protocol.zenoh_bus.ZenohBus` on the default
                             endpoint (``$VSBOT_ZENOH_ENDPOINT`` or ``tcp/127.0.0.1:7447``)
``zenoh:ENDPOINT``           the same on another meeting endpoint, e.g. ``zenoh:tcp/10.0.0.2:7447``
``socketcan:CHANNEL``        Linux SocketCAN, e.g. ``socketcan:vcan0`` or a real ``can0``
``virtual:NAME``             python-can's in-process virtual bus (tests, one-process runs)
``INTERFACE:CHANNEL``        any other python-can interface, e.g. ``pcan:PCAN_USBBUS1``
===========================  ====================================================================

The CAN channel name of a zenoh bus (which separates robots sharing one zenoh mesh) is the
``channel`` argument, not part of the spec.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import can

from protocol.zenoh_bus import INTERFACE_NAME
from protocol.zenoh_keys import DEFAULT_CAN_CHANNEL
from protocol.zenoh_session import ZenohEndpointError, check_endpoint

DEFAULT_BUS_SPEC = "zenoh"
SPEC_HELP = "zenoh[:ENDPOINT], socketcan:CHANNEL, virtual:NAME or INTERFACE:CHANNEL"


class BusSpecError(ValueError):
    """A bus spec that names no bus vsbot can open."""


class BusOpenError(RuntimeError):
    """A well-formed bus spec whose bus could not be opened (missing device, unreachable endpoint)."""


@dataclass(frozen=True)
class BusSpec:
    interface: str
    channel: str | None
    endpoint: str | None = None

    def __str__(self) -> str:
        if self.interface == INTERFACE_NAME:
            return "zenoh" if self.endpoint is None else f"zenoh:{self.endpoint}"
        return f"{self.interface}:{self.channel}"


def parse_bus_spec(spec: str) -> BusSpec:
    """Parse a bus spec (table in the module docstring); :class:`BusSpecError` says what is wrong."""
    spec = (spec or "").strip()
    head, sep, rest = spec.partition(":")
    if head in ("zenoh", INTERFACE_NAME):
        if not sep:
            return BusSpec(INTERFACE_NAME, None)
        try:
            return BusSpec(INTERFACE_NAME, None, check_endpoint(rest))
        except ZenohEndpointError as error:
            raise BusSpecError(f"bus spec {spec!r}: {error}") from None
    if not head:
        raise BusSpecError(f"empty bus spec: use {SPEC_HELP}")
    if head not in can.interfaces.VALID_INTERFACES:
        known = ", ".join(sorted(i for i in can.interfaces.VALID_INTERFACES if i != INTERFACE_NAME))
        raise BusSpecError(f"unknown bus spec {spec!r}: use {SPEC_HELP} (python-can interfaces here: {known})")
    if not rest:
        raise BusSpecError(f"bus spec {spec!r} names no channel: write {head}:CHANNEL (e.g. socketcan:vcan0)")
    return BusSpec(head, rest)


def open_bus(spec: str = DEFAULT_BUS_SPEC, *, channel: str = DEFAULT_CAN_CHANNEL, **kwargs: Any) -> can.BusABC:
    """Open the bus named by ``spec``; ``channel`` names the zenoh CAN channel; ``kwargs`` go to python-can.

    Raises :class:`BusSpecError` for a spec that names no bus, :class:`BusOpenError` when the bus
    exists in principle but cannot be opened here; both with one line that says what to do.
    """
    parsed = parse_bus_spec(spec)
    try:
        if parsed.interface == INTERFACE_NAME:
            return can.Bus(interface=INTERFACE_NAME, channel=channel, endpoint=parsed.endpoint, **kwargs)
        return can.Bus(interface=parsed.interface, channel=parsed.channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as error:
        hint = ""
        if parsed.interface == "socketcan":
            hint = (
                f"; create it with 'ip link add dev {parsed.channel} type vcan && ip link set up {parsed.channel}'"
                " (needs the vcan kernel module)"
            )
        raise BusOpenError(f"cannot open bus {parsed}: {error}{hint}") from None
