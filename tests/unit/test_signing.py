"""Signing fails closed: key files, link names and requirements are checked before anything starts, and a
forged signature cannot move a stream's replay timestamp."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from firmware.common.mavlink.link import LinkConfig, UdpTarget
from firmware.common.mavlink.signing import (
    KeyStore,
    SigningConfig,
    SigningKeyError,
    SigningMAVLink,
    key_from_text,
    parse_link_names,
    read_key_file,
)

KEY = bytes(range(32))


def test_a_hex_key_and_a_passphrase_are_read() -> None:
    assert key_from_text(KEY.hex() + "\n") == KEY
    assert key_from_text(KEY.hex().upper()) == KEY
    assert (
        key_from_text("correct horse battery staple\nsecond line ignored")
        == hashlib.sha256(b"correct horse battery staple").digest()
    )


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        (b"", "empty"),
        (b"  \n\n", "empty"),
        (b"\x00\x01\x02" * 20, "binary"),
        (bytes(range(128, 256)), "binary"),
        (b"ab" * 31, "62 hex digits, not 64"),
        (b"ab" * 33, "66 hex digits, not 64"),
        (b"00" * 32, "all zeros"),
        (b"x" * 5000, "larger than"),
    ],
    ids=["empty", "blank", "nul bytes", "not utf-8", "short hex", "long hex", "zero key", "huge"],
)
def test_an_unusable_key_file_is_one_line_that_says_why(tmp_path: Path, content: bytes, reason: str) -> None:
    path = tmp_path / "k.txt"
    path.write_bytes(content)
    with pytest.raises(SigningKeyError) as error:
        read_key_file(path)
    message = str(error.value)
    assert reason in message and str(path) in message and "\n" not in message
    with pytest.raises(SigningKeyError):
        KeyStore(path)  # the firmware's own check, whatever the CLI did


def test_a_missing_key_file_is_refused(tmp_path: Path) -> None:
    with pytest.raises(SigningKeyError, match="does not exist"):
        KeyStore(tmp_path / "nowhere.txt")
    with pytest.raises(SigningKeyError, match="cannot be read"):
        read_key_file(tmp_path)  # a directory


@pytest.mark.parametrize("text", ["bogus", "tcp,bogus", "udp-1", "tcp,", "TCP", "udp100"])
def test_unknown_link_names_are_refused(text: str) -> None:
    with pytest.raises(SigningKeyError, match="unknown link"):
        parse_link_names(text)
    with pytest.raises(ValueError, match="unknown link"):
        SigningConfig(trust=frozenset(text.split(",")))


def test_known_link_names() -> None:
    assert parse_link_names("tcp, udp0,udp") == {"tcp", "udp0", "udp"}
    assert parse_link_names("*") == {"*"} and parse_link_names("") == frozenset()
    config = SigningConfig(Path("k"), require=frozenset({"udp"}), trust=frozenset({"udp1"}))
    assert config.required_on("udp3") and not config.required_on("tcp")
    assert config.trusted("udp1") and not config.trusted("udp0") and not config.trusted("tcp")


def test_a_requirement_without_a_key_file_is_refused() -> None:
    with pytest.raises(SigningKeyError, match="no key file"):
        SigningConfig(None, require=frozenset({"*"}))


def test_a_udp_output_that_does_not_exist_is_refused() -> None:
    signing = SigningConfig(Path("k"), require=frozenset({"udp2"}))
    with pytest.raises(ValueError, match="no such UDP output"):
        LinkConfig(udp_targets=(UdpTarget("127.0.0.1", 1, 0), UdpTarget("127.0.0.1", 2, 0)), signing=signing)
    LinkConfig(udp_targets=(UdpTarget("127.0.0.1", 1, 0),) * 3, signing=signing)


def test_the_key_store_never_takes_a_zero_key(tmp_path: Path) -> None:
    path = tmp_path / "k.txt"
    path.write_text(KEY.hex())
    store = KeyStore(path)
    with pytest.raises(ValueError):
        store.replace(bytes(32), 0)
    assert store.key == KEY and read_key_file(path) == KEY


def _signed_packet(key: bytes, timestamp: int, link_id: int = 0) -> bytes:
    sender = mavlink2.MAVLink(None, 255, 190)
    sender.signing.secret_key, sender.signing.sign_outgoing = key, True
    sender.signing.timestamp, sender.signing.link_id = timestamp, link_id
    return sender.heartbeat_encode(6, 8, 0, 0, 0).pack(sender)


def test_a_forged_signature_leaves_the_replay_state_alone() -> None:
    receiver = SigningMAVLink(None, 1, 1)
    receiver.signing.secret_key = KEY
    receiver.signing.timestamp = 1000
    assert receiver.decode(bytearray(_signed_packet(KEY, 2000)))._signed
    # a forgery from the far future on the same stream, and one on a made-up stream
    for forged in (_signed_packet(bytes(31) + b"\x01", 10**12), _signed_packet(bytes(31) + b"\x01", 3000, 7)):
        with pytest.raises(mavlink2.MAVError):
            receiver.decode(bytearray(forged))
    assert receiver.signing.stream_timestamps == {(0, 255, 190): 2000}
    assert receiver.decode(bytearray(_signed_packet(KEY, 2001)))._signed  # the genuine stream goes on
