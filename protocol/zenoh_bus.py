"""The default vsbot CAN bus: a python-can ``BusABC`` over eclipse-zenoh (interface ``vsbot-zenoh``).

It joins processes on one machine (or several) with no kernel module and no multicast::

    bus = can.Bus(interface="vsbot-zenoh", channel="vsbot")      # or protocol.bus.open_bus("zenoh")
    python -m can.logger -i vsbot-zenoh -c vsbot -f run.blf      # python-can's own tools work on it

Every bus instance publishes on its own key (``vsbot/can/<channel>/<sender>``) and subscribes to the
channel's other senders, so each sender's frames arrive in the order it sent them, reliably (zenoh
congestion control BLOCK: a slow receiver slows the sender instead of losing frames). The topology,
the key expressions and the payload layout are in :mod:`protocol.zenoh_keys`.

Receiving does not call into Python on zenoh's threads: samples wait in a zenoh FIFO that
``recv`` drains, blocking in zenoh with the GIL released. A receive timeout is ended by a *wake*
sample that a small per-bus thread puts into the same FIFO (session-local, never on the network);
this keeps a round trip about a quarter shorter than a Python callback feeding a queue. A bus can poll the
FIFO for a while before it blocks (``receive_spin_us``, :meth:`ZenohBus.set_receive_spin`): the lockstep
processes do, since the frame they wait for is a tick's computing away.

Like any bus, it delivers a frame to the buses that are on it when the frame is sent: a process that
must not miss the first frames waits for its peers first (:meth:`ZenohBus.wait_for_peers`).
"""

from __future__ import annotations

import collections
import logging
import math
import os
import struct
import threading
import time
import uuid
from typing import Any

import can
import zenoh
from can.bus import BusABC, BusState, CanProtocol

from protocol import zenoh_keys
from protocol.wire_message import WireMessage
from protocol.zenoh_keys import (
    FLAG_BRS,
    FLAG_ERROR,
    FLAG_ESI,
    FLAG_EXTENDED,
    FLAG_FD,
    FLAG_REMOTE,
    pack_can_frame,
    unpack_can_frames,
)
from protocol.zenoh_session import DEFAULT_CONNECT_TIMEOUT_S, ZenohEndpointError, open_session

log = logging.getLogger(__name__)

INTERFACE_NAME = "vsbot-zenoh"


def _flag(value: bool | str) -> bool:
    """A boolean bus option, also as python-can's config files and ``--bus-kwargs`` spell it."""
    if isinstance(value, str):
        return value.strip().lower() in ("1", "true", "yes", "on")
    return bool(value)


# A wake sample: 0xFF (never a wire version) and the recv generation it ends. Shorter than a frame
# header, so it cannot be mistaken for a frame.
_WAKE = struct.Struct("<BQ")
_WAKE_MARK = 0xFF
_FIFO_CAPACITY = 1 << 16
# recv(None) still returns to Python this often, so that Ctrl-C and shutdown are seen.
_MAX_BLOCK_S = 0.5
# What the lockstep plant and firmware poll before blocking (ZenohBus.set_receive_spin): a tick's answer
# takes ~0.1-0.3 ms to come; past 0.5 ms the other process is held up, and waiting blocks as before.
LOCKSTEP_RECEIVE_SPIN_S = 0.0005


def lockstep_receive_spin_s() -> float:
    """How long a lockstep process (the plant, and the firmware once the plant's ticks say lockstep) polls
    before it blocks: :data:`LOCKSTEP_RECEIVE_SPIN_S`, pinned to a CPU or not. The poll yields the CPU
    between looks, so beside a busy process it mostly takes turns with it; real-time runs, which wait most of
    each period, never poll. Measured gains: docs/performance.md, "Pinning, measured again"."""
    return LOCKSTEP_RECEIVE_SPIN_S


