"""firmware.common.duration_stats: control-step timing in fixed memory, quantiles within 0.5 % of the exact ones."""

from __future__ import annotations

import random

import pytest

from firmware.common.duration_stats import RESOLUTION, DurationStats


def exact_quantile(samples: list[int], q: float) -> int:
    return sorted(samples)[round(q * (len(samples) - 1))]


def test_quantiles_match_the_sorted_samples_to_the_bucket_width() -> None:
    rng = random.Random(4)
    # a control step's shape: a narrow body near 30 us and a long tail (cache misses, preemption)
    samples = [int(rng.lognormvariate(10.3, 0.15)) for _ in range(20_000)]
    samples += [int(rng.uniform(60_000, 900_000)) for _ in range(300)]
    stats = DurationStats()
    for ns in samples:
        stats.append(ns)
    for q in (0.0, 0.1, 0.5, 0.9, 0.99, 0.999, 1.0):
        exact = exact_quantile(samples, q)
        assert stats.quantile_ns(q) == pytest.approx(exact, rel=RESOLUTION), q
    assert (stats.count, stats.total_ns, stats.max_ns, stats.min_ns) == (
        len(samples),
        sum(samples),
        max(samples),
        min(samples),
    )
    assert stats.last_ns == samples[-1]
    assert len(stats) == len(samples)


def test_equal_samples_report_their_value_and_extremes_are_kept() -> None:
    stats = DurationStats()
    for _ in range(1000):
        stats.append(25_000)
    assert stats.quantile_ns(0.5) == stats.quantile_ns(0.99) == 25_000.0
    stats.append(0)  # a clock that did not advance
    stats.append(50_000_000_000)  # beyond the last bucket's edge: still the max
    assert stats.quantile_ns(0.0) == 0.0
    assert stats.quantile_ns(1.0) == 50_000_000_000.0
    assert stats.max_ns == 50_000_000_000


def test_memory_does_not_grow_with_the_samples() -> None:
    stats = DurationStats()
    buffer = stats._counts
    size = len(buffer)
    for ns in range(1, 200_000, 3):
        stats.append(ns)
    assert stats._counts is buffer and len(stats._counts) == size


def test_no_samples_or_a_bad_quantile_is_an_error() -> None:
    stats = DurationStats()
    assert not stats
    with pytest.raises(ValueError, match="no durations"):
        stats.quantile_ns(0.5)
    stats.append(10)
    with pytest.raises(ValueError, match=r"quantile must lie in \[0, 1\]"):
        stats.quantile_ns(1.5)
