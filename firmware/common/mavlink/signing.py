"""MAVLink 2 message signing for the firmware's links: the key, its file, who must sign, who may set the key.

The vehicle has one secret key (32 bytes) shared by all its links. ``SigningConfig.require`` names the links
whose input must be signed (off by default: MAVSDK cannot sign); with a key, everything the vehicle sends is
signed, and links that do not require signatures still accept unsigned input. Unsigned RADIO_STATUS is
accepted everywhere (radios cannot sign). Verification is pymavlink's (``MAVLink.signing``), in
:class:`SigningMAVLink`, which also keeps a forged packet from moving a stream's replay timestamp.

**Fails closed.** A key file that is missing, empty, binary, hex of the wrong length or all zeros, an
unknown link name, or a required link without a key file: :class:`SigningKeyError` / ``ValueError`` at
start, never a vehicle that runs unsigned. Key file text, first line: 64 hex digits (the key), or a
passphrase with at least one non-hex character (key = SHA-256 of its UTF-8, as MAVProxy's ``signing setup``
and QGroundControl derive it).

**SETUP_SIGNING** (it carries the new key in clear) is accepted only from a loopback peer, and only when the
packet is signed with the key in force or arrives on a link listed in ``SigningConfig.trust``; with no key
in force only a trusted link can set one. A zero key (MAVLink's "disable signing") is always refused:
signing is switched off by restarting without a key file. An accepted key replaces the file (hex, mode
0600, atomic write); without a key file it holds until the firmware stops. The signing timestamp (10 µs
units since 2015-01-01 UTC) is kept in ``<key file>.timestamp``, written about once a minute, so that after a
restart the vehicle never signs with an older timestamp than before. The key is never logged.
"""

from __future__ import annotations

import hashlib
import ipaddress
import logging
import re
import time
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

from firmware.common.mavlink.param_store import atomic_write_bytes

log = logging.getLogger(__name__)

SIGNING_EPOCH_UNIX_S = 1420070400  # 2015-01-01 00:00:00 UTC, MAVLink's signing epoch
KEY_LEN = 32
KEY_FILE_MAX_BYTES = 4096  # a key file is one line; a larger one is not a key file
TIMESTAMP_SAVE_PERIOD_S = 60.0
MSG_ID_RADIO_STATUS = mavlink2.MAVLINK_MSG_ID_RADIO_STATUS
MSG_ID_SETUP_SIGNING = mavlink2.MAVLINK_MSG_ID_SETUP_SIGNING
_HEX = re.compile(r"[0-9a-fA-F]+")
_LINK_NAME = re.compile(r"\*|tcp|udp|udp(0|[1-9][0-9]?)")
LINK_NAMES_HELP = "tcp (every TCP client), udp (every UDP output), udp0, udp1, ... (one UDP output) or * (all)"


class SigningKeyError(ValueError):
    """The key file or the signing options cannot be used; the message says why and what to do."""


def signing_timestamp_now(unix_s: float | None = None) -> int:
    """MAVLink signing timestamp of wall time ``unix_s`` (default now): 10 µs units since 2015-01-01."""
    unix_s = time.time() if unix_s is None else unix_s
    return max(0, int((unix_s - SIGNING_EPOCH_UNIX_S) * 100_000))


def key_from_text(text: str) -> bytes:
    """The 32-byte key a key file's text names (see the module docstring); SigningKeyError when it names none."""
    if any(ord(c) < 32 and c not in "\t\r\n" for c in text):
        raise SigningKeyError("it holds binary data, not text")
    first = text.strip().splitlines()[0].strip() if text.strip() else ""
    if not first:
        raise SigningKeyError("it is empty")
    if _HEX.fullmatch(first):
        if len(first) != 2 * KEY_LEN:
            raise SigningKeyError(
                f"it holds {len(first)} hex digits, not {2 * KEY_LEN} (a passphrase needs a character that is "
                "not a hex digit)"
            )
        key = bytes.fromhex(first)
    else:
        key = hashlib.sha256(first.encode("utf-8")).digest()
    if key == bytes(KEY_LEN):
        raise SigningKeyError("its key is all zeros (no key): to run unsigned, start without a key file")
    return key


def read_key_file(path: Path) -> bytes:
    """The key in ``path``; SigningKeyError (one line: what is wrong and what to do) when there is none."""
    fix = f"write 64 hex digits (e.g. 'openssl rand -hex 32 > {path}') or a passphrase in it"
    try:
        with path.open("rb") as file:
            data = file.read(KEY_FILE_MAX_BYTES + 1)
    except FileNotFoundError:
        raise SigningKeyError(f"signing key file {path} does not exist: {fix}") from None
    except OSError as exc:
        raise SigningKeyError(f"signing key file {path} cannot be read ({exc.strerror or exc}): {fix}") from None
    try:
        if len(data) > KEY_FILE_MAX_BYTES:
            raise SigningKeyError(f"it is larger than {KEY_FILE_MAX_BYTES} bytes")
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            raise SigningKeyError("it holds binary data, not text") from None
        return key_from_text(text)
    except SigningKeyError as exc:
        raise SigningKeyError(f"signing key file {path} is unusable: {exc}; {fix}") from None


