"""Loading vsbot.dbc, and the hash that names the protocol version it defines."""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

import cantools

DBC_PATH = Path(__file__).with_name("vsbot.dbc")


@functools.cache
def load_database() -> cantools.database.can.Database:
    """The parsed vsbot.dbc (strict: overlapping signals or frames too short for their signals fail)."""
    return cantools.database.load_file(DBC_PATH, database_format="dbc", strict=True)


@functools.cache
def dbc_sha256() -> str:
    """SHA-256 of vsbot.dbc as hex: recorded with every run so logs name the protocol they used."""
    return hashlib.sha256(DBC_PATH.read_bytes()).hexdigest()


def protocol_hash16() -> int:
    """Low 16 bits of :func:`dbc_sha256`, as the heartbeats' ProtocolHash signal carries it."""
    return int(dbc_sha256(), 16) & 0xFFFF
