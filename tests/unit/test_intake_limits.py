"""The per-peer token buckets of the MAVLink link, with plain numbers."""

from __future__ import annotations

import pytest

from firmware.common.mavlink.intake_limits import IntakeLimits, TokenBucket


def test_a_bucket_starts_full_refills_at_its_rate_and_never_above_its_burst() -> None:
    bucket = TokenBucket(rate=100.0, burst=10.0, now_s=0.0)
    assert bucket.refill(0.0) == 10.0
    bucket.spend(10)
    assert not bucket.available(0.0)
    assert bucket.refill(0.05) == pytest.approx(5.0)
    assert bucket.refill(10.0) == 10.0  # a long silence earns no more than a burst


def test_overdrawing_costs_time_before_the_next_read() -> None:
    bucket = TokenBucket(rate=200.0, burst=1000.0, now_s=0.0)
    bucket.spend(1300)  # a read held more messages than the bucket had
    assert not bucket.available(0.0)
    assert bucket.seconds_until_available(0.0) == pytest.approx(1.5, abs=1e-3)
    assert not bucket.available(1.49)
    assert bucket.available(1.51)
    assert bucket.seconds_until_available(1.51) == 0.0


def test_time_going_backwards_adds_nothing() -> None:
    bucket = TokenBucket(rate=100.0, burst=10.0, now_s=5.0)
    bucket.spend(5)
    assert bucket.refill(4.0) == 5.0


def test_the_default_limits_hold_a_ground_stations_bursts_whole() -> None:
    limits = IntakeLimits()
    # a 500-item mission upload, a parameter file of every wmr parameter: well inside one burst
    assert limits.message_burst >= 500 + 30
    assert limits.byte_burst >= 500 * 50  # MISSION_ITEM_INT: at most 50 bytes on the wire (MAVLink 2, unsigned)
    # and the inbox holds two peers' bursts
    assert limits.inbox_messages >= 2 * limits.message_burst


@pytest.mark.parametrize(
    "fields",
    [{"messages_per_s": 0}, {"byte_burst": float("inf")}, {"bytes_per_s": float("nan")}, {"inbox_messages": 0}],
)
def test_limits_must_be_positive_and_finite(fields: dict) -> None:
    with pytest.raises(ValueError, match="intake limit"):
        IntakeLimits(**fields)
