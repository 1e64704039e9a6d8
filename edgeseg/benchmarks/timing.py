"""The one timing helper every benchmark uses: median wall time after a warm-up call."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def median_seconds(fn: Callable[[], T], repeats: int) -> tuple[T, float]:
    """(last result, median wall time in seconds) of ``fn`` over ``repeats`` calls after one
    untimed warm-up call (first-call costs: thread pools, allocations, lazy imports)."""
    result = fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return result, statistics.median(times)
