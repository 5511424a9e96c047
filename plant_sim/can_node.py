"""What every plant's CAN node does alike: its nodes' heartbeats, and the checks a command frame passes.

The motor driver takes a command only if it decodes (DLC, E2E CRC, ranges) and answers the tick in force
(E2E counter = tick mod 16, DESIGN.md "Time"); a frame that fails to decode is counted in ``bad_commands``
and raises the driver's CmdE2E fault, a stale one is counted in ``stale_commands`` and ignored.
"""

from __future__ import annotations

import can

from protocol.codec import Codec, DecodedFrame, FrameEncoder
from protocol.errors import FrameError

NODE_OPERATIONAL = 1


def plant_heartbeats(encoder: FrameEncoder, tick: int, period_s: float, protocol_hash: int) -> list[can.Message]:
    """HB_DRV, HB_IMU and HB_SIM (with the tick period) of the plant's three nodes."""
    uptime_s = int(tick * period_s) % 65536
    common = {"NodeState": NODE_OPERATIONAL, "Uptime_s": uptime_s, "ProtocolHash": protocol_hash}
    period_us = max(1, min(65535, round(period_s * 1e6)))
    return [
        encoder.message("HB_DRV", common),
        encoder.message("HB_IMU", common),
        encoder.message("HB_SIM", {**common, "Period_us": period_us}),
    ]


class CommandChecks:
    """Mixin of a plant: ``is_command`` and the validity checks of its command frame.

    The plant provides ``codec``, ``tick``, ``_cmd_id`` and the counters ``bad_commands``,
    ``stale_commands`` and the flag ``fault_cmd_e2e``.
    """

    codec: Codec
    tick: int
    _cmd_id: int
    bad_commands: int
    stale_commands: int
    fault_cmd_e2e: bool

    def is_command(self, message: can.Message) -> bool:
        return message.arbitration_id == self._cmd_id and not message.is_extended_id

    def _checked_command(self, message: can.Message) -> DecodedFrame | None:
        """The decoded command if it is valid and answers this tick; None (counted) otherwise."""
        try:
            frame = self.codec.decode(message.arbitration_id, message.data)
        except FrameError:
            self.bad_commands += 1
            self.fault_cmd_e2e = True
            return None
        if frame.counter != self.tick % 16:
            self.stale_commands += 1
            return None
        return frame
