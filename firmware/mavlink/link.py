"""The firmware's MAVLink transport: a TCP server and UDP outputs, MAVLink 2 from the first byte.

**Ports** (``LinkConfig``, all loopback by default, like both SITLs; checklist §2 and §11):

- TCP server ``127.0.0.1:5760`` (ArduPilot SITL's SERIAL0): MAVProxy ``--master tcp:127.0.0.1:5760``, MAVSDK
  ``tcpout://127.0.0.1:5760``, the vsbot ground station. Several clients at once; reconnects are new clients.
- UDP to ``127.0.0.1:14550`` (QGroundControl auto-connects there) sent from the fixed local port 18570
  (PX4 SITL's), and to ``127.0.0.1:14540`` (MAVSDK ``udpin://0.0.0.0:14540``) from 14530 (not PX4's 14580,
  which instance 3's QGroundControl output would use here). A UDP output also answers whatever address
  sends to it (each such peer is a link of its own, forgotten after ``UDP_PEER_TIMEOUT_S`` of silence).
- **Instance offset** for several robots on one machine (instance 0..9): +10 per instance on the TCP
  port, the QGroundControl output and its local port, as ArduPilot SITL's ``-I N`` and ``sim_vehicle.py``
  do; +1 per instance on the MAVSDK output and its local port, as PX4 SITL does for 14540+i (MAVSDK users
  connect instance i on ``udpin://0.0.0.0:1454i``). Instance 1: tcp 5770, udp 18580 -> 14560 and
  14531 -> 14541. One step for all would collide: 14540 + 10 is instance 0's 14550.

**Threads.** One I/O thread (``selectors``) accepts, reads and parses; each connection (a TCP client or a
UDP peer) has its own pymavlink ``MAVLink`` object, hence its own parser state and signing state. Parsed
messages go to a thread-safe inbox that the firmware loop drains with :meth:`MavlinkLink.receive`.
:meth:`MavlinkLink.send` runs on the firmware thread: it packs and writes at once (non-blocking); only what
a TCP socket cannot take right now is left to the I/O thread.

**Robustness.** Framing is done here, not by pymavlink's stream parser: a frame that fails to decode (bad
CRC, bad length, bad flags) is counted in ``stats.bad_packets`` and the search for the next start byte
resumes one byte after the bad one, so garbage costs at most the frames it overlaps. A UDP datagram's
truncated tail is dropped with the datagram. A frame with a message id outside the common dialect is
counted in ``stats.unknown_messages`` and skipped like a bad one (its CRC cannot be checked).

**tlog.** With ``tlog=`` a binary file, every packet in and out is written as an 8-byte big-endian
timestamp (µs since the Unix epoch) followed by the raw packet (except SETUP_SIGNING, which carries
the key): MAVProxy's ``.tlog`` format, readable by
``mavutil.mavlink_connection(path)`` and MAVExplorer. A broadcast is written once.
"""

from __future__ import annotations

import contextlib
import logging
import selectors
import socket
import struct
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import BinaryIO

# The v20 dialect module directly (not mavutil, which starts in MAVLink 1 until it hears MAVLink 2).
from pymavlink.dialects.v20 import common as mavlink2

from firmware.mavlink.signing import (
    MSG_ID_RADIO_STATUS,
    KeyStore,
    SigningConfig,
    is_secure_address,
)
from protocol.mavlink_frames import take_frames

log = logging.getLogger(__name__)

INSTANCE_PORT_STEP = 10
MAX_INSTANCE = 9  # 14540 + 9 stays below 14550 (see the module docstring)
UDP_PEER_TIMEOUT_S = 10.0
TCP_TX_LIMIT_BYTES = 1 << 20  # a client that stops reading loses packets beyond this, the others do not
_HOUSEKEEPING_PERIOD_S = 1.0
_SELECT_TIMEOUT_S = 0.2
_TLOG_STAMP = struct.Struct(">Q")


class LinkError(Exception):
    """A port cannot be opened; the message names it and what to do."""


@dataclass(frozen=True)
class UdpTarget:
    """A UDP output: packets go to ``host:port`` from ``local_port`` (0: any free port, for tests)."""

    host: str
    port: int
    local_port: int
    label: str = ""  # who listens there, for ports_text()
    instance_step: int = INSTANCE_PORT_STEP  # ports added per instance


