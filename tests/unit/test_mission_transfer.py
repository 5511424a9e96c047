"""Mission micro-service state machine, fed real pymavlink messages (packed to bytes and parsed back)."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from firmware.common.core.mission import MissionItem, MissionItemError
from firmware.common.core.mission_transfer import REREQUEST_S, TIMEOUT_S, MissionTransfer, TransferOutput

NAN = float("nan")
VEHICLE = (1, 1)
MAVSDK, QGC, MAVPROXY = (245, 190), (255, 190), (255, 230)
VEHICLE_MAV = mavlink.MAVLink(None, srcSystem=VEHICLE[0], srcComponent=VEHICLE[1])  # packs what the shell sends


class Gcs:
    """A ground station's MAVLink endpoint: builds messages as the vehicle would receive them."""

    def __init__(self, address: tuple[int, int]) -> None:
        self.address = address
        self.mav = mavlink.MAVLink(None, srcSystem=address[0], srcComponent=address[1])
        self._parser = mavlink.MAVLink(None)

    def __getattr__(self, name: str):
        encode = getattr(self.mav, f"{name}_encode")

        def build(*args, **kwargs) -> mavlink.MAVLink_message:
            return self._parser.decode(bytearray(encode(*args, **kwargs).pack(self.mav)))

        return build


def mission(n: int, lat0: int = 473977420) -> list[MissionItem]:
    """n waypoints in frame 6 (MAVSDK's), current=1 on seq 0, NaN where MAVSDK sends NaN."""
    return [MissionItem(s, 6, 16, int(s == 0), 1, 0.0, NAN, 0.0, NAN, lat0 + 1000 * s, 85455940, 0.0) for s in range(n)]


def only(out: TransferOutput) -> tuple[mavlink.MAVLink_message, tuple[int, int]]:
    assert len(out.messages) == 1, out.messages
    return out.messages[0]


def assert_request(out: TransferOutput, seq: int, to: tuple[int, int], mission_type: int = 0) -> None:
    msg, address = only(out)
    assert msg.get_type() == "MISSION_REQUEST_INT"
    assert (msg.seq, msg.mission_type) == (seq, mission_type)
    assert address == to == (msg.target_system, msg.target_component)


def assert_ack(out: TransferOutput, result: int, to: tuple[int, int], mission_type: int = 0) -> None:
    msg, address = only(out)
    assert msg.get_type() == "MISSION_ACK"
    assert (msg.type, msg.mission_type) == (result, mission_type)
    assert address == to == (msg.target_system, msg.target_component)


def item_msg(gcs: Gcs, item: MissionItem) -> mavlink.MAVLink_message:
    """``item`` as a MISSION_ITEM_INT from ``gcs``, through bytes."""
    return gcs._parser.decode(bytearray(item.to_mavlink(gcs.mav, *VEHICLE).pack(gcs.mav)))


def do_upload(transfer: MissionTransfer, gcs: Gcs, items: list[MissionItem], now_s: float = 0.0) -> TransferOutput:
    out = transfer.handle(gcs.mission_count(*VEHICLE, len(items), 0), now_s)
    for item in items:
        assert_request(out, item.seq, gcs.address)
        assert out.stored is None  # nothing changes before the last item
        out = transfer.handle(item_msg(gcs, item), now_s)
    return out


@pytest.fixture
def transfer() -> MissionTransfer:
    return MissionTransfer(*VEHICLE, max_items=20)


# ---------------------------------------------------------------------------------------------- upload


@pytest.mark.parametrize("address", [MAVSDK, QGC, MAVPROXY])
def test_upload_requests_each_item_from_the_exact_sender_and_acks(transfer: MissionTransfer, address) -> None:
    items = mission(4)
    out = do_upload(transfer, Gcs(address), items)
    assert_ack(out, mavlink.MAV_MISSION_ACCEPTED, address)
    assert out.stored == tuple(items)
    assert transfer.stored == tuple(items)
    assert not transfer.busy


