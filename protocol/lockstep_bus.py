"""An in-process CAN bus for nodes that take turns in one thread: the lockstep loop's (vsbot.lockstep).

python-can's ``virtual`` bus serves any number of threads: each receiver has a locked ``queue.Queue``,
and every frame is stamped with the wall clock and deep-copied per receiver. In the lockstep loop the
plant and the firmware take turns in one thread, and those locks and copies were about a quarter of a
tick (measured: one send and receive on ``virtual`` ~36k instructions, an empty poll ~14k). This bus
keeps what the nodes see of a python-can bus (``send``, ``recv`` with its filters, ``shutdown``; a copy
per receiver, ``is_rx`` set, the sender's timestamp kept) and is a deque per receiver.

Not thread-safe, by design: for a bus shared between threads or processes use ``virtual`` or the default
zenoh bus (protocol.bus.open_bus).

    plant_bus, firmware_bus = LockstepBus.pair("vsbot-lockstep")
"""

from __future__ import annotations

import collections
import time

import can
from can.exceptions import CanOperationError


class LockstepBus(can.BusABC):
    """One end of an in-process bus; every end opened on the same ``LockstepBus.pair`` sees the others' frames."""

    def __init__(self, peers: list[LockstepBus], channel: str, **kwargs) -> None:
        super().__init__(channel=channel, **kwargs)
        self.channel_info = f"lockstep bus {channel}"
        self._channel = channel
        self._inbox: collections.deque[can.Message] = collections.deque()
        self._peers = peers  # every end of the bus, this one included
        peers.append(self)
        self._open = True

    @classmethod
    def pair(cls, channel: str) -> tuple[LockstepBus, LockstepBus]:
        """Two ends of a new bus named ``channel`` (the name is for logs only; buses never share frames)."""
        peers: list[LockstepBus] = []
        return cls(peers, channel), cls(peers, channel)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._open:
            raise CanOperationError("Cannot operate on a closed bus")
        for peer in self._peers:
            if peer is not self:
                # A copy per receiver, as python-can's buses deliver (protocol.codec.WireMessage copies cheaply;
                # can.Message defines __deepcopy__ too, and copy.deepcopy would only dispatch to it).
                twin = msg.__deepcopy__({})
                twin.channel = self._channel
                twin.is_rx = True
                peer._inbox.append(twin)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """python-can's ``recv``, its common case first: no filters set, and a frame waiting or a poll (timeout
        0). That skips BusABC.recv's clock reads and its per-frame log call at level 9 (about 0.6 of the 1.4 µs
        a frame costs here, some 5 µs a tick); with filters, or to wait, BusABC.recv as before."""
        if self._filters is None and self._open:
            inbox = self._inbox
            if inbox:
                return inbox.popleft()
            if timeout == 0:
                return None
        return super().recv(timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._open:
            raise CanOperationError("Cannot operate on a closed bus")
        inbox = self._inbox
        if inbox:
            return inbox.popleft(), False
        # The nodes poll (timeout 0) between turns: nothing can arrive while this thread waits.
        if timeout is None:
            raise CanOperationError("the lockstep bus is polled in one thread: waiting for a frame would never end")
        if timeout > 0:
            time.sleep(timeout)
        return None, False

    def shutdown(self) -> None:
        super().shutdown()
        if self._open:
            self._open = False
            self._peers.remove(self)
            self._inbox.clear()
