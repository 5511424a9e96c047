"""groundstation.params_client.list_params against the vehicle's real link and service, over TCP on loopback,
when parameter values are lost: it asks for what is missing until the list is complete."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from firmware.common.mavlink.link import LinkConfig, MavlinkLink
from firmware.common.mavlink.param_store import ParamStore
from firmware.common.mavlink.service import MavlinkService
from groundstation.connection import VehicleLink
from groundstation.params_client import ParamTransferError, list_params
from protocol.params import params_for
from tests.fakes import FakeMissions, FakeVehicle
from tests.integration.mavlink_helpers import PollLoop

COUNT = len(params_for("wmr"))


class LossyLink(MavlinkLink):
    """Loses the first ``losses[i]`` PARAM_VALUEs of index i that it is asked to send; counts the requests."""

    def __init__(self, losses: dict[int, int]) -> None:
        super().__init__(LinkConfig(tcp_port=0, udp_targets=()))
        self.losses = dict(losses)
        self.reads: list[int] = []

    def send(self, msg: Any, link: str | None = None) -> bool:
        if not isinstance(msg, bytes) and msg.get_type() == "PARAM_VALUE" and self.losses.get(msg.param_index, 0):
            self.losses[msg.param_index] -= 1
            return True
        return super().send(msg, link)

    def receive(self, limit: int | None = None) -> list:
        got = super().receive(limit)
        self.reads += [rx.msg.param_index for rx in got if rx.msg.get_type() == "PARAM_REQUEST_READ"]
        return got


@pytest.fixture
def vehicle(request, tmp_path: Path) -> Iterator[tuple[LossyLink, str]]:
    link = LossyLink(request.param).start()
    service = MavlinkService(link, FakeVehicle(), ParamStore("wmr", tmp_path / "params.json"), FakeMissions())
    loop = PollLoop(service.poll)
    try:
        yield link, f"tcp:127.0.0.1:{link.tcp_address[1]}"
    finally:
        loop.stop()
        link.close()


@pytest.mark.parametrize(
    ("vehicle", "asked"),
    [
        ({3: 1, 11: 1, 12: 1}, {3, 11, 12}),  # lost in the stream; the last one arrives: asked for at once
        ({0: 1, COUNT - 1: 1}, {0, COUNT - 1}),  # the first and the last lost: asked for after a gap
        (dict.fromkeys(range(COUNT), 1) | {5: 3}, {5}),  # the first stream lost: a second list, then index 5
    ],
    indirect=["vehicle"],
    ids=["middle", "first and last", "a whole stream, one index thrice"],
)
def test_a_list_completes_whatever_was_lost(vehicle, asked: set[int]) -> None:
    link, url = vehicle
    with VehicleLink(url).open() as gcs:
        values = list_params(gcs, timeout_s=15.0)
    assert list(values) == [spec.name for spec in params_for("wmr")]
    assert set(link.reads) == asked  # asked for by index: exactly what was missing (some more than once)


@pytest.mark.parametrize("vehicle", [{7: 1000}], indirect=True, ids=["one never answered"])
def test_a_list_that_cannot_complete_says_how_far_it_got(vehicle) -> None:
    _, url = vehicle
    with VehicleLink(url).open() as gcs, pytest.raises(ParamTransferError, match=f"got {COUNT - 1} of {COUNT}"):
        list_params(gcs, timeout_s=3.0)