def test_upload_with_legacy_mission_items_is_accepted_and_converted(transfer: MissionTransfer) -> None:
    gcs = Gcs(QGC)
    out = transfer.handle(gcs.mission_count(*VEHICLE, 2, 0), 0.0)
    out = transfer.handle(gcs.mission_item(*VEHICLE, 0, 1, 16, 1, 1, 0.0, 0.3, 0.0, 0.0, 2.5, -1.25, 0.0), 0.1)
    assert_request(out, 1, QGC)
    out = transfer.handle(gcs.mission_item(*VEHICLE, 1, 2, 178, 0, 1, 1.0, 0.2, -1.0, 0.0, 0.0, 0.0, 0.0), 0.2)
    assert_ack(out, mavlink.MAV_MISSION_ACCEPTED, QGC)
    assert out.stored is not None
    assert (out.stored[0].x, out.stored[0].y) == (25000, -12500)
    assert out.stored[1].command == 178


def test_count_zero_clears_at_once(transfer: MissionTransfer) -> None:
    do_upload(transfer, Gcs(MAVSDK), mission(3))
    out = transfer.handle(Gcs(QGC).mission_count(*VEHICLE, 0, 0), 1.0)
    assert_ack(out, mavlink.MAV_MISSION_ACCEPTED, QGC)
    assert out.stored == () and transfer.stored == ()


def test_clear_all_clears_and_acks(transfer: MissionTransfer) -> None:
    do_upload(transfer, Gcs(MAVSDK), mission(3))
    out = transfer.handle(Gcs(MAVPROXY).mission_clear_all(*VEHICLE, 0), 1.0)
    assert_ack(out, mavlink.MAV_MISSION_ACCEPTED, MAVPROXY)
    assert out.stored == ()


def test_too_many_items_is_no_space_and_keeps_the_mission(transfer: MissionTransfer) -> None:
    old = mission(3)
    do_upload(transfer, Gcs(MAVSDK), old)
    out = transfer.handle(Gcs(MAVSDK).mission_count(*VEHICLE, 21, 0), 1.0)
    assert_ack(out, mavlink.MAV_MISSION_NO_SPACE, MAVSDK)
    assert out.stored is None and transfer.stored == tuple(old)
    assert "20" in out.texts[0][1] and not transfer.busy


def test_out_of_order_or_repeated_items_make_it_ask_for_the_expected_one(transfer: MissionTransfer) -> None:
    gcs, items = Gcs(MAVPROXY), mission(3)
    transfer.handle(gcs.mission_count(*VEHICLE, 3, 0), 0.0)
    assert_request(transfer.handle(item_msg(gcs, items[1]), 0.1), 0, MAVPROXY)  # ahead
    assert_request(transfer.handle(item_msg(gcs, items[0]), 0.2), 1, MAVPROXY)
    assert_request(transfer.handle(item_msg(gcs, items[0]), 0.3), 1, MAVPROXY)  # repeated
    assert_request(transfer.handle(item_msg(gcs, items[2]), 0.4), 1, MAVPROXY)  # ahead
    assert_request(transfer.handle(item_msg(gcs, items[1]), 0.5), 2, MAVPROXY)
    out = transfer.handle(item_msg(gcs, items[2]), 0.6)
    assert_ack(out, mavlink.MAV_MISSION_ACCEPTED, MAVPROXY)
    assert out.stored == tuple(items)


def test_a_second_gcs_is_denied_while_the_first_continues(transfer: MissionTransfer) -> None:
    first, second, items = Gcs(MAVSDK), Gcs(QGC), mission(2)
    transfer.handle(first.mission_count(*VEHICLE, 2, 0), 0.0)
    out = transfer.handle(second.mission_count(*VEHICLE, 5, 0), 0.1)
    assert_ack(out, mavlink.MAV_MISSION_DENIED, QGC)
    assert out.texts
    assert_ack(transfer.handle(second.mission_clear_all(*VEHICLE, 0), 0.1), mavlink.MAV_MISSION_DENIED, QGC)
    assert_ack(transfer.handle(second.mission_request_list(*VEHICLE, 0), 0.1), mavlink.MAV_MISSION_DENIED, QGC)
    assert transfer.handle(item_msg(second, items[0]), 0.15).messages == []  # not its transfer
    assert_request(transfer.handle(item_msg(first, items[0]), 0.2), 1, MAVSDK)
    out = transfer.handle(item_msg(first, items[1]), 0.3)
    assert_ack(out, mavlink.MAV_MISSION_ACCEPTED, MAVSDK)
    assert out.stored == tuple(items)


