"""What the front-to-back bag scanners share: ``BagError``, ``RawMessage``, exact reads."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import BinaryIO

from edgeseg.errors import InputError


class BagError(InputError):
    """A bag that cannot be read (any further): damaged, truncated, or not a bag."""


@dataclass(frozen=True)
class RawMessage:
    """One message record: topic, ROS 2-style type name, log time (ns), serialized bytes."""

    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes


def read_exact(src: BinaryIO, size: int, what: str) -> bytes:
    """``size`` bytes of ``what`` or a ``BagError`` saying the file is cut short."""
    data = src.read(size)
    if len(data) != size:
        raise BagError(f"expected {size} bytes of {what}, got {len(data)} (the bag is cut short)")
    return data


def scan_topics(scan: Callable[[], Iterator[RawMessage]]) -> tuple[dict[str, str],
                                                                  BagError | None]:
    """Topic → type of a bag by one streaming pass of ``scan``, and the damage that ended it
    (None: it read to the end)."""
    topics: dict[str, str] = {}
    try:
        for message in scan():
            topics.setdefault(message.topic, message.msgtype)
    except BagError as err:
        return topics, err
    return topics, None
