"""What both firmware CAN nodes (firmware.wmr_node, firmware.stepper_node) do alike: HB_CTRL, and decoding
a received frame with every E2E check, counting what fails."""

from __future__ import annotations

from typing import Protocol

import can

from protocol.codec import DecodedFrame, FrameDecoder, FrameEncoder
from protocol.errors import CounterJumpError, FrameError

NODE_BOOT, NODE_OPERATIONAL, NODE_FAULT = 0, 1, 2


class _CountingNode(Protocol):
    decoder: FrameDecoder
    counter_jumps: int
    e2e_errors: int


def controller_heartbeat(
    encoder: FrameEncoder, node_state: int, tick: int, period_s: float, protocol_hash: int
) -> can.Message:
    """HB_CTRL: the node's state, its uptime in plant time, and the protocol hash it was built with."""
    uptime_s = int(tick * period_s) % 65536
    return encoder.message("HB_CTRL", {"NodeState": node_state, "Uptime_s": uptime_s, "ProtocolHash": protocol_hash})


def decode_counted(node: _CountingNode, message: can.Message) -> DecodedFrame | None:
    """The frame if it passes every check; None (counted in ``counter_jumps`` or ``e2e_errors``) if not."""
    try:
        return node.decoder.decode_message(message)
    except CounterJumpError:
        node.counter_jumps += 1
    except FrameError:
        node.e2e_errors += 1
    return None
