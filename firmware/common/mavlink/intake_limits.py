"""How much MAVLink input one peer may send: token buckets on messages and bytes, and the link's caps.

A flooding ground station (or anyone on the port) must cost the firmware little: the link's I/O thread
refuses a peer's input *before* parsing it once the peer's buckets are empty (a UDP datagram is dropped and
counted; a TCP client is not read until its buckets refill, so TCP's flow control slows the sender and
nothing of it is lost). The rates are far above what a ground station sends (QGroundControl, MAVProxy and
MAVSDK send tens of messages a second; a parameter list, a ``param load`` or a 500-item mission upload
are bursts of at most about a thousand messages, which the burst sizes hold whole).

:class:`TokenBucket` is pure (time is passed in), so it is tested with plain numbers.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class IntakeLimits:
    """Per-peer rates and the link's bounds (a field of ``LinkConfig``).

    ``messages_per_s``/``message_burst``: sustained rate and bucket size in messages, per peer.
    ``bytes_per_s``/``byte_burst``: the same in bytes (parsing costs per byte too, and garbage has no
    messages to count). ``inbox_messages``: parsed messages waiting for the firmware loop, all peers
    together; beyond it new ones are dropped and counted. ``udp_peers``: UDP peers remembered per output
    (the configured target included); datagrams from further addresses are dropped and counted until
    one is forgotten. ``tcp_clients``: TCP clients at once; further ones are closed at once.
    """

    messages_per_s: float = 200.0
    message_burst: float = 1000.0
    bytes_per_s: float = 100_000.0
    byte_burst: float = 100_000.0
    inbox_messages: int = 2000
    udp_peers: int = 32
    tcp_clients: int = 32

    def __post_init__(self) -> None:
        for name in ("messages_per_s", "message_burst", "bytes_per_s", "byte_burst"):
            value = getattr(self, name)
            if not value > 0 or value == float("inf"):
                raise ValueError(f"intake limit {name} = {value!r} must be a positive finite number")
        for name in ("inbox_messages", "udp_peers", "tcp_clients"):
            if getattr(self, name) < 1:
                raise ValueError(f"intake limit {name} = {getattr(self, name)!r} must be at least 1")

    def buckets(self, now_s: float) -> tuple[TokenBucket, TokenBucket]:
        """A new peer's (messages, bytes) buckets, full."""
        return (
            TokenBucket(self.messages_per_s, self.message_burst, now_s),
            TokenBucket(self.bytes_per_s, self.byte_burst, now_s),
        )


class TokenBucket:
    """``rate`` tokens per second up to ``burst``; spending may overdraw (a datagram's messages are known
    only once it is parsed), and while the balance is not positive :meth:`available` says no.
    """

    __slots__ = ("burst", "rate", "tokens", "updated_s")

    def __init__(self, rate: float, burst: float, now_s: float) -> None:
        self.rate, self.burst = rate, burst
        self.tokens = burst
        self.updated_s = now_s

    def refill(self, now_s: float) -> float:
        """Add what accrued since the last call (never above ``burst``); returns the balance."""
        elapsed = now_s - self.updated_s
        if elapsed > 0:
            self.tokens = min(self.burst, self.tokens + elapsed * self.rate)
            self.updated_s = now_s
        return self.tokens

    def available(self, now_s: float) -> bool:
        return self.refill(now_s) > 0

    def spend(self, amount: float) -> None:
        self.tokens -= amount

    def seconds_until_available(self, now_s: float) -> float:
        """How long until the balance is positive again (0 when it is)."""
        tokens = self.refill(now_s)
        return 0.0 if tokens > 0 else (-tokens / self.rate) + 1e-4