class _Waker:
    """Ends a blocking FIFO receive at its deadline by sending a session-local wake sample.

    One thread per bus. ``arm`` is cheap when deadlines only move later (a loop calling recv with the
    same timeout): the thread is woken only when a deadline earlier than the one it sleeps to arrives.
    """

    def __init__(self, publish) -> None:
        self._publish = publish
        self._cond = threading.Condition()
        self._generation = 0
        self._deadline: float | None = None
        self._sleeping_to: float | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="vsbot-zenoh-waker", daemon=True)
        self._thread.start()

    def arm(self, timeout_s: float) -> int:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            self._generation += 1
            self._deadline = deadline
            if self._sleeping_to is None or deadline < self._sleeping_to:
                self._cond.notify()
            return self._generation

    def disarm(self) -> None:
        self._deadline = None  # a wake already sent carries an old generation and is ignored

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        with self._cond:
            while not self._closed:
                deadline = self._deadline
                now = time.monotonic()
                if deadline is None:
                    self._sleeping_to = None
                    self._cond.wait()
                elif now < deadline:
                    self._sleeping_to = deadline
                    self._cond.wait(deadline - now)
                else:
                    generation, self._deadline, self._sleeping_to = self._generation, None, None
                    self._publish(_WAKE.pack(_WAKE_MARK, generation))


def _spin(fifo, spin_ns: int):
    """A sample from ``fifo`` within ``spin_ns`` nanoseconds of polling, or None (ZenohBus.set_receive_spin)."""
    end = time.perf_counter_ns() + spin_ns
    while time.perf_counter_ns() < end:
        os.sched_yield()
        sample = fifo.try_recv()
        if sample is not None:
            return sample
    return None


