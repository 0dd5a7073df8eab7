"""Stamp-to-receipt latencies of a command stream in a bounded histogram (ROS-free)."""

import math

from ..wire import NS

# 10 us bins up to 10 ms, then one overflow bin.
LATENCY_BIN_NS = 10_000
LATENCY_BINS = 1000


class LatencyHistogram:
    """
    Stamp-to-receipt latencies [ns] in a bounded histogram: 10 us bins, then an overflow.

    Only latencies within 1 s either way are counted: a stamp further off is on another
    clock (sim time, a test's base), not late.  A negative latency (a stamp a little ahead
    of the node clock) counts in the first bin.  A percentile is the upper edge of its bin
    (at most 10 us pessimistic), or the largest latency seen when it falls in the overflow.
    """

    def __init__(self) -> None:
        """Start empty."""
        self.counts = [0] * (LATENCY_BINS + 1)
        self.count = 0
        self.max_ns = 0

    def add(self, latency_ns: int) -> None:
        """Count one latency (well under a microsecond: this runs for every setpoint)."""
        if not -NS <= latency_ns <= NS:
            return
        index = latency_ns // LATENCY_BIN_NS
        if index < 0:
            index = 0
        elif index > LATENCY_BINS:
            index = LATENCY_BINS
        self.counts[index] += 1
        self.count += 1
        if latency_ns > self.max_ns:
            self.max_ns = latency_ns

    def percentile_ms(self, q: float) -> float:
        """Return the q-th percentile (0 < q <= 100) in ms; nan before any latency."""
        if not self.count:
            return math.nan
        rank = q / 100.0 * self.count
        total = 0
        for index, n in enumerate(self.counts):
            total += n
            if n and total >= rank:
                if index == LATENCY_BINS:
                    break
                return (index + 1) * LATENCY_BIN_NS * 1e-6
        return self.max_ns * 1e-6

    def to_dict(self) -> dict:
        """Return p50 and p99 [ms] (the keys of stats() and of the diagnostics)."""
        return {'latency_p50_ms': self.percentile_ms(50.0),
                'latency_p99_ms': self.percentile_ms(99.0)}
