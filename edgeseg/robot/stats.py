"""``LatencyStats``: count, mean, percentiles and max of a stream of durations in bounded memory."""

from __future__ import annotations

from collections import deque

import numpy as np


class LatencyStats:
    """Accumulate durations (milliseconds). Mean, max and count cover every sample;
    percentiles cover the last ``window`` samples (memory stays bounded on long runs)."""

    def __init__(self, window: int = 10_000) -> None:
        self.count = 0
        self.total_ms = 0.0
        self.max_ms = 0.0
        self._recent: deque[float] = deque(maxlen=window)

    def add(self, ms: float) -> None:
        """Record one duration in milliseconds."""
        self.count += 1
        self.total_ms += ms
        self.max_ms = max(self.max_ms, ms)
        self._recent.append(ms)

    @property
    def mean_ms(self) -> float:
        """Mean over all samples (0 when empty)."""
        return self.total_ms / self.count if self.count else 0.0

    def percentile_ms(self, q: float) -> float:
        """The ``q``-th percentile (0..100) of the recent window (0 when empty)."""
        return float(np.percentile(np.fromiter(self._recent, float), q)) if self._recent else 0.0

    def to_dict(self) -> dict[str, float | int]:
        """count, total_ms, mean_ms, p50_ms, p95_ms, max_ms."""
        return {"count": self.count, "total_ms": round(self.total_ms, 3),
                "mean_ms": round(self.mean_ms, 3), "p50_ms": round(self.percentile_ms(50), 3),
                "p95_ms": round(self.percentile_ms(95), 3), "max_ms": round(self.max_ms, 3)}
