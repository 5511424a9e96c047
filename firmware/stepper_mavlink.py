"""The stepper firmware with its MAVLink link: CAN node, vehicle, services and links composed.

As firmware.wmr_mavlink for the wmr: :class:`firmware.stepper_vehicle.StepperVehicle` sits between the CAN
node and the MAVLink services, which run at tick boundaries (``run_firmware``'s ``between_ticks``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from firmware.core.mission_transfer import MissionTransfer
from firmware.mavlink.link import LinkConfig, MavlinkLink
from firmware.mavlink.param_store import ParamStore
from firmware.mavlink.service import MavlinkService
from firmware.stepper_node import StepperFirmwareNode
from firmware.stepper_vehicle import StepperVehicle
from firmware.wmr_mavlink import MAX_MISSION_ITEMS


@dataclass
class StepperMavlinkFirmware:
    node: StepperFirmwareNode
    vehicle: StepperVehicle
    link: MavlinkLink
    service: MavlinkService
    params: ParamStore

    def between_ticks(self, now_s: float) -> None:
        self.service.poll(now_s)

    def close(self) -> None:
        self.link.close()


def build(link_config: LinkConfig, *, params_path: Path | None, tlog=None) -> StepperMavlinkFirmware:
    """Compose and start the link (LinkError when a port is taken; ParamFileError for a bad file)."""
    params = ParamStore("stepper", params_path)
    node = StepperFirmwareNode()
    vehicle = StepperVehicle(node)
    link = MavlinkLink(link_config, tlog=tlog).start()
    missions = MissionTransfer(link_config.sysid, link_config.compid, max_items=MAX_MISSION_ITEMS)
    service = MavlinkService(link, vehicle, params, missions, sysid=link_config.sysid, compid=link_config.compid)
    service.poll(time.monotonic())
    return StepperMavlinkFirmware(node, vehicle, link, service, params)