class ZenohBus(BusABC):
    """A CAN bus whose frames travel as zenoh samples.

    :param channel: the bus name (a zenoh key chunk); buses with the same channel see each other's
        frames. Default ``vsbot``.
    :param endpoint: zenoh meeting endpoint, default ``$VSBOT_ZENOH_ENDPOINT`` or ``tcp/127.0.0.1:7447``.
    :param receive_own_messages: as in python-can: also receive the frames this instance sends
        (with ``is_rx`` False).
    :param connect_timeout: seconds to reach the endpoint when another process holds it.
    :param express: send each frame at once instead of letting zenoh batch (lower latency; default).
    :param receive_spin_us: before ``recv`` blocks, poll for up to this many microseconds (default 0:
        block at once); see :meth:`set_receive_spin`.
    """

    def __init__(
        self,
        channel: Any = zenoh_keys.DEFAULT_CAN_CHANNEL,
        can_filters: can.typechecking.CanFilters | None = None,
        receive_own_messages: bool | str = False,
        endpoint: str | None = None,
        connect_timeout: float | str = DEFAULT_CONNECT_TIMEOUT_S,
        express: bool | str = True,
        receive_spin_us: float | str = 0,
        **kwargs: Any,
    ) -> None:
        channel = zenoh_keys.DEFAULT_CAN_CHANNEL if channel in (None, "") else str(channel)
        try:
            bus_key = zenoh_keys.can_bus_key(channel)
            own_key = zenoh_keys.can_sender_key(channel, uuid.uuid4().hex[:16])
        except ValueError as error:
            raise can.CanInitializationError(str(error)) from None
        self.channel = channel
        self.receive_own_messages = _flag(receive_own_messages)
        self.malformed_count = 0
        self._own: collections.deque[can.Message] = collections.deque()
        self._pending: collections.deque[can.Message] = collections.deque()  # rest of a batched sample
        self._closed = False
        self._state = BusState.ACTIVE
        self._spin_ns = 0
        self.set_receive_spin(float(receive_spin_us) * 1e-6)
        self._close_lock = threading.Lock()
        try:
            self._session, self.session_info = open_session(endpoint, connect_timeout_s=float(connect_timeout))
        except ZenohEndpointError as error:
            raise can.CanInitializationError(str(error)) from None
        # Own frames never come back through zenoh (destination REMOTE): receive_own_messages is
        # served from send() directly, in order.
        self._publisher = self._session.declare_publisher(
            own_key,
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
            express=_flag(express),
            allowed_destination=zenoh.Locality.REMOTE,
        )
        self._wake_publisher = self._session.declare_publisher(
            own_key + ".wake", allowed_destination=zenoh.Locality.SESSION_LOCAL
        )
        self._fifo = self._session.declare_subscriber(bus_key, zenoh.handlers.FifoChannel(_FIFO_CAPACITY))
        self._waker = _Waker(self._wake_publisher.put)
        self.channel_info = f"vsbot-zenoh channel {channel} via {self.session_info.endpoint} ({self.session_info.role})"
        self._can_protocol = CanProtocol.CAN_20
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)

    def set_receive_spin(self, seconds: float) -> None:
        """Before blocking, ``recv`` polls for a frame for up to ``seconds`` (0: it blocks at once), giving
        the CPU away between polls (``sched_yield``: zenoh's own threads deliver the frame).

        For the lockstep processes (vsbot plant and firmware): what one waits for is the other's answer, a
        tick's computing away (~0.1 ms), and a frame picked up while still running saves the wake-up of a
        blocked thread on every hop, two a tick. It costs a CPU while waiting, so real-time runs, which wait
        most of each period, do not use it.
        """
        if not (math.isfinite(seconds) and seconds >= 0):
            raise ValueError(f"receive spin must be a finite number of seconds >= 0, not {seconds!r}")
        self._spin_ns = round(seconds * 1e9)

    def wait_for_peers(self, timeout: float) -> bool:
        """Block until another bus on this channel is subscribed (True), or ``timeout`` s pass (False)."""
        deadline = time.monotonic() + timeout
        while True:
            if self._publisher.matching_status.matching:
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.005)

    # -- receiving --------------------------------------------------------------------------------

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._closed:
            raise can.CanOperationError("the vsbot-zenoh bus is shut down")
        if self._own:
            return self._own.popleft(), False
        if self._pending:
            return self._pending.popleft(), False
        deadline = None if timeout is None else time.monotonic() + timeout
        generation = None
        fifo = self._fifo
        spin_ns = self._spin_ns
        while True:
            sample = fifo.try_recv()
            if sample is None and spin_ns:
                sample = _spin(fifo, spin_ns if timeout is None else min(spin_ns, round(timeout * 1e9)))
                spin_ns = 0  # once per call: a wake sample ends the wait after it
            if sample is None:
                if deadline is not None:
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        self._waker.disarm()
                        return None, False
                    if generation is None:
                        generation = self._waker.arm(remaining)
                elif generation is None:
                    generation = self._waker.arm(_MAX_BLOCK_S)
                try:
                    sample = fifo.recv()
                except zenoh.ZError:
                    raise can.CanOperationError("the vsbot-zenoh bus is shut down") from None
            payload = sample.payload.to_bytes()
            if len(payload) == _WAKE.size and payload[0] == _WAKE_MARK:
                if _WAKE.unpack(payload)[1] == generation:
                    generation = None  # our deadline (or the periodic return for timeout=None)
                    if self._closed:
                        raise can.CanOperationError("the vsbot-zenoh bus is shut down")
                    if deadline is not None:
                        return None, False
                continue
            message = self._to_message(payload, sample)
            if message is not None:
                if generation is not None:
                    self._waker.disarm()
                return message, False

    def _to_message(self, payload: bytes, sample: zenoh.Sample) -> can.Message | None:
        """The first frame of a sample (the others wait in ``_pending``); None for a malformed sample."""
        try:
            frames = unpack_can_frames(payload)
        except ValueError as error:
            self.malformed_count += 1
            if self.malformed_count == 1 or self.malformed_count % 1000 == 0:
                log.warning(
                    "dropped malformed frame on %s (%s); %d so far", sample.key_expr, error, self.malformed_count
                )
            return None
        messages = [self._message(frame) for frame in frames]
        self._pending.extend(messages[1:])
        return messages[0]

    def _message(self, frame) -> can.Message:
        flags = frame.flags
        if not flags:
            # A classic data frame, nearly all of them: built without Message.__init__'s keyword handling
            # (a quarter of this bus's receive cost in Python), the same fields as below.
            message = WireMessage.classic(frame.arbitration_id, frame.data)
            message.timestamp = frame.timestamp
            message.channel = self.channel
            return message
        remote = bool(flags & FLAG_REMOTE)
        return can.Message(
            timestamp=frame.timestamp,
            arbitration_id=frame.arbitration_id,
            is_extended_id=bool(flags & FLAG_EXTENDED),
            is_remote_frame=remote,
            is_error_frame=bool(flags & FLAG_ERROR),
            is_fd=bool(flags & FLAG_FD),
            bitrate_switch=bool(flags & FLAG_BRS),
            error_state_indicator=bool(flags & FLAG_ESI),
            dlc=len(frame.data),
            data=b"" if remote else frame.data,
            channel=self.channel,
            is_rx=True,
            check=False,
        )

    # -- sending ----------------------------------------------------------------------------------

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.send_batch((msg,))

    def send_batch(self, messages) -> None:
        """Send ``messages`` in order as one zenoh sample: one socket write for a tick's frames.

        A receiver gets them as separate frames, in order (the payload layout allows several frames
        back to back); on a real bus they would be separate frames too. Not part of python-can's API:
        callers look for it and fall back to :meth:`send`.
        """
        if self._closed:
            raise can.CanOperationError("the vsbot-zenoh bus is shut down")
        if self._state is BusState.PASSIVE:
            raise can.CanOperationError("the vsbot-zenoh bus is listen-only (state PASSIVE): set it ACTIVE to send")
        timestamp = time.time()
        parts = []
        for msg in messages:
            flags = (
                (FLAG_EXTENDED if msg.is_extended_id else 0)
                | (FLAG_REMOTE if msg.is_remote_frame else 0)
                | (FLAG_ERROR if msg.is_error_frame else 0)
                | (FLAG_FD if msg.is_fd else 0)
                | (FLAG_BRS if msg.bitrate_switch else 0)
                | (FLAG_ESI if msg.error_state_indicator else 0)
            )
            # A remote frame has a DLC but no data: it travels as DLC zero bytes, so the length carries it.
            wire_data = bytes(msg.dlc) if msg.is_remote_frame else bytes(msg.data[: msg.dlc])
            parts.append(pack_can_frame(msg.arbitration_id, flags, timestamp, wire_data))
        try:
            self._publisher.put(b"".join(parts))
        except zenoh.ZError as error:
            raise can.CanOperationError(f"vsbot-zenoh send failed: {error}") from None
        if self.receive_own_messages:
            for msg in messages:
                self._own.append(
                    can.Message(
                        timestamp=timestamp,
                        arbitration_id=msg.arbitration_id,
                        is_extended_id=msg.is_extended_id,
                        is_remote_frame=msg.is_remote_frame,
                        is_error_frame=msg.is_error_frame,
                        is_fd=msg.is_fd,
                        bitrate_switch=msg.bitrate_switch,
                        error_state_indicator=msg.error_state_indicator,
                        dlc=msg.dlc,
                        data=b"" if msg.is_remote_frame else bytes(msg.data[: msg.dlc]),
                        channel=self.channel,
                        is_rx=False,
                        check=False,
                    )
                )

    # -- lifecycle --------------------------------------------------------------------------------

    @property
    def state(self) -> BusState:
        """ACTIVE, or PASSIVE (listen only: send refuses) as python-can's ``--passive`` sets it."""
        return self._state

    @state.setter
    def state(self, new_state: BusState) -> None:
        if new_state not in (BusState.ACTIVE, BusState.PASSIVE):
            raise ValueError(f"a vsbot-zenoh bus is ACTIVE or PASSIVE (listen only), not {new_state}")
        self._state = new_state

    def shutdown(self) -> None:
        with self._close_lock:
            if self._closed:
                return
            self._closed = True
        try:
            self._waker.close()
            self._fifo.undeclare()
            self._wake_publisher.undeclare()
            self._publisher.undeclare()
        finally:
            self._session.close()
            super().shutdown()

    @staticmethod
    def _detect_available_configs() -> list[can.typechecking.AutoDetectedConfig]:
        return [{"interface": INTERFACE_NAME, "channel": zenoh_keys.DEFAULT_CAN_CHANNEL}]
