"""The ground station's MAVLink transport: one socket and pymavlink's MAVLink 2 codec (common dialect).

pymavlink's ``mavutil.mavlink_connection`` does this for every kind of link, but importing mavutil costs a
one-shot ``vsbot gcs`` command about 0.25 s of its 0.5 s (it imports numpy and pymavlink's "all" dialects
at import time). The ground station needs only what is here, named as mavutil's connection strings name it:

- ``tcp:HOST:PORT``: a client of the vehicle's TCP server (``vsbot up``, ArduPilot SITL on 5760);
- ``udpin:HOST:PORT`` (and ``udp:HOST:PORT``, mavutil's alias): listen there, answer whoever sent last
  (a vehicle sending to 14550, as to QGroundControl);
- ``udpout:HOST:PORT``: send there from a free local port, read the answers on it.

Frames are taken out of the bytes by the vehicle's own framer (protocol.mavlink_frames): bytes that are not
a valid frame are counted in :attr:`MavlinkSocket.counts` and skipped, never an exception, and noise before a
frame cannot swallow it (pymavlink's parser can). UDP datagrams are parsed one by one; a truncated frame
at a datagram's end is dropped.
"""

from __future__ import annotations

import select
import socket
from collections import deque

from pymavlink.dialects.v20 import common as mavlink

from protocol.mavlink_frames import Counts, take_frames

SCHEMES = ("tcp", "udpin", "udp", "udpout")
_TCP_SEND_TIMEOUT_S = 5.0  # a vehicle that stops reading: the send fails instead of blocking for ever
_RECV_BYTES = 65535


class MavlinkSocket:
    """A MAVLink 2 link over one socket: ``mav`` packs and sends (``mav.send(msg)``), :meth:`recv` parses.

    Not thread-safe: the caller serialises sends (one lock) and reads on one thread.
    """

    def __init__(
        self, sock: socket.socket, *, stream: bool, peer: tuple | None, source_system: int, source_component: int
    ) -> None:
        self._sock = sock
        self._stream = stream
        self._peer = peer  # where UDP datagrams go; None: listening, until the vehicle spoke
        self._learn_peer = peer is None
        self._inbox: deque = deque()
        self._rxbuf = bytearray()
        self.counts = Counts()  # what the framer skipped: bad packets, unknown messages, signing refusals
        self.mav = mavlink.MAVLink(self, srcSystem=source_system, srcComponent=source_component)

    def write(self, data: bytes) -> None:
        """pymavlink's MAVLink object sends through this (its ``file``)."""
        if self._stream:
            self._sock.sendall(data)
        elif self._peer is not None:
            self._sock.sendto(data, self._peer)
        # A listening UDP link that has heard nobody yet has nowhere to send (as with mavutil): dropped.

    def recv(self, timeout_s: float):
        """The next message within ``timeout_s``, or None.

        Raises ConnectionError when the vehicle closed a TCP connection, OSError when the socket failed.
        """
        if self._inbox:
            return self._inbox.popleft()
        readable, _, _ = select.select([self._sock], [], [], max(0.0, timeout_s))
        if not readable:
            return None
        if self._stream:
            data = self._sock.recv(_RECV_BYTES)
            if not data:
                raise ConnectionError("the vehicle closed the connection")
        else:
            data, sender = self._sock.recvfrom(_RECV_BYTES)
            if self._learn_peer:
                self._peer = sender
        self._rxbuf += data
        self._inbox.extend(take_frames(self._rxbuf, self.mav, self.counts))
        if not self._stream and self._rxbuf:  # a datagram carries whole frames: a tail is a truncated one
            self.counts.bad_packets += 1
            self._rxbuf.clear()
        return self._inbox.popleft() if self._inbox else None

    def close(self) -> None:
        self._sock.close()


def split_url(url: str) -> tuple[str, str, int]:
    """(scheme, host, port) of a connection string; ValueError saying what is wrong."""
    scheme, _, address = url.partition(":")
    host, _, port = address.rpartition(":")
    if scheme not in SCHEMES:
        raise ValueError(f"scheme {scheme!r} is not one of {', '.join(SCHEMES)}")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError("expected HOST:PORT after the scheme, e.g. tcp:127.0.0.1:5760")
    return scheme, host, int(port)


def open_mavlink(url: str, *, source_system: int, source_component: int, connect_timeout_s: float = 1.0):
    """A :class:`MavlinkSocket` for ``url``; OSError when it cannot be opened (e.g. TCP refused)."""
    scheme, host, port = split_url(url)
    ids = {"source_system": source_system, "source_component": source_component}
    if scheme == "tcp":
        sock = socket.create_connection((host, port), timeout=connect_timeout_s)
        sock.settimeout(_TCP_SEND_TIMEOUT_S)  # reads wait in select(), so this bounds only sendall()
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # commands are small packets
        return MavlinkSocket(sock, stream=True, peer=None, **ids)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        if scheme == "udpout":
            peer = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)[0][4]
            return MavlinkSocket(sock, stream=False, peer=peer, **ids)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
        return MavlinkSocket(sock, stream=False, peer=None, **ids)
    except OSError:
        sock.close()
        raise
