"""Plant and firmware of the wmr in lockstep in one process, exchanging CAN frames over a python-can bus.

The two nodes take turns on a real python-can bus (python-can's ``virtual`` by default): the plant sends
the tick's sensor frames, the firmware answers each PLANT_TICK with its command, the plant takes it and
steps. No node reads the other's state; only frames cross. A third bus instance taps every frame, so a
run can be compared frame by frame with another (determinism) or written as a CAN log.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import can

from firmware.wmr_node import WmrFirmwareNode
from plant_sim.wmr_plant import WmrPlant
from protocol.bus import open_bus

_channel_ids = itertools.count()


@dataclass
class LockstepResult:
    ticks: int
    frames: list[tuple[int, bytes]] = field(default_factory=list)  # (arbitration id, data), in bus order
    missed_commands: int = 0


def run_lockstep(
    plant: WmrPlant,
    firmware: WmrFirmwareNode,
    ticks: int,
    *,
    bus_spec: str | None = None,
    tap: bool = True,
) -> LockstepResult:
    """Run ``ticks`` control periods; the plant and firmware keep their own records (truth, telemetry)."""
    spec = bus_spec or f"virtual:vsbot-lockstep-{next(_channel_ids)}"
    plant_bus = open_bus(spec, receive_own_messages=False)
    firmware_bus = open_bus(spec, receive_own_messages=False)
    tap_bus = open_bus(spec) if tap else None
    result = LockstepResult(ticks)
    try:
        firmware_bus.send(firmware.heartbeat())
        for _ in range(ticks):
            for message in plant.sensor_frames():
                plant_bus.send(message)
            _drain(firmware_bus, firmware)
            answered = False
            while (message := plant_bus.recv(0)) is not None:
                if plant.is_command(message):
                    answered |= plant.take_command(message)
            result.missed_commands += not answered
            plant.advance()
        if tap_bus is not None:
            while (message := tap_bus.recv(0)) is not None:
                result.frames.append((message.arbitration_id, bytes(message.data)))
    finally:
        for bus in (plant_bus, firmware_bus, tap_bus):
            if bus is not None:
                bus.shutdown()
    return result


def _drain(bus: can.BusABC, firmware: WmrFirmwareNode) -> None:
    while (message := bus.recv(0)) is not None:
        for answer in firmware.handle(message):
            bus.send(answer)
