"""Quantiles of a long stream of durations in fixed memory (``docs/design.md`` §5).

The emulator times every estimate (clock → estimate latency) and every slot (pacing error) of
runs that may last days; keeping each value would grow its memory with the run. A
:class:`LogHistogram` counts them in logarithmic bins instead (as HdrHistogram does): fixed
memory, and a quantile known to within half a bin -- 0.6 % of the value with the default 200
bins per decade.
"""

from __future__ import annotations

import math

import numpy as np


class LogHistogram:
    """Counts of non-negative values in logarithmic bins, with their count, sum and maximum.

    Parameters
    ----------
    low, high : float
        Values below ``low`` count in the first bin, above ``high`` in the last; both > 0.
    per_decade : int
        Bins per factor of ten: a quantile is within a factor ``10 ** (0.5 / per_decade)``
        of the exact one (the bin's geometric centre is returned).
    """

    def __init__(self, low: float = 1e-6, high: float = 1e3, per_decade: int = 200) -> None:
        if not 0 < low < high or per_decade < 1:
            raise ValueError(f"need 0 < low < high and per_decade >= 1, got {low}, {high}")
        self.low, self.per_decade = low, per_decade
        self.bins = math.ceil(math.log10(high / low) * per_decade)
        self.counts = np.zeros(self.bins, dtype=np.int64)
        self.count = 0
        self.total = 0.0
        self.max = 0.0

    def add(self, value: float) -> None:
        """Count one value (negative values count as their magnitude)."""
        value = abs(float(value))
        k = 0 if value <= self.low else int(math.log10(value / self.low) * self.per_decade)
        self.counts[min(k, self.bins - 1)] += 1
        self.count += 1
        self.total += value
        self.max = max(self.max, value)

    def merge(self, other: LogHistogram) -> None:
        """Add the values counted by ``other`` (of the same bins)."""
        if (other.low, other.per_decade, other.bins) != (self.low, self.per_decade, self.bins):
            raise ValueError("histograms of different bins")
        self.counts += other.counts
        self.count += other.count
        self.total += other.total
        self.max = max(self.max, other.max)

    def __len__(self) -> int:
        return self.count

    def quantile(self, q: float) -> float:
        """The ``q``-quantile (0 <= q <= 1): the geometric centre of the bin that holds it
        (the maximum if that is smaller); NaN when empty."""
        if not 0.0 <= q <= 1.0:
            raise ValueError(f"q must be in [0, 1], got {q}")
        if self.count == 0:
            return math.nan
        rank = max(1, math.ceil(q * self.count))
        k = int(np.searchsorted(np.cumsum(self.counts), rank))
        centre = self.low * 10 ** ((k + 0.5) / self.per_decade)
        return min(centre, self.max)

    def summary(self, scale: float = 1.0) -> dict[str, float | int]:
        """Median, p99 and max (times ``scale``, e.g. 1e3 for ms) and the count."""
        return {
            "median": self.quantile(0.5) * scale,
            "p99": self.quantile(0.99) * scale,
            "max": self.max * scale,
            "count": self.count,
        }
