"""Range checks shared by every profile section's ``__post_init__`` (raise ``ConfigError``)."""

from __future__ import annotations

import math

from edgeseg.errors import ConfigError


def check_range(name: str, value: float, lo: float, hi: float) -> None:
    """Raise ``ConfigError`` unless ``lo <= value <= hi`` (and value is finite)."""
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ConfigError(f"{name}: expected a value in [{lo}, {hi}], got {value!r}")


def check_interval(name: str, interval: tuple[float, float], lo: float, hi: float) -> None:
    """Raise ``ConfigError`` unless ``lo <= interval[0] < interval[1] <= hi``."""
    a, b = interval
    if not (math.isfinite(a) and math.isfinite(b) and lo <= a < b <= hi):
        raise ConfigError(
            f"{name}: expected [min, max] with {lo} <= min < max <= {hi}, got {list(interval)}"
        )
