"""The mission micro-service from the ground station's side: upload, download, clear, set current.

Sequences (MAVLink devguide, services/mission.md):

- upload: MISSION_COUNT -> answer each MISSION_REQUEST_INT (or legacy MISSION_REQUEST) with MISSION_ITEM_INT
  -> the vehicle's final MISSION_ACK. Seq 0 is the first real item (GENERIC personality) and carries
  ``current=1``, as QGroundControl's generic plugin sends it.
- download: MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT(seq) -> MISSION_ITEM_INT, for every
  seq, then our MISSION_ACK(ACCEPTED).
- clear: MISSION_CLEAR_ALL -> MISSION_ACK. Set current: MAV_CMD_DO_SET_MISSION_CURRENT, falling back to the
  MISSION_SET_CURRENT message (confirmed by MISSION_CURRENT) if the command is UNSUPPORTED.

Progress goes to an optional callback ``progress(done, total)``; this module prints nothing. Failures are
:class:`MissionTransferError` (a LinkError: exit code 1) naming the step, the vehicle's MISSION_ACK result
and its STATUSTEXT reason.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

from groundstation.connection import LinkError, VehicleLink, mavlink, short_enum_name
from groundstation.mission_files import Home, MissionItem

Progress = Callable[[int, int], None]

MISSION_TYPE_MISSION = mavlink.MAV_MISSION_TYPE_MISSION
# The vehicle drops a transfer after about 5 s of silence; resend a little before that.
ITEM_TIMEOUT_S = 1.5
RETRIES = 3


class MissionTransferError(LinkError):
    """A mission transfer the vehicle refused or abandoned; one line with its result and reason."""


def _reason(link: VehicleLink, first_text: int) -> str:
    texts = link.texts_since(first_text)
    return f": {'; '.join(texts)}" if texts else ""


def _to_us(link: VehicleLink, msg) -> bool:
    return msg.target_system in (0, link.source_system) and msg.target_component in (0, link.source_component)


def _is_mission(msg) -> bool:
    return getattr(msg, "mission_type", MISSION_TYPE_MISSION) == MISSION_TYPE_MISSION


def _ack_error(link: VehicleLink, what: str, ack, first_text: int) -> MissionTransferError:
    result = short_enum_name("MAV_MISSION_RESULT", ack.type)
    texts = link.texts_since(first_text)
    if not texts:
        link.drain(0.3)  # the reason may follow the ACK
    return MissionTransferError(f"vehicle refused the {what}: {result}{_reason(link, first_text)}")


def _item_message(link: VehicleLink, seq: int, item: MissionItem):
    x_int, y_int = item.wire_xy()
    return link.mav.mission_item_int_encode(
        link.target_system,
        link.vehicle_compid,
        seq,
        item.frame,
        item.command,
        1 if seq == 0 else 0,
        int(item.autocontinue),
        item.param1,
        item.param2,
        item.param3,
        item.param4,
        x_int,
        y_int,
        item.z,
        MISSION_TYPE_MISSION,
    )


def upload(link: VehicleLink, items: Sequence[MissionItem], progress: Progress | None = None) -> None:
    """Store ``items`` on the vehicle (replacing its mission); returns on the vehicle's MISSION_ACK(ACCEPTED)."""
    total = len(items)
    first_text = len(link.texts)
    count = link.mav.mission_count_encode(link.target_system, link.vehicle_compid, total, MISSION_TYPE_MISSION)
    link.send(count)
    if progress:
        progress(0, total)
    sent: set[int] = set()
    last_seq = -1
    tries = 0
    while True:
        msg = link.wait_for(
            ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
            ITEM_TIMEOUT_S,
            lambda m: _to_us(link, m) and _is_mission(m),
        )
        if msg is None:
            tries += 1
            if tries >= RETRIES:
                _cancel(link)
                where = "MISSION_COUNT" if last_seq < 0 else f"item {last_seq}"
                raise MissionTransferError(
                    f"mission upload stalled: no request from the vehicle after {where} "
                    f"for {RETRIES * ITEM_TIMEOUT_S:g} s ({len(sent)}/{total} items sent)"
                )
            # Nothing heard: our last message may have been lost, send it again.
            link.send(count if last_seq < 0 else _item_message(link, last_seq, items[last_seq]))
            continue
        tries = 0
        if msg.get_type() == "MISSION_ACK":
            if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                raise _ack_error(link, "mission upload", msg, first_text)
            if len(sent) < total:
                raise MissionTransferError(
                    f"vehicle accepted the mission after only {len(sent)} of {total} items: "
                    "it did not store them all; upload again"
                )
            if progress:
                progress(total, total)
            return
        seq = msg.seq
        if not 0 <= seq < total:
            _cancel(link)
            raise MissionTransferError(f"vehicle requested item {seq} of a {total}-item mission")
        link.send(_item_message(link, seq, items[seq]))
        sent.add(seq)
        last_seq = seq
        if progress:
            progress(len(sent), total)