DEFAULT_UDP_TARGETS = (
    UdpTarget("127.0.0.1", 14550, 18570, "QGroundControl"),
    UdpTarget("127.0.0.1", 14540, 14530, "MAVSDK udpin://0.0.0.0:14540", instance_step=1),
)


@dataclass(frozen=True)
class LinkConfig:
    """Where the firmware listens and sends. Ports are before the instance offset (module docstring).

    ``host``: the address the TCP server and the UDP outputs bind (loopback by default; ``0.0.0.0`` to be
    reachable from other machines). ``tcp_port``: None = no TCP server, 0 = any free port (tests).
    ``sysid``/``compid``: the vehicle's ids, used to pack every packet (checklist §1: 1..254, compid 1).
    """

    host: str = "127.0.0.1"
    tcp_port: int | None = 5760
    udp_targets: tuple[UdpTarget, ...] = DEFAULT_UDP_TARGETS
    instance: int = 0
    sysid: int = 1
    compid: int = 1
    signing: SigningConfig = field(default_factory=SigningConfig)

    def __post_init__(self) -> None:
        if not 1 <= self.sysid <= 254 or self.sysid in (245, 255):
            raise ValueError(f"sysid {self.sysid} is not a vehicle id: use 1..254 except 245 (MAVSDK) and 255 (GCS)")
        if not 0 <= self.instance <= MAX_INSTANCE:
            raise ValueError(f"instance {self.instance} out of range 0..{MAX_INSTANCE}")

    def port(self, base: int, step: int = INSTANCE_PORT_STEP) -> int:
        """``base`` shifted by ``step`` per instance (0 stays 0: any free port)."""
        return base + step * self.instance if base else 0


@dataclass(frozen=True)
class Received:
    """A message from a ground station: the message, the link it came on (a key for ``send``), signed?"""

    msg: mavlink2.MAVLink_message
    link: str
    signed: bool


@dataclass
class LinkStats:
    packets_in: int = 0
    packets_out: int = 0
    bad_packets: int = 0  # frames that failed to decode, bytes between frames, truncated datagrams
    unknown_messages: int = 0  # well-framed but not in the common dialect; dropped
    signing_refused: int = 0  # unsigned or badly signed input on a link that requires signatures
    setup_signing_refused: int = 0  # SETUP_SIGNING from a non-loopback peer
    dropped_out: int = 0  # packets not sent: UDP send errors, TCP clients that stopped reading
    tcp_clients_accepted: int = 0


class _Conn:
    """One peer: a TCP client or a UDP address, with its own parser/packer and signing state."""

    __slots__ = (
        "addr",
        "closed",
        "configured",
        "key",
        "last_heard_s",
        "mav",
        "name",
        "rxbuf",
        "secure",
        "sock",
        "tcp",
        "txbuf",
        "writing",
    )

    def __init__(self, key: str, name: str, sock: socket.socket, addr: tuple, tcp: bool, mav: mavlink2.MAVLink):
        self.key, self.name, self.sock, self.addr, self.tcp, self.mav = key, name, sock, addr, tcp, mav
        self.rxbuf = bytearray()
        self.txbuf = bytearray()
        self.secure = is_secure_address(addr[0])
        self.closed = False
        self.configured = False  # a configured UDP target: never forgotten
        self.last_heard_s = time.monotonic()
        self.writing = False  # registered for EVENT_WRITE


class _UdpEndpoint:
    def __init__(self, index: int, sock: socket.socket, target: tuple[str, int], label: str) -> None:
        self.index, self.sock, self.target, self.label = index, sock, target, label
        self.name = f"udp{index}"
        self.peers: dict[tuple, _Conn] = {}


def _allow_unsigned(_mav: mavlink2.MAVLink, _msg_id: int) -> bool:
    return True


def _allow_radio_status_only(_mav: mavlink2.MAVLink, msg_id: int) -> bool:
    # Radios inject RADIO_STATUS and cannot sign it (devguide guide/message_signing.md).
    return msg_id == MSG_ID_RADIO_STATUS