def parse_link_names(text: str) -> frozenset[str]:
    """Comma-separated link names (``LINK_NAMES_HELP``) as a set; SigningKeyError for an unknown one."""
    names = [name.strip() for name in text.split(",")] if text.strip() else []
    for name in names:
        if not _LINK_NAME.fullmatch(name):
            raise SigningKeyError(f"unknown link {name!r}: links are {LINK_NAMES_HELP}")
    return frozenset(names)


def udp_index(link_name: str) -> int | None:
    """N for ``udpN``, else None."""
    return int(link_name[3:]) if link_name.startswith("udp") and link_name[3:].isdigit() else None


def is_secure_address(host: str) -> bool:
    """True for a loopback peer: the only place SETUP_SIGNING (which carries the key in clear) may come from."""
    try:
        return ipaddress.ip_address(host.split("%")[0]).is_loopback
    except ValueError:
        return False


def _matches(names: frozenset[str], link_name: str) -> bool:
    kind = link_name.rstrip("0123456789")
    return bool({"*", link_name, kind} & names)


@dataclass(frozen=True)
class SigningConfig:
    """Signing options of a :class:`~firmware.common.mavlink.link.MavlinkLink`.

    ``key_path``: the key file (module docstring; it must exist and hold a key); None = no key unless a
    trusted link sets one. ``require``: link names whose input must be signed (``LINK_NAMES_HELP``); needs
    a key file. ``trust``: link names on which SETUP_SIGNING is accepted without a signature (from a
    loopback peer): the way to set the first key at run time, or a new one without knowing the old.
    ValueError (SigningKeyError) for an unknown name or a requirement without a key file.
    """

    key_path: Path | None = None
    require: frozenset[str] = frozenset()
    trust: frozenset[str] = frozenset()

    def __post_init__(self) -> None:
        for option in ("require", "trust"):
            names = frozenset(getattr(self, option))
            object.__setattr__(self, option, names)
            for name in names:
                if not _LINK_NAME.fullmatch(name):
                    raise SigningKeyError(f"unknown link {name!r}: links are {LINK_NAMES_HELP}")
        if self.require and self.key_path is None:
            raise SigningKeyError(
                f"signatures are required on {', '.join(sorted(self.require))} but there is no key file: "
                "give one (--signing-key FILE) or require none"
            )

    def required_on(self, link_name: str) -> bool:
        return _matches(self.require, link_name)

    def trusted(self, link_name: str) -> bool:
        return _matches(self.trust, link_name)


def setup_signing_refusal(key: bytes, *, loopback: bool, signed: bool, trusted: bool) -> str:
    """Why a SETUP_SIGNING carrying ``key`` must be refused ("" = accept it): from a ``loopback`` peer,
    ``signed`` with the key in force or on a ``trusted`` link, and never a zero key."""
    if not loopback:
        return "keys are accepted only from loopback peers (the key travels in clear)"
    if not (signed or trusted):
        return "it is not signed with the key in force and its link is not trusted"
    if len(key) != KEY_LEN or key == bytes(KEY_LEN):
        return "a zero key would switch signing off; to run unsigned, restart without a key file"
    return ""


class SigningMAVLink(mavlink2.MAVLink):
    """pymavlink's codec, whose signature check leaves the replay state alone when a signature is false.

    pymavlink records a stream's timestamp before it compares the signature, so one forged packet with a
    timestamp in the future would make every genuine packet of that stream "old", and forged packets of
    made-up streams would grow its table without bound.
    """

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        streams = self.signing.stream_timestamps
        stream_key = (msgbuf[-13], srcSystem, srcComponent)
        before = streams.get(stream_key)
        if super().check_signature(msgbuf, srcSystem, srcComponent):
            return True
        if before is None:
            streams.pop(stream_key, None)
        else:
            streams[stream_key] = before
        return False


class KeyStore:
    """The vehicle's signing key and timestamp, loaded from and saved to ``SigningConfig.key_path``."""

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self.key: bytes | None = None if path is None else read_key_file(path)
        self.timestamp = signing_timestamp_now()
        self._saved_at_s = time.monotonic()
        stamp_path = self._timestamp_path()
        if stamp_path is not None and stamp_path.exists():
            try:
                self.timestamp = max(self.timestamp, int(stamp_path.read_text().strip()))
            except (OSError, ValueError):
                log.warning("signing timestamp file %s is unreadable; using the clock", stamp_path)

    def _timestamp_path(self) -> Path | None:
        return None if self.path is None else self.path.with_name(self.path.name + ".timestamp")

    def replace(self, key: bytes, timestamp: int) -> None:
        """A new key from an accepted SETUP_SIGNING, in force at once and persisted when there is a key file
        (OSError when it could not be written: the key is in force all the same). Never a zero key."""
        if len(key) != KEY_LEN or key == bytes(KEY_LEN):
            raise ValueError("a signing key is 32 bytes, not all zero")
        self.key = key
        self.timestamp = max(self.timestamp, timestamp)
        if self.path is not None:
            atomic_write_bytes(self.path, (key.hex() + "\n").encode("ascii"), mode=0o600)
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
