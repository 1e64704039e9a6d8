"""Progress bars that never make tqdm a requirement: the runtime core (``pip install .``) runs
``edgeseg eval`` without it; with the ``train`` or ``data`` extra a tqdm bar is drawn."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")


def progress(items: Iterable[T], *, enabled: bool, desc: str, unit: str = "it",
             total: int | None = None) -> Iterable[T] | Iterator[T]:
    """``items`` wrapped in a tqdm bar when ``enabled`` and tqdm is installed, else as is."""
    if not enabled:
        return items
    try:
        from tqdm import tqdm
    except ImportError:  # optional: no bar rather than a crash after the work is done
        return items
    return tqdm(items, desc=desc, unit=unit, total=total)
