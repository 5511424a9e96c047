"""MAVLink 2 message signing for the firmware's links: the key, its file, and who must sign.

The vehicle has one secret key (32 bytes) shared by all its links; whether a link *requires* signed input
is a per-link choice (``SigningConfig.require``), off by default because MAVSDK cannot sign at all
(checklist §10). With a key, everything the vehicle sends is signed; links that do not require signatures
still accept unsigned input (MAVSDK ignores signatures it cannot check). Unsigned RADIO_STATUS is accepted
everywhere (it comes from radios, which cannot sign).

Verification is pymavlink's own (``MAVLink.signing``: key, timestamp, ``allow_unsigned_callback``); this
module only decides the policy and keeps the key file.

**Key file** (``SigningConfig.key_path``), text:

- 64 hexadecimal digits: the key itself;
- anything else on the first line: a passphrase; the key is SHA-256(passphrase, UTF-8), as MAVProxy's
  ``signing setup PASSPHRASE`` and QGroundControl derive it;
- 64 zeros: signing disabled (what an all-zero SETUP_SIGNING leaves behind).

A SETUP_SIGNING is accepted only from a loopback peer, and on a link that requires signatures while a key
is in force it must itself be signed with that key (so nobody can replace a key without knowing it). It
replaces the file with the new key in hex (mode 0600, atomic write).
The signing timestamp (10 µs units since 2015-01-01 UTC) is kept beside it in ``<key file>.timestamp``
and written about once a minute, so that after a restart the vehicle never signs with a timestamp older
than one it used before (replay protection); on start the timestamp is max(stored, clock). The key is
never logged.
"""

from __future__ import annotations

import hashlib
import ipaddress
import logging
import re
import time
from dataclasses import dataclass
from pathlib import Path

from firmware.mavlink.param_store import atomic_write_bytes

log = logging.getLogger(__name__)

SIGNING_EPOCH_UNIX_S = 1420070400  # 2015-01-01 00:00:00 UTC, MAVLink's signing epoch
KEY_LEN = 32
TIMESTAMP_SAVE_PERIOD_S = 60.0
_HEX_KEY = re.compile(r"[0-9a-fA-F]{64}")
MSG_ID_RADIO_STATUS = 109


class SigningKeyError(Exception):
    """The key file cannot be used; the message says why and what to do."""


def signing_timestamp_now(unix_s: float | None = None) -> int:
    """MAVLink signing timestamp of wall time ``unix_s`` (default now): 10 µs units since 2015-01-01."""
    unix_s = time.time() if unix_s is None else unix_s
    return max(0, int((unix_s - SIGNING_EPOCH_UNIX_S) * 100_000))


def key_from_text(text: str) -> bytes | None:
    """The 32-byte key a key file's text names (hex or passphrase); None when it is all zeros (disabled)."""
    first = text.strip().splitlines()[0].strip() if text.strip() else ""
    if not first:
        raise SigningKeyError("empty")
    key = bytes.fromhex(first) if _HEX_KEY.fullmatch(first) else hashlib.sha256(first.encode("utf-8")).digest()
    return None if key == bytes(KEY_LEN) else key


def is_secure_address(host: str) -> bool:
    """True for a loopback peer: the only place SETUP_SIGNING (which carries the key in clear) may come from."""
    try:
        return ipaddress.ip_address(host.split("%")[0]).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class SigningConfig:
    """Signing options of a :class:`~firmware.mavlink.link.MavlinkLink`.

    ``key_path``: the key file (see the module docstring); None = no key until a SETUP_SIGNING arrives,
    and then it is not persisted. A missing file is the same as no key (and is created by SETUP_SIGNING).
    ``require``: link names whose input must be signed: ``"tcp"`` (every TCP client), ``"udp"`` (every
    UDP output), ``"udp0"``, ``"udp1"``, ... (one UDP output, in ``LinkConfig.udp_targets`` order), or
    ``"*"`` (all). Without a key nothing can be checked, so nothing is refused (a warning says so).
    """

    key_path: Path | None = None
    require: frozenset[str] = frozenset()

    def required_on(self, link_name: str) -> bool:
        kind = link_name.rstrip("0123456789")
        return bool({"*", link_name, kind} & set(self.require))


class KeyStore:
    """The vehicle's signing key and timestamp, loaded from and saved to ``SigningConfig.key_path``."""

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self.key: bytes | None = None
        self.timestamp = signing_timestamp_now()
        self._saved_at_s = time.monotonic()
        if path is None:
            return
        if path.exists():
            try:
                self.key = key_from_text(path.read_text(encoding="utf-8"))
            except (OSError, UnicodeDecodeError, SigningKeyError) as exc:
                raise SigningKeyError(
                    f"signing key file {path} is unusable ({exc}): write 64 hex digits or a passphrase in it"
                ) from None
        stamp_path = self._timestamp_path()
        if stamp_path is not None and stamp_path.exists():
            try:
                self.timestamp = max(self.timestamp, int(stamp_path.read_text().strip()))
            except (OSError, ValueError):
                log.warning("signing timestamp file %s is unreadable; using the clock", stamp_path)

    def _timestamp_path(self) -> Path | None:
        return None if self.path is None else self.path.with_name(self.path.name + ".timestamp")

    def replace(self, key: bytes | None, timestamp: int) -> None:
        """A new key (None: disable) from SETUP_SIGNING; persisted at once when there is a key file."""
        self.key = key
        self.timestamp = max(self.timestamp, timestamp)
        if self.path is not None:
            text = (key or bytes(KEY_LEN)).hex() + "\n"
            atomic_write_bytes(self.path, text.encode("ascii"), mode=0o600)
            self.save_timestamp(self.timestamp, force=True)

    def save_timestamp(self, timestamp: int, *, force: bool = False) -> None:
        """Persist ``timestamp`` (at most once per TIMESTAMP_SAVE_PERIOD_S unless ``force``)."""
        self.timestamp = max(self.timestamp, timestamp)
        stamp_path = self._timestamp_path()
        now_s = time.monotonic()
        if stamp_path is None or self.key is None:
            return
        if not force and now_s - self._saved_at_s < TIMESTAMP_SAVE_PERIOD_S:
            return
        self._saved_at_s = now_s
        try:
            atomic_write_bytes(stamp_path, f"{self.timestamp}\n".encode("ascii"), mode=0o600)
        except OSError as exc:
            log.warning("signing timestamp not saved to %s: %s", stamp_path, exc)
