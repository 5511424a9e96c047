"""Durations of a step that repeats for as long as a process runs, kept in fixed memory.

The firmware times every control step (1 kHz) and reports p50/p99 when it stops; a real-time run lasts
as long as its user wants, so keeping every sample grew the process by 8 bytes a tick (0.5 MB a minute,
0.7 GB a day). :class:`DurationStats` keeps the count, the sum, the last, the smallest and the largest
sample exactly, and counts the samples in log-spaced buckets (each 0.5 % wide, 4,617 from 1 ns to 10 s, 36 KiB):
a quantile is then known to within 0.5 % of its value, which is finer than the run-to-run spread of any
timing on a shared machine.
"""

from __future__ import annotations

import math
from array import array

RESOLUTION = 0.005  # a bucket's width relative to its lower edge
_LOG_BASE = math.log1p(RESOLUTION)
_MAX_NS = 10_000_000_000  # 10 s: longer samples share the last bucket (they still count in max_ns)
_BUCKETS = int(math.log(_MAX_NS) / _LOG_BASE) + 1


class DurationStats:
    """Count, sum, last, max and quantiles of durations in nanoseconds (``append`` one per step)."""

    def __init__(self) -> None:
        self._counts = array("q", bytes(8 * _BUCKETS))
        self.count = 0
        self.total_ns = 0
        self.last_ns = 0
        self.max_ns = 0
        self.min_ns = 0

    def append(self, duration_ns: int) -> None:
        index = min(int(math.log(duration_ns) / _LOG_BASE), _BUCKETS - 1) if duration_ns > 1 else 0
        self._counts[index] += 1
        if self.count == 0 or duration_ns < self.min_ns:
            self.min_ns = duration_ns
        self.count += 1
        self.total_ns += duration_ns
        self.last_ns = duration_ns
        if duration_ns > self.max_ns:
            self.max_ns = duration_ns

    def __len__(self) -> int:
        return self.count

    def quantile_ns(self, q: float) -> float:
        """The sample of rank ``round(q (count - 1))`` in sorted order (q 0.5: the median), to 0.5 %.

        The smallest and the largest sample are exact; between them the value is its bucket's geometric
        middle, held within those two (so a run of equal samples reports that value). ValueError with no
        samples or q outside [0, 1].
        """
        if not 0.0 <= q <= 1.0:
            raise ValueError(f"quantile must lie in [0, 1], not {q}")
        if self.count == 0:
            raise ValueError("no durations recorded")
        rank = round(q * (self.count - 1))
        if rank == 0:
            return float(self.min_ns)
        if rank == self.count - 1:
            return float(self.max_ns)
        seen = 0
        for index, count in enumerate(self._counts):
            seen += count
            if seen > rank:
                middle = math.exp((index + 0.5) * _LOG_BASE)
                return min(max(middle, float(self.min_ns)), float(self.max_ns))
        return float(self.max_ns)  # not reached: the counts sum to count
