"""Opening the zenoh session every vsbot process uses: listen on the meeting endpoint, or connect to it.

See :mod:`protocol.zenoh_keys` for the topology. In short: peer mode, multicast scouting off; the
first process binds the meeting endpoint (default ``tcp/127.0.0.1:7447``), later ones bind an
ephemeral port on the same host and connect to it; gossip scouting (which travels over those links,
not multicast) then connects every pair directly. A connection that drops is retried, so when the
process holding the endpoint restarts, or another one takes the endpoint over, the others reconnect.
"""

from __future__ import annotations

import json
import logging
import os
import re
import tempfile
import uuid
from dataclasses import dataclass

import zenoh

from protocol.zenoh_keys import DEFAULT_ENDPOINT

log = logging.getLogger(__name__)

ENDPOINT_ENV = "VSBOT_ZENOH_ENDPOINT"
DEFAULT_CONNECT_TIMEOUT_S = 3.0
# Reconnect quickly: a restarted plant or firmware should be back on the bus within a fraction of a
# second, not zenoh's default 1-4 s back-off.
_RETRY = {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2}
_TCP = re.compile(r"^(tcp|tls|quic)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.\-]+):(\d{1,5})$")
_UNIX = re.compile(r"^unixsock-stream/(/.+)$")


class ZenohEndpointError(ValueError):
    """A zenoh endpoint that is malformed, or where nothing can be reached or listened on."""


@dataclass(frozen=True)
class SessionInfo:
    endpoint: str
    role: str  # "listening": this process holds the endpoint; "connected": it joined another's
    listen_endpoint: str


def default_endpoint() -> str:
    """The meeting endpoint: ``$VSBOT_ZENOH_ENDPOINT`` or ``tcp/127.0.0.1:7447``."""
    return os.environ.get(ENDPOINT_ENV) or DEFAULT_ENDPOINT


def check_endpoint(endpoint: str) -> str:
    """``endpoint`` if it is a zenoh locator vsbot can meet on, else :class:`ZenohEndpointError`."""
    match = _TCP.match(endpoint)
    if match:
        port = int(match.group(3))
        if not 1 <= port <= 65535:
            raise ZenohEndpointError(f"zenoh endpoint {endpoint!r}: port {port} is not in 1..65535")
        return endpoint
    if _UNIX.match(endpoint):
        return endpoint
    raise ZenohEndpointError(
        f"malformed zenoh endpoint {endpoint!r}: write it like tcp/127.0.0.1:7447 or unixsock-stream/PATH"
    )


def ephemeral_endpoint(endpoint: str) -> str:
    """Where a process that did not get ``endpoint`` listens: same protocol and host, any free port."""
    match = _TCP.match(endpoint)
    if match:
        return f"{match.group(1)}/{match.group(2)}:0"
    # unixsock-stream: a fresh socket file beside the other ones of this machine.
    path = os.path.join(tempfile.gettempdir(), f"vsbot-zenoh-{os.getpid()}-{uuid.uuid4().hex[:8]}.sock")
    return f"unixsock-stream/{path}"


def session_config(listen: list[str], connect: list[str], connect_timeout_s: float) -> zenoh.Config:
    """The zenoh configuration of a vsbot session (peer mode, no multicast, quick reconnects)."""
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "true")
    # Of two peers that learn of each other by gossip, only the one with the greater zenoh id opens
    # the link. When both opened it at once, the low-latency transport below mixed the two links'
    # streams ("Batch len is invalid"), dropped that transport and never retried it, so two processes
    # that met through a third stayed deaf to each other (about one start in eight, three buses).
    config.insert_json5("scouting/gossip/autoconnect_strategy", '{"peer": {"to_peer": "greater-zid"}}')
    config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("listen/exit_on_failure", "true")
    config.insert_json5("connect/endpoints", json.dumps(connect))
    config.insert_json5("connect/exit_on_failure", "true")
    config.insert_json5("connect/timeout_ms", str(int(connect_timeout_s * 1000)))
    config.insert_json5("connect/retry", json.dumps(_RETRY))
    # Low-latency transport: the sending thread writes to the socket itself instead of handing the
    # message to zenoh's batching TX thread, which halves a CAN round trip here (measured by
    # `vsbot bench bus`). It needs QoS off; zenoh clients with the default configuration still join.
    config.insert_json5("transport/unicast/lowlatency", "true")
    config.insert_json5("transport/unicast/qos/enabled", "false")
    return config


def open_session(
    endpoint: str | None = None, *, connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S
) -> tuple[zenoh.Session, SessionInfo]:
    """A zenoh session on the vsbot mesh that meets at ``endpoint`` (default :func:`default_endpoint`).

    Raises :class:`ZenohEndpointError` when the endpoint is malformed, or when it can neither be
    listened on here nor reached within ``connect_timeout_s``.
    """
    endpoint = check_endpoint(endpoint or default_endpoint())
    try:
        session = zenoh.open(session_config([endpoint], [], connect_timeout_s))
        return session, SessionInfo(endpoint, "listening", endpoint)
    except zenoh.ZError as error:
        # Taken by another process (or not an address of this machine): join whoever holds it.
        log.debug("cannot listen on %s (%s); connecting to it", endpoint, error)
    listen = ephemeral_endpoint(endpoint)
    try:
        session = zenoh.open(session_config([listen], [endpoint], connect_timeout_s))
    except zenoh.ZError as error:
        raise ZenohEndpointError(
            f"zenoh endpoint {endpoint}: nothing answers there and it cannot be listened on here ({_short(error)}); "
            "start a vsbot process on that address, or pass another endpoint"
        ) from None
    return session, SessionInfo(endpoint, "connected", listen)


def _short(error: Exception) -> str:
    text = str(error).strip().splitlines()
    return text[0][:160] if text else type(error).__name__