def _cancel(link: VehicleLink) -> None:
    link.send(
        link.mav.mission_ack_encode(
            link.target_system, link.vehicle_compid, mavlink.MAV_MISSION_OPERATION_CANCELLED, MISSION_TYPE_MISSION
        )
    )


def _from_item(msg) -> MissionItem:
    if msg.get_type() == "MISSION_ITEM_INT":
        x_int, y_int = msg.x, msg.y
    else:  # legacy MISSION_ITEM: float x/y, already in degrees or metres
        probe = MissionItem(msg.command, msg.frame, x=msg.x, y=msg.y)
        x_int, y_int = probe.wire_xy()
    return MissionItem.from_wire(
        msg.command,
        msg.frame,
        (msg.param1, msg.param2, msg.param3, msg.param4),
        x_int,
        y_int,
        msg.z,
        bool(msg.autocontinue),
    )


def download(link: VehicleLink, progress: Progress | None = None) -> list[MissionItem]:
    """The vehicle's stored mission, seq 0 first."""
    first_text = len(link.texts)
    request_list = link.mav.mission_request_list_encode(link.target_system, link.vehicle_compid, MISSION_TYPE_MISSION)
    count_msg = None
    for _ in range(RETRIES):
        link.send(request_list)
        count_msg = link.wait_for(
            ["MISSION_COUNT", "MISSION_ACK"], ITEM_TIMEOUT_S, lambda m: _to_us(link, m) and _is_mission(m)
        )
        if count_msg is not None:
            break
    if count_msg is None:
        raise MissionTransferError(f"no MISSION_COUNT from the vehicle after {RETRIES} requests")
    if count_msg.get_type() == "MISSION_ACK":
        raise _ack_error(link, "mission download", count_msg, first_text)
    total = count_msg.count
    items: list[MissionItem] = []
    if progress:
        progress(0, total)
    for seq in range(total):
        request = link.mav.mission_request_int_encode(
            link.target_system, link.vehicle_compid, seq, MISSION_TYPE_MISSION
        )
        msg = None
        for _ in range(RETRIES):
            link.send(request)
            msg = link.wait_for(
                ["MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK"],
                ITEM_TIMEOUT_S,
                lambda m, seq=seq: (
                    _to_us(link, m) and _is_mission(m) and (m.get_type() == "MISSION_ACK" or m.seq == seq)
                ),
            )
            if msg is not None:
                break
        if msg is None:
            raise MissionTransferError(f"mission download stalled: no item {seq} of {total} after {RETRIES} requests")
        if msg.get_type() == "MISSION_ACK":
            raise _ack_error(link, f"mission download at item {seq}", msg, first_text)
        items.append(_from_item(msg))
        if progress:
            progress(seq + 1, total)
    link.send(
        link.mav.mission_ack_encode(
            link.target_system, link.vehicle_compid, mavlink.MAV_MISSION_ACCEPTED, MISSION_TYPE_MISSION
        )
    )
    return items


def clear(link: VehicleLink) -> None:
    """Delete the vehicle's mission (MISSION_CLEAR_ALL); returns on MISSION_ACK(ACCEPTED)."""
    first_text = len(link.texts)
    message = link.mav.mission_clear_all_encode(link.target_system, link.vehicle_compid, MISSION_TYPE_MISSION)
    for _ in range(RETRIES):
        link.send(message)
        ack = link.wait_for(["MISSION_ACK"], ITEM_TIMEOUT_S, lambda m: _to_us(link, m) and _is_mission(m))
        if ack is None:
            continue
        if ack.type != mavlink.MAV_MISSION_ACCEPTED:
            raise _ack_error(link, "mission clear", ack, first_text)
        return
    raise MissionTransferError(f"no MISSION_ACK for MISSION_CLEAR_ALL after {RETRIES} tries")


def set_current(link: VehicleLink, seq: int) -> None:
    """Make ``seq`` the current item (the one Mission mode drives to next)."""
    result = link.command(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, [seq])
    if result.accepted:
        return
    if result.result != mavlink.MAV_RESULT_UNSUPPORTED:
        reason = f": {result.reason}" if result.reason else ""
        raise MissionTransferError(f"vehicle refused to make item {seq} current: {result.result_name}{reason}")
    # The deprecated message, which MAVSDK still uses; the vehicle confirms with MISSION_CURRENT.
    message = link.mav.mission_set_current_encode(link.target_system, link.vehicle_compid, seq)
    for _ in range(RETRIES):
        link.send(message)
        if link.wait_for(["MISSION_CURRENT"], ITEM_TIMEOUT_S, lambda m: m.seq == seq) is not None:
            return
    raise MissionTransferError(f"vehicle did not report item {seq} as current (MISSION_CURRENT)")


def request_home(link: VehicleLink, timeout_s: float = 1.5) -> Home | None:
    """The vehicle's HOME_POSITION (asked for with MAV_CMD_REQUEST_MESSAGE), or None if it has none."""
    link.request_message(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    deadline = time.monotonic() + timeout_s
    msg = link.latest.get("HOME_POSITION") or link.wait_for(["HOME_POSITION"], deadline - time.monotonic())
    if msg is None:
        return None
    return Home(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1e3)