def test_the_same_gcs_sending_a_new_count_starts_over(transfer: MissionTransfer) -> None:
    gcs, items = Gcs(QGC), mission(2)
    transfer.handle(gcs.mission_count(*VEHICLE, 5, 0), 0.0)
    transfer.handle(item_msg(gcs, mission(5)[0]), 0.1)
    out = do_upload(transfer, gcs, items, 0.2)
    assert out.stored == tuple(items)


@pytest.mark.parametrize("mission_type", [1, 2])
def test_fence_and_rally_are_unsupported_with_their_type(transfer: MissionTransfer, mission_type: int) -> None:
    gcs = Gcs(QGC)
    out = transfer.handle(gcs.mission_count(*VEHICLE, 3, mission_type), 0.0)
    assert_ack(out, mavlink.MAV_MISSION_UNSUPPORTED, QGC, mission_type)
    out = transfer.handle(gcs.mission_request_list(*VEHICLE, mission_type), 0.0)
    assert_ack(out, mavlink.MAV_MISSION_UNSUPPORTED, QGC, mission_type)
    out = transfer.handle(gcs.mission_clear_all(*VEHICLE, mission_type), 0.0)
    assert_ack(out, mavlink.MAV_MISSION_UNSUPPORTED, QGC, mission_type)
    assert not transfer.busy


def test_messages_for_another_system_or_component_are_ignored(transfer: MissionTransfer) -> None:
    gcs = Gcs(QGC)
    assert transfer.handle(gcs.mission_count(2, 1, 3, 0), 0.0) == TransferOutput([], None, [])
    assert transfer.handle(gcs.mission_request_list(1, 100, 0), 0.0).messages == []
    assert not transfer.busy
    assert_request(transfer.handle(gcs.mission_count(0, 0, 3, 0), 0.0), 0, QGC)  # broadcast is for us


def test_the_last_item_again_after_the_ack_gets_the_ack_again(transfer: MissionTransfer) -> None:
    gcs, items = Gcs(MAVSDK), mission(2)
    do_upload(transfer, gcs, items)
    out = transfer.handle(item_msg(gcs, items[1]), 0.5)
    assert_ack(out, mavlink.MAV_MISSION_ACCEPTED, MAVSDK)
    assert out.stored is None


# ---------------------------------------------------------------------------------------------- errors


