"""The MAVLink mission micro-service, vehicle side, as a state machine with time passed in (no I/O, no clock).

Upload (devguide ``services/mission.md``): GCS MISSION_COUNT -> vehicle MISSION_REQUEST_INT(0..n-1), each
answered by a MISSION_ITEM_INT (or a legacy MISSION_ITEM, converted) -> vehicle MISSION_ACK(ACCEPTED).
Download: GCS MISSION_REQUEST_LIST -> vehicle MISSION_COUNT -> GCS MISSION_REQUEST_INT(seq) (or the legacy
MISSION_REQUEST) -> vehicle MISSION_ITEM_INT -> ... -> GCS MISSION_ACK.

Rules this follows:

- every reply goes to the exact sysid/compid of the GCS that started the transfer and echoes mission_type;
- an upload is atomic: the stored mission changes only when the final ACK ACCEPTED goes out. A timeout, a
  MISSION_ACK from the GCS (cancel), an invalid item or too many items leave it exactly as it was;
- an item out of order makes the vehicle ask again for the one it expects;
- while a transfer runs, a second GCS starting one gets MISSION_ACK DENIED (the first one continues);
- count 0 (and MISSION_CLEAR_ALL) clears: ACK ACCEPTED at once;
- fence and rally plans (mission_type 1, 2) are not implemented: MISSION_ACK UNSUPPORTED with that type;
- messages addressed to another system or component (target not own and not 0) are ignored.

The caller (the MAVLink shell) sends the returned messages; this class never sends anything itself.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar, NamedTuple

from pymavlink.dialects.v20 import common as mavlink

from firmware.common.core.mission import MissionItem, MissionItemError, validate_item

# Ask again for the expected item after this long without it: after MAVSDK's own 0.5 s resend (so the two do
# not double up), before QGC gives up waiting on the vehicle (1.5 s), and the only retry MAVProxy gets (it
# never resends by itself; it abandons after 10 s).
REREQUEST_S = 1.0
# Drop a transfer after this long without a message from its GCS (devguide: "about 5 s"); MAVSDK has given up
# after 2.5 s by then, so a stale transfer never blocks a new one for long.
TIMEOUT_S = 5.0
DEFAULT_MAX_ITEMS = 500

Address = tuple[int, int]  # (sysid, compid)


class TransferOutput(NamedTuple):
    """What one input produced.

    ``messages``: (pymavlink message, (target sysid, target compid)) to send, in order. ``stored``: the new
    mission to hand to the vehicle (after an accepted upload or a clear), None when unchanged. ``texts``:
    (MAV_SEVERITY, text) STATUSTEXTs saying why something was refused.
    """

    messages: list[tuple[mavlink.MAVLink_message, Address]]
    stored: tuple[MissionItem, ...] | None
    texts: list[tuple[int, str]]


@dataclass
class _Out:
    """A :class:`TransferOutput` being built by the handlers."""

    messages: list[tuple[mavlink.MAVLink_message, Address]] = field(default_factory=list)
    stored: tuple[MissionItem, ...] | None = None
    texts: list[tuple[int, str]] = field(default_factory=list)

    def done(self) -> TransferOutput:
        return TransferOutput(self.messages, self.stored, self.texts)


class _State(enum.Enum):
    IDLE = "idle"
    RECEIVING = "receiving"  # an upload from ``partner``
    SENDING = "sending"  # a download to ``partner``


class MissionTransfer:
    """Vehicle side of mission upload/download/clear for system ``sysid``, component ``compid``.

    ``max_items``: the most items a mission may have (MISSION_COUNT above it -> MAV_MISSION_NO_SPACE).
    ``check_item``: the vehicle's own check of an item (e.g. its distance from home), raising
    MissionItemError with the MAV_MISSION_RESULT for the ACK; it runs after :func:`validate_item`.
    ``handle(msg, now_s)`` for each received mission message, ``poll(now_s)`` regularly (every tick will do)
    for re-requests and the timeout; ``now_s`` is the caller's clock [s], non-decreasing.
    """

    def __init__(
        self,
        sysid: int,
        compid: int,
        max_items: int = DEFAULT_MAX_ITEMS,
        check_item: Callable[[MissionItem], None] | None = None,
    ) -> None:
        self.sysid, self.compid, self.max_items = sysid, compid, max_items
        self._check_item = check_item
        self._mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._stored: tuple[MissionItem, ...] = ()
        self._state = _State.IDLE
        self._partner: Address = (0, 0)
        self._count = 0
        self._received: list[MissionItem] = []
        self._heard_s = 0.0  # last message from the partner
        self._requested_s = 0.0  # last MISSION_REQUEST_INT sent
        # The upload accepted last: a GCS that missed the final ACK resends the last item and gets the ACK again.
        self._accepted: tuple[Address, int, float] | None = None

    @property
    def stored(self) -> tuple[MissionItem, ...]:
        """The mission stored now (what a download returns)."""
        return self._stored

    @property
    def busy(self) -> bool:
        return self._state is not _State.IDLE

    # ------------------------------------------------------------------------------------------ entry points

    def handle(self, msg: mavlink.MAVLink_message, now_s: float) -> TransferOutput:
        """React to one received message (others than the mission messages are ignored)."""
        out = _Out()
        handler = self._HANDLERS.get(msg.get_type())
        if handler is not None and self._for_me(msg):
            handler(self, msg, (msg.get_srcSystem(), msg.get_srcComponent()), now_s, out)
        return out.done()

    def poll(self, now_s: float) -> TransferOutput:
        """Re-request a missing item or time the transfer out."""
        out = _Out()
        if self._state is _State.IDLE:
            return out.done()
        if now_s - self._heard_s >= TIMEOUT_S:
            if self._state is _State.RECEIVING:
                out.texts.append(
                    (
                        mavlink.MAV_SEVERITY_WARNING,
                        f"Mission upload from {self._partner[0]}/{self._partner[1]} timed out at item "
                        f"{len(self._received)} of {self._count}: kept the previous mission",
                    )
                )
            self._idle()
        elif self._state is _State.RECEIVING and now_s - self._requested_s >= REREQUEST_S:
            self._request_next(now_s, out)
        return out.done()

    # ------------------------------------------------------------------------------------------ helpers

    def _for_me(self, msg: mavlink.MAVLink_message) -> bool:
        system, component = getattr(msg, "target_system", 0), getattr(msg, "target_component", 0)
        return system in (0, self.sysid) and component in (0, self.compid)

    def _idle(self) -> None:
        self._state, self._received, self._count = _State.IDLE, [], 0

    def _send(self, out: _Out, msg: mavlink.MAVLink_message, to: Address) -> None:
        out.messages.append((msg, to))

    def _ack(self, out: _Out, to: Address, result: int, mission_type: int = 0) -> None:
        self._send(out, self._mav.mission_ack_encode(to[0], to[1], result, mission_type), to)

    def _busy_with_other(self, sender: Address, now_s: float) -> bool:
        return self._state is not _State.IDLE and sender != self._partner and now_s - self._heard_s < TIMEOUT_S

    def _request_next(self, now_s: float, out: _Out) -> None:
        seq = len(self._received)
        msg = self._mav.mission_request_int_encode(self._partner[0], self._partner[1], seq, 0)
        self._send(out, msg, self._partner)
        self._requested_s = now_s

    def _unsupported_type(self, out: _Out, sender: Address, mission_type: int) -> bool:
        """ACK UNSUPPORTED for fence/rally (or any type but the mission); True if it did."""
        if mission_type == mavlink.MAV_MISSION_TYPE_MISSION:
            return False
        self._ack(out, sender, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
        return True

    # ------------------------------------------------------------------------------------------ upload

    def _on_count(self, msg: mavlink.MAVLink_message, sender: Address, now_s: float, out: _Out) -> None:
        mission_type = int(msg.mission_type)
        if self._unsupported_type(out, sender, mission_type):
            out.texts.append(
                (mavlink.MAV_SEVERITY_WARNING, f"Mission type {mission_type} (fence/rally) is not supported")
            )
            return
        if self._busy_with_other(sender, now_s):
            self._ack(out, sender, mavlink.MAV_MISSION_DENIED, mission_type)
            out.texts.append(
                (
                    mavlink.MAV_SEVERITY_WARNING,
                    f"Mission transfer with {self._partner[0]}/{self._partner[1]} "
                    "in progress: upload denied, try again when it ends",
                )
            )
            return
        count = int(msg.count)
        self._idle()  # a new count from the same GCS starts over
        self._accepted = None
        if count > self.max_items:
            self._ack(out, sender, mavlink.MAV_MISSION_NO_SPACE, mission_type)
            out.texts.append(
                (
                    mavlink.MAV_SEVERITY_WARNING,
                    f"Mission of {count} items is too long: this vehicle stores {self.max_items} at most",
                )
            )
            return
        if count == 0:
            self._replace((), out)
            self._ack(out, sender, mavlink.MAV_MISSION_ACCEPTED, mission_type)
            return
        self._state, self._partner, self._count, self._heard_s = _State.RECEIVING, sender, count, now_s
        self._request_next(now_s, out)

    def _on_item(self, msg: mavlink.MAVLink_message, sender: Address, now_s: float, out: _Out) -> None:
        if self._state is not _State.RECEIVING or sender != self._partner:
            self._reack_last(msg, sender, now_s, out)
            return
        self._heard_s = now_s
        if int(msg.seq) != len(self._received):
            self._request_next(now_s, out)  # out of order or a duplicate: ask for the one expected
            return
        try:
            item = MissionItem.from_mavlink(msg)
            validate_item(item, self.max_items)
            if self._check_item is not None:
                self._check_item(item)
        except MissionItemError as err:
            self._ack(out, sender, err.result, int(getattr(msg, "mission_type", 0)))
            out.texts.append((mavlink.MAV_SEVERITY_ERROR, f"Mission rejected: {err.reason}"))
            self._idle()
            return
        self._received.append(item)
        if len(self._received) < self._count:
            self._request_next(now_s, out)
            return
        self._replace(tuple(self._received), out)
        self._ack(out, sender, mavlink.MAV_MISSION_ACCEPTED, 0)
        self._accepted = (sender, self._count, now_s)
        self._idle()

    def _reack_last(self, msg: mavlink.MAVLink_message, sender: Address, now_s: float, out: _Out) -> None:
        """The last item again after the final ACK: the GCS missed the ACK, send it again (nothing changes)."""
        if self._state is not _State.IDLE or self._accepted is None:
            return
        partner, count, at_s = self._accepted
        if sender == partner and int(msg.seq) == count - 1 and now_s - at_s < TIMEOUT_S:
            self._ack(out, sender, mavlink.MAV_MISSION_ACCEPTED, 0)

    def _replace(self, items: tuple[MissionItem, ...], out: _Out) -> None:
        self._stored = items
        out.stored = items

    # ------------------------------------------------------------------------------------------ download

    def _on_request_list(self, msg: mavlink.MAVLink_message, sender: Address, now_s: float, out: _Out) -> None:
        mission_type = int(msg.mission_type)
        if self._unsupported_type(out, sender, mission_type):
            return
        if self._busy_with_other(sender, now_s):
            self._ack(out, sender, mavlink.MAV_MISSION_DENIED, mission_type)
            return
        self._idle()  # the same GCS asking for the list has abandoned any upload of its own
        self._send(out, self._mav.mission_count_encode(sender[0], sender[1], len(self._stored), 0), sender)
        if self._stored:
            self._state, self._partner, self._heard_s = _State.SENDING, sender, now_s

    def _on_request(self, msg: mavlink.MAVLink_message, sender: Address, now_s: float, out: _Out) -> None:
        mission_type = int(getattr(msg, "mission_type", 0))
        if self._unsupported_type(out, sender, mission_type):
            return
        if self._state is _State.SENDING and sender == self._partner:
            self._heard_s = now_s
        seq = int(msg.seq)
        if not 0 <= seq < len(self._stored):
            self._ack(out, sender, mavlink.MAV_MISSION_INVALID_SEQUENCE, mission_type)
            return
        # Answered from the stored mission whoever asks: a download never changes anything.
        self._send(out, self._stored[seq].to_mavlink(self._mav, sender[0], sender[1]), sender)

    # ------------------------------------------------------------------------------------------ ack, clear

    def _on_ack(self, msg: mavlink.MAVLink_message, sender: Address, now_s: float, out: _Out) -> None:
        if self._state is not _State.IDLE and sender == self._partner:
            if self._state is _State.RECEIVING:
                out.texts.append(
                    (
                        mavlink.MAV_SEVERITY_INFO,
                        f"Mission upload cancelled by {sender[0]}/{sender[1]}: kept the previous mission",
                    )
                )
            self._idle()  # a download ends with the GCS's ACK; an upload is cancelled by it

    def _on_clear_all(self, msg: mavlink.MAVLink_message, sender: Address, now_s: float, out: _Out) -> None:
        mission_type = int(msg.mission_type)
        if mission_type not in (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_ALL):
            self._ack(out, sender, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        if self._busy_with_other(sender, now_s):
            self._ack(out, sender, mavlink.MAV_MISSION_DENIED, mission_type)
            return
        self._idle()
        self._replace((), out)
        self._ack(out, sender, mavlink.MAV_MISSION_ACCEPTED, mission_type)

    _HANDLERS: ClassVar[dict] = {
        "MISSION_COUNT": _on_count,
        "MISSION_ITEM_INT": _on_item,
        "MISSION_ITEM": _on_item,
        "MISSION_REQUEST_LIST": _on_request_list,
        "MISSION_REQUEST_INT": _on_request,
        "MISSION_REQUEST": _on_request,
        "MISSION_ACK": _on_ack,
        "MISSION_CLEAR_ALL": _on_clear_all,
    }