class MavlinkLink:
    """MAVLink 2 over a TCP server and UDP outputs; see the module docstring.

    Use as a context manager or call :meth:`start` and :meth:`close`. ``tlog``: a binary file that every
    packet in and out is appended to (MAVProxy's tlog format); the caller opens and closes it.
    """

    def __init__(self, config: LinkConfig | None = None, *, tlog: BinaryIO | None = None) -> None:
        self.config = config or LinkConfig()
        self.stats = LinkStats()
        self._tlog = tlog
        self._keys = KeyStore(self.config.signing.key_path)
        self._lock = threading.Lock()  # conns, parsers/packers, buffers, tlog, stats
        self._inbox: deque[Received] = deque()
        self._conns: dict[str, _Conn] = {}
        self._udp: list[_UdpEndpoint] = []
        self._listener: socket.socket | None = None
        self._selector: selectors.BaseSelector | None = None
        self._wake_r: socket.socket | None = None
        self._wake_w: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._next_link_id = 1
        self._packer = mavlink2.MAVLink(None, self.config.sysid, self.config.compid)
        self.tcp_address: tuple[str, int] | None = None  # bound address, known after start()

    # --- lifecycle -----------------------------------------------------------------------------------

    @property
    def sysid(self) -> int:
        return self.config.sysid

    @property
    def compid(self) -> int:
        return self.config.compid

    def __enter__(self) -> MavlinkLink:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def start(self) -> MavlinkLink:
        """Open every port and start the I/O thread; LinkError (nothing left open) when a port is taken."""
        if self._thread is not None:
            return self
        cfg = self.config
        self._selector = selectors.DefaultSelector()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._selector.register(self._wake_r, selectors.EVENT_READ, ("wake", None))
        try:
            if cfg.tcp_port is not None:
                self._open_tcp(cfg.host, cfg.port(cfg.tcp_port))
            for index, target in enumerate(cfg.udp_targets):
                self._open_udp(index, target)
        except BaseException:
            self._close_sockets()
            raise
        if self._keys.key is None and cfg.signing.require:
            log.warning(
                "signing is required on %s but there is no key: unsigned input is accepted until a "
                "SETUP_SIGNING arrives",
                ", ".join(sorted(cfg.signing.require)),
            )
        self._thread = threading.Thread(target=self._run, name="mavlink-io", daemon=True)
        self._thread.start()
        return self

    def _open_tcp(self, host: str, port: int) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # restart while old clients are in TIME_WAIT
        try:
            sock.bind((host, port))
            sock.listen(8)
        except OSError as exc:
            sock.close()
            raise LinkError(
                f"cannot listen on tcp {host}:{port}: {exc.strerror or exc}; is another vsbot firmware running? "
                "choose another instance (each adds 10 to every port)"
            ) from None
        sock.setblocking(False)
        self._listener = sock
        self.tcp_address = sock.getsockname()[:2]
        assert self._selector is not None
        self._selector.register(sock, selectors.EVENT_READ, ("listen", None))

    def _open_udp(self, index: int, target: UdpTarget) -> None:
        cfg = self.config
        local = (cfg.host, cfg.port(target.local_port, target.instance_step))
        remote = (socket.gethostbyname(target.host), cfg.port(target.port, target.instance_step))
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind(local)
        except OSError as exc:
            sock.close()
            raise LinkError(
                f"cannot bind udp {local[0]}:{local[1]} (output to {remote[0]}:{remote[1]}): "
                f"{exc.strerror or exc}; is another vsbot firmware running? choose another instance"
            ) from None
        sock.setblocking(False)
        endpoint = _UdpEndpoint(index, sock, remote, target.label)
        self._udp.append(endpoint)
        conn = self._new_conn(endpoint.name, sock, remote, tcp=False)
        conn.configured = True
        endpoint.peers[remote] = conn
        assert self._selector is not None
        self._selector.register(sock, selectors.EVENT_READ, ("udp", endpoint))

    def close(self) -> None:
        """Stop the I/O thread, close every socket, persist the signing timestamp. Safe to call twice."""
        self._stop.set()
        self._wake()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        with self._lock:
            self._keys.save_timestamp(self._max_signing_timestamp(), force=True)
            self._close_sockets()

    def _close_sockets(self) -> None:
        for conn in list(self._conns.values()):
            if conn.tcp:
                conn.sock.close()
        self._conns.clear()
        for endpoint in self._udp:
            endpoint.sock.close()
        self._udp.clear()
        for sock in (self._listener, self._wake_r, self._wake_w):
            if sock is not None:
                sock.close()
        self._listener = self._wake_r = self._wake_w = None
        if self._selector is not None:
            self._selector.close()
            self._selector = None

    # --- the firmware thread's side ------------------------------------------------------------------

    def receive(self) -> list[Received]:
        """Every message received since the last call, oldest first (empty list when none: cheap)."""
        inbox = self._inbox
        if not inbox:
            return []
        out = []
        while inbox:
            out.append(inbox.popleft())
        return out

    def links(self) -> list[str]:
        """Keys of the connections now open (TCP clients and UDP peers)."""
        with self._lock:
            return list(self._conns)

    def is_secure(self, link: str) -> bool:
        conn = self._conns.get(link)
        return conn is not None and conn.secure

    def send(self, msg: mavlink2.MAVLink_message | bytes, link: str | None = None) -> bool:
        """Send a message (packed with the vehicle's sysid/compid) or a ready packet; ``link`` None = all.

        Returns False when ``link`` is gone (a TCP client that disconnected). Never blocks: what a socket
        cannot take is buffered (TCP, up to TCP_TX_LIMIT_BYTES per client) or counted as dropped (UDP).
        """
        with self._lock:
            if link is None:
                conns = list(self._conns.values())
            else:
                conn = self._conns.get(link)
                if conn is None or conn.closed:
                    return False
                conns = [conn]
            first: bytes | None = None
            shared: bytes | None = None
            for conn in conns:
                if isinstance(msg, bytes | bytearray):
                    data = bytes(msg)
                elif conn.mav.signing.sign_outgoing:
                    # Signed packets differ per link (link id, timestamp): pack with the link's own state.
                    data = msg.pack(conn.mav)
                    conn.mav.seq = (conn.mav.seq + 1) & 0xFF
                else:
                    if shared is None:
                        shared = msg.pack(self._packer)
                        self._packer.seq = (self._packer.seq + 1) & 0xFF
                    data = shared
                self._write(conn, data)
                first = first or data
            if first is not None and self._tlog is not None:
                self._tlog_write(first)
            return True

    def _write(self, conn: _Conn, data: bytes) -> None:
        self.stats.packets_out += 1
        if not conn.tcp:
            try:
                conn.sock.sendto(data, conn.addr)
            except OSError:  # BlockingIOError (buffer full) included: UDP may drop, and we count it
                self.stats.dropped_out += 1
            return
        if conn.closed:
            return
        if conn.txbuf:
            if len(conn.txbuf) + len(data) > TCP_TX_LIMIT_BYTES:
                self.stats.dropped_out += 1
            else:
                conn.txbuf += data
            return
        try:
            sent = conn.sock.send(data)
        except BlockingIOError:
            sent = 0
        except OSError:
            conn.closed = True
            self._wake()
            return
        if sent < len(data):
            conn.txbuf += data[sent:]
            self._wake()  # the I/O thread registers for EVENT_WRITE and sends the rest

    def _wake(self) -> None:
        if self._wake_w is not None:
            with contextlib.suppress(OSError):  # full (already woken) or closed
                self._wake_w.send(b"\0")

    def _tlog_write(self, packet: bytes) -> None:
        assert self._tlog is not None
        try:
            self._tlog.write(_TLOG_STAMP.pack(int(time.time() * 1e6)) + packet)
        except (OSError, ValueError) as exc:  # disk full, file closed: stop logging, keep the link
            log.warning("tlog writing stopped: %s", exc)
            self._tlog = None

    # --- the I/O thread ------------------------------------------------------------------------------

    def _run(self) -> None:
        next_housekeeping_s = time.monotonic() + _HOUSEKEEPING_PERIOD_S
        selector = self._selector
        assert selector is not None
        while not self._stop.is_set():
            try:
                events = selector.select(_SELECT_TIMEOUT_S)
            except (OSError, ValueError):
                if self._stop.is_set():
                    return
                raise
            for key, mask in events:
                kind, obj = key.data
                if kind == "wake":
                    self._drain_wake()
                elif kind == "listen":
                    self._accept()
                elif kind == "udp":
                    self._read_udp(obj)
                elif kind == "tcp":
                    if mask & selectors.EVENT_READ:
                        self._read_tcp(obj)
                    if mask & selectors.EVENT_WRITE and not obj.closed:
                        self._flush_tcp(obj)
            self._update_write_interest()
            now_s = time.monotonic()
            if now_s >= next_housekeeping_s:
                next_housekeeping_s = now_s + _HOUSEKEEPING_PERIOD_S
                self._housekeeping(now_s)

    def _drain_wake(self) -> None:
        assert self._wake_r is not None
        try:
            while self._wake_r.recv(4096):
                pass
        except OSError:
            pass

    def _new_conn(self, name: str, sock: socket.socket, addr: tuple, *, tcp: bool) -> _Conn:
        key = f"{name}:{addr[0]}:{addr[1]}"
        conn = _Conn(key, name, sock, addr, tcp, mavlink2.MAVLink(None, self.config.sysid, self.config.compid))
        conn.mav.signing.link_id = self._next_link_id
        self._next_link_id = self._next_link_id % 255 + 1
        self._apply_signing(conn)
        self._conns[key] = conn
        return conn

    def _apply_signing(self, conn: _Conn) -> None:
        signing = conn.mav.signing
        key = self._keys.key
        if key is None:
            signing.secret_key = None
            signing.sign_outgoing = False
            signing.allow_unsigned_callback = None
            return
        signing.secret_key = key
        signing.sign_outgoing = True
        signing.timestamp = max(signing.timestamp, self._keys.timestamp, self._max_signing_timestamp())
        required = self.config.signing.required_on(conn.name)
        signing.allow_unsigned_callback = _allow_radio_status_only if required else _allow_unsigned

    def _max_signing_timestamp(self) -> int:
        return max((c.mav.signing.timestamp for c in self._conns.values()), default=0)

    def _accept(self) -> None:
        assert self._listener is not None and self._selector is not None
        while True:
            try:
                sock, addr = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # e.g. EMFILE: keep serving the clients we have
                log.warning("tcp accept failed: %s", exc)
                return
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # telemetry is many small packets
            with self._lock:
                conn = self._new_conn("tcp", sock, addr, tcp=True)
                self.stats.tcp_clients_accepted += 1
            self._selector.register(sock, selectors.EVENT_READ, ("tcp", conn))
            log.info("tcp client %s connected", conn.key)

    def _read_tcp(self, conn: _Conn) -> None:
        try:
            data = conn.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self._drop_tcp(conn)
            return
        with self._lock:
            conn.last_heard_s = time.monotonic()
            self._parse(conn, data)

    def _read_udp(self, endpoint: _UdpEndpoint) -> None:
        for _ in range(256):  # bounded, so one flooding peer cannot starve the TCP clients
            try:
                data, addr = endpoint.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # ICMP errors from an earlier send (port unreachable): not ours to act on
                continue
            with self._lock:
                conn = endpoint.peers.get(addr)
                if conn is None:
                    conn = self._new_conn(endpoint.name, endpoint.sock, addr, tcp=False)
                    endpoint.peers[addr] = conn
                    log.info("udp peer %s heard", conn.key)
                conn.last_heard_s = time.monotonic()
                self._parse(conn, data)
                if conn.rxbuf:  # a datagram carries whole packets: a tail is a truncated one
                    self.stats.bad_packets += 1
                    conn.rxbuf.clear()

    def _flush_tcp(self, conn: _Conn) -> None:
        with self._lock:
            if conn.txbuf:
                try:
                    sent = conn.sock.send(conn.txbuf)
                except BlockingIOError:
                    sent = 0
                except OSError:
                    conn.closed = True
                    sent = 0
                del conn.txbuf[:sent]
        if conn.closed:
            self._drop_tcp(conn)

    def _update_write_interest(self) -> None:
        assert self._selector is not None
        with self._lock:
            conns = [c for c in self._conns.values() if c.tcp]
        for conn in conns:
            if conn.closed:
                self._drop_tcp(conn)
                continue
            want = bool(conn.txbuf)
            if want != conn.writing:
                events = selectors.EVENT_READ | (selectors.EVENT_WRITE if want else 0)
                self._selector.modify(conn.sock, events, ("tcp", conn))
                conn.writing = want

    def _drop_tcp(self, conn: _Conn) -> None:
        with self._lock:
            if self._conns.pop(conn.key, None) is None:
                return
            conn.closed = True
        if self._selector is not None:
            with contextlib.suppress(KeyError, ValueError):
                self._selector.unregister(conn.sock)
        conn.sock.close()
        log.info("tcp client %s disconnected", conn.key)

    def _housekeeping(self, now_s: float) -> None:
        with self._lock:
            for endpoint in self._udp:
                for addr, conn in list(endpoint.peers.items()):
                    if not conn.configured and now_s - conn.last_heard_s > UDP_PEER_TIMEOUT_S:
                        del endpoint.peers[addr]
                        self._conns.pop(conn.key, None)
                        log.info("udp peer %s silent for %.0f s; forgotten", conn.key, UDP_PEER_TIMEOUT_S)
            if self._keys.key is not None:
                self._keys.save_timestamp(self._max_signing_timestamp())

    # --- parsing (I/O thread, under the lock) --------------------------------------------------------

    def _parse(self, conn: _Conn, data: bytes) -> None:
        conn.rxbuf += data
        for msg in take_frames(conn.rxbuf, conn.mav, self.stats):
            self._deliver(conn, msg)

    def _deliver(self, conn: _Conn, msg: mavlink2.MAVLink_message) -> None:
        self.stats.packets_in += 1
        if msg.get_msgId() == mavlink2.MAVLINK_MSG_ID_SETUP_SIGNING:
            self._setup_signing(conn, msg)  # handled here, never passed on, never logged (it holds the key)
            return
        if self._tlog is not None:
            self._tlog_write(bytes(msg.get_msgbuf()))
        self._inbox.append(Received(msg, conn.key, bool(msg.get_signed())))

    def _setup_signing(self, conn: _Conn, msg: mavlink2.MAVLink_setup_signing_message) -> None:
        if msg.target_system not in (0, self.config.sysid) or msg.target_component not in (0, self.config.compid):
            return
        if not conn.secure:
            self.stats.setup_signing_refused += 1
            log.warning("SETUP_SIGNING from %s refused: keys are accepted only from loopback peers", conn.key)
            return
        key = bytes(msg.secret_key)
        new_key = None if key == bytes(len(key)) else key
        try:
            self._keys.replace(new_key, int(msg.initial_timestamp))
        except OSError as exc:
            log.warning("signing key from SETUP_SIGNING is in force but not saved: %s", exc)
        for other in self._conns.values():
            self._apply_signing(other)
        log.info("signing %s by SETUP_SIGNING from %s", "enabled" if new_key else "disabled", conn.key)

    # --- description ---------------------------------------------------------------------------------

    def ports_text(self) -> str:
        """Where the link listens and sends, one line each, for printing at start."""
        cfg = self.config
        lines = [f"MAVLink 2 as sysid {cfg.sysid} compid {cfg.compid} (instance {cfg.instance}):"]
        if cfg.tcp_port is not None:
            host, port = self.tcp_address or (cfg.host, cfg.port(cfg.tcp_port))
            lines.append(
                f"  tcp server {host}:{port}  (MAVProxy --master tcp:{host}:{port}; MAVSDK tcpout://{host}:{port})"
            )
        endpoints = {e.index: e for e in self._udp}
        for index, target in enumerate(cfg.udp_targets):
            endpoint = endpoints.get(index)
            step = target.instance_step
            local = endpoint.sock.getsockname()[:2] if endpoint else (cfg.host, cfg.port(target.local_port, step))
            remote = endpoint.target if endpoint else (target.host, cfg.port(target.port, step))
            label = f"  ({target.label})" if target.label else ""
            lines.append(f"  udp{index} {local[0]}:{local[1]} -> {remote[0]}:{remote[1]}{label}")
        signing = "off"
        if self._keys.key is not None:
            required = ", ".join(sorted(cfg.signing.require)) or "no link"
            signing = f"on (outgoing signed; signatures required on {required})"
        lines.append(f"  signing: {signing}")
        return "\n".join(lines)