@pytest.mark.parametrize(
    ("bad", "result"),
    [
        (dict(frame=4), mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
        (dict(command=21), mavlink.MAV_MISSION_UNSUPPORTED),
        (dict(param1=-1.0), mavlink.MAV_MISSION_INVALID_PARAM1),
        (dict(param2=-1.0), mavlink.MAV_MISSION_INVALID_PARAM2),
        (dict(x=int(95e7)), mavlink.MAV_MISSION_INVALID_PARAM5_X),
        (dict(y=int(-181e7)), mavlink.MAV_MISSION_INVALID_PARAM6_Y),
        (dict(z=NAN), mavlink.MAV_MISSION_INVALID_PARAM7),
    ],
)
def test_an_invalid_item_is_acked_with_its_result_and_a_text_naming_it(transfer, bad, result) -> None:
    old = mission(2, lat0=480000000)
    do_upload(transfer, Gcs(MAVSDK), old)
    gcs, items = Gcs(QGC), mission(4)
    items[2] = MissionItem(**{**items[2].__dict__, **bad})
    out = do_upload(transfer, gcs, items[:3])  # the error comes at item 2
    assert_ack(out, result, QGC)
    assert out.stored is None and transfer.stored == tuple(old)
    severity, text = out.texts[0]
    assert severity <= mavlink.MAV_SEVERITY_WARNING and "item 2" in text
    assert not transfer.busy


def interrupt(transfer: MissionTransfer, gcs: Gcs, how: str, seq: int, now_s: float) -> TransferOutput:
    """End an upload waiting for item ``seq``: silence, a GCS cancel, or an item the vehicle refuses."""
    if how == "timeout":
        return transfer.poll(now_s + TIMEOUT_S)
    if how == "cancel":
        return transfer.handle(gcs.mission_ack(*VEHICLE, mavlink.MAV_MISSION_OPERATION_CANCELLED, 0), now_s)
    bad = MissionItem(seq, 4, 16)  # unsupported frame
    return transfer.handle(item_msg(gcs, bad), now_s)


@pytest.mark.parametrize("how", ["timeout", "cancel", "invalid"])
def test_an_upload_interrupted_at_any_item_leaves_the_old_mission(transfer: MissionTransfer, how: str) -> None:
    old, new = mission(3, lat0=480000000), mission(6)
    do_upload(transfer, Gcs(MAVSDK), old)
    gcs = Gcs(QGC)
    for k in range(len(new)):
        now_s = 10.0 * (k + 1)
        out = transfer.handle(gcs.mission_count(*VEHICLE, len(new), 0), now_s)
        for item in new[:k]:
            out = transfer.handle(item_msg(gcs, item), now_s)
            assert out.stored is None
        assert_request(out, k, QGC)
        out = interrupt(transfer, gcs, how, k, now_s)
        assert out.stored is None
        assert transfer.stored == tuple(old), (how, k)
        assert not transfer.busy
        if how != "cancel":
            assert out.texts and all("\n" not in text for _, text in out.texts)
    # A download afterwards still gives the old mission.
    assert download(transfer, gcs) == old


def test_re_requests_until_the_timeout_then_drops_to_idle(transfer: MissionTransfer) -> None:
    gcs, items = Gcs(MAVPROXY), mission(2)
    transfer.handle(gcs.mission_count(*VEHICLE, 2, 0), 0.0)
    assert transfer.poll(REREQUEST_S - 0.01).messages == []
    assert_request(transfer.poll(REREQUEST_S), 0, MAVPROXY)
    assert transfer.poll(REREQUEST_S + 0.5).messages == []  # not again right away
    assert_request(transfer.poll(2 * REREQUEST_S), 0, MAVPROXY)
    assert_request(transfer.handle(item_msg(gcs, items[0]), 3.0), 1, MAVPROXY)  # the item resets the timeout
    assert_request(transfer.poll(3.0 + REREQUEST_S), 1, MAVPROXY)
    out = transfer.poll(3.0 + TIMEOUT_S)
    assert out.messages == [] and "timed out" in out.texts[0][1]
    assert not transfer.busy and transfer.stored == ()
    assert transfer.handle(item_msg(gcs, items[1]), 9.0).messages == []  # late item: ignored


def test_a_stale_transfer_does_not_block_another_gcs(transfer: MissionTransfer) -> None:
    transfer.handle(Gcs(MAVSDK).mission_count(*VEHICLE, 2, 0), 0.0)
    out = do_upload(transfer, Gcs(QGC), mission(1), TIMEOUT_S + 0.1)  # poll was never called
    assert out.stored == tuple(mission(1))


# ---------------------------------------------------------------------------------------------- download


def download(transfer: MissionTransfer, gcs: Gcs, now_s: float = 100.0, legacy: bool = False) -> list[MissionItem]:
    msg, address = only(transfer.handle(gcs.mission_request_list(*VEHICLE, 0), now_s))
    assert msg.get_type() == "MISSION_COUNT" and address == gcs.address
    assert (msg.target_system, msg.target_component, msg.mission_type) == (*gcs.address, 0)
    items = []
    for seq in range(msg.count):
        request = gcs.mission_request if legacy else gcs.mission_request_int
        item, address = only(transfer.handle(request(*VEHICLE, seq, 0), now_s))
        assert item.get_type() == "MISSION_ITEM_INT" and address == gcs.address
        assert (item.target_system, item.target_component) == gcs.address
        items.append(MissionItem.from_mavlink(gcs._parser.decode(bytearray(item.pack(VEHICLE_MAV)))))
    assert transfer.handle(gcs.mission_ack(*VEHICLE, mavlink.MAV_MISSION_ACCEPTED, 0), now_s).messages == []
    return items


@pytest.mark.parametrize("legacy", [False, True])
def test_download_returns_exactly_the_uploaded_items(transfer: MissionTransfer, legacy: bool) -> None:
    items = [
        MissionItem(0, 6, 16, 1, 1, 2.0, NAN, NAN, NAN, 473977420, 85455940, 5.0),
        MissionItem(1, 2, 178, 0, 1, 1.0, 0.25, -1.0, NAN, 0, 0, NAN),
        MissionItem(2, 3, 16, 0, 1, 0.0, 0.5, 0.0, 0.0, 473978420, 85456940, 0.0),
        MissionItem(3, 2, 2000, 0, 1, 0.0, 1.0, 0.0, NAN, 0, 0, 0.0),  # stored although skipped when run
        MissionItem(4, 1, 16, 0, 0, NAN, NAN, NAN, NAN, 25000, -12500, 0.0),
        MissionItem(5, 2, 93, 0, 1, 3.0, -1.0, -1.0, -1.0, 0, 0, 0.0),
        MissionItem(6, 2, 20, 0, 1, 0.0, 0.0, 0.0, 0.0, 0, 0, 0.0),
    ]
    do_upload(transfer, Gcs(MAVSDK), items)
    got = download(transfer, Gcs(QGC), legacy=legacy)
    assert got == items
    assert [math.isnan(i.param2) for i in got] == [math.isnan(i.param2) for i in items]


def test_download_of_an_empty_mission_is_a_zero_count(transfer: MissionTransfer) -> None:
    assert download(transfer, Gcs(MAVSDK)) == []
    assert not transfer.busy


def test_requests_outside_the_mission_are_invalid_sequence(transfer: MissionTransfer) -> None:
    do_upload(transfer, Gcs(MAVSDK), mission(2))
    gcs = Gcs(QGC)
    transfer.handle(gcs.mission_request_list(*VEHICLE, 0), 1.0)
    assert_ack(transfer.handle(gcs.mission_request_int(*VEHICLE, 2, 0), 1.0), mavlink.MAV_MISSION_INVALID_SEQUENCE, QGC)
    assert_ack(transfer.handle(gcs.mission_request(*VEHICLE, 7, 0), 1.0), mavlink.MAV_MISSION_INVALID_SEQUENCE, QGC)


def test_the_gcs_ack_ends_a_download_and_frees_the_service(transfer: MissionTransfer) -> None:
    do_upload(transfer, Gcs(MAVSDK), mission(2))
    reader, writer = Gcs(QGC), Gcs(MAVPROXY)
    transfer.handle(reader.mission_request_list(*VEHICLE, 0), 1.0)
    assert transfer.busy
    assert_ack(transfer.handle(writer.mission_count(*VEHICLE, 1, 0), 1.1), mavlink.MAV_MISSION_DENIED, MAVPROXY)
    transfer.handle(reader.mission_ack(*VEHICLE, mavlink.MAV_MISSION_ACCEPTED, 0), 1.2)
    assert not transfer.busy
    assert do_upload(transfer, writer, mission(1), 1.3).stored == tuple(mission(1))


def test_an_abandoned_download_times_out(transfer: MissionTransfer) -> None:
    do_upload(transfer, Gcs(MAVSDK), mission(2))
    transfer.handle(Gcs(QGC).mission_request_list(*VEHICLE, 0), 1.0)
    assert transfer.poll(1.0 + TIMEOUT_S - 0.01).messages == []
    assert transfer.busy
    out = transfer.poll(1.0 + TIMEOUT_S)
    assert out == TransferOutput([], None, [])  # nothing to say: a download changes nothing
    assert not transfer.busy


def test_the_vehicle_s_own_check_refuses_an_item_with_its_result_and_keeps_the_old_mission() -> None:
    def beyond_limit(item: MissionItem) -> None:
        if item.x > 480_000_000:
            raise MissionItemError(mavlink.MAV_MISSION_INVALID_PARAM5_X, f"item {item.seq}: beyond NAV_MAX_DIST")

    transfer = MissionTransfer(*VEHICLE, max_items=20, check_item=beyond_limit)
    old = mission(2)
    assert_ack(do_upload(transfer, Gcs(MAVSDK), old), mavlink.MAV_MISSION_ACCEPTED, MAVSDK)
    far = mission(3, lat0=479999000)  # item 1 is at 480000000: within; item 2 beyond
    out = do_upload(transfer, Gcs(QGC), far)
    assert_ack(out, mavlink.MAV_MISSION_INVALID_PARAM5_X, QGC)
    assert out.stored is None and transfer.stored == tuple(old)
    assert "item 2" in out.texts[0][1] and not transfer.busy
