"""Approximate-time pairing of messages from several topics, as ROS pairs them.

``ApproximateTimeSynchronizer`` follows ``message_filters.ApproximateTimeSynchronizer``
(the Python class of ROS 1 and ROS 2) step by step, so a bag replays into the same sets a
live ROS node would have seen:

1. A message goes into its topic's queue, keyed by its header stamp (a second message with
   the same stamp replaces the first). A queue longer than ``queue_size`` drops its oldest
   stamp.
2. For every *other* topic, candidates are the queued stamps within ``slop`` of the new
   message (``|Δ| <= slop``), nearest first. No candidate on some topic: no set.
3. Combinations are tried in that order (``itertools.product`` of the sorted candidate
   lists); the first whose spread ``max - min`` is strictly below ``slop`` is emitted and all
   its messages leave their queues. At most one set per arrival.

So pairing is greedy at arrival time: a message pairs with the nearest partner already
queued, even if a closer one arrives later. Each message is used at most once. Messages that
leave a queue unpaired (pushed out, replaced, or left at the end) are counted as unmatched.
Stamps are integer nanoseconds (no float rounding at the slop boundary).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any

from edgeseg.errors import InputError


@dataclass
class SyncCounts:
    """Per-topic tallies: ``received``, ``matched``, ``evicted`` (pushed out of a full queue or
    replaced by a message with the same stamp), and ``pending`` (still queued)."""

    received: list[int]
    matched: list[int]
    evicted: list[int]
    pending: list[int] = field(default_factory=list)

    @property
    def unmatched(self) -> int:
        """Messages that never made it into a set (evicted + still pending)."""
        return sum(self.evicted) + sum(self.pending)


class ApproximateTimeSynchronizer:
    """Pair messages of ``topics`` topics whose stamps lie within ``slop_ns``.

    ``add(i, stamp_ns, message)`` returns the emitted set (a tuple with one message per
    topic, in topic order) or None. ``queue_size``: messages kept per topic while waiting.
    """

    def __init__(self, topics: int, *, slop_ns: int, queue_size: int = 10) -> None:
        if topics < 2:
            raise InputError(f"synchroniser: expected at least 2 topics, got {topics}")
        if slop_ns < 0:
            raise InputError(f"slop: expected a non-negative duration, got {slop_ns} ns")
        if queue_size < 1:
            raise InputError(f"queue size: expected at least 1, got {queue_size}")
        self.slop_ns = int(slop_ns)
        self.queue_size = int(queue_size)
        # dicts keep insertion order: ties in |Δ| are broken by arrival, as in ROS.
        self.queues: list[dict[int, Any]] = [{} for _ in range(topics)]
        self._received = [0] * topics
        self._matched = [0] * topics
        self._evicted = [0] * topics

    def add(self, index: int, stamp_ns: int, message: Any) -> tuple[Any, ...] | None:
        """Queue ``message`` of topic ``index`` stamped ``stamp_ns``; emit a set if one forms."""
        stamp = int(stamp_ns)
        queue = self.queues[index]
        self._received[index] += 1
        if stamp in queue:
            self._evicted[index] += 1  # replaced in place, as a dict assignment does in ROS
        queue[stamp] = message
        while len(queue) > self.queue_size:
            del queue[min(queue)]
            self._evicted[index] += 1
        candidates: list[list[int]] = []
        for other, other_queue in enumerate(self.queues):
            if other == index:
                continue
            near = [(s, abs(s - stamp)) for s in other_queue if abs(s - stamp) <= self.slop_ns]
            if not near:
                return None
            near.sort(key=lambda item: item[1])  # stable: arrival order breaks ties
            candidates.append([s for s, _ in near])
        for combination in itertools.product(*candidates):
            stamps = list(combination)
            stamps.insert(index, stamp)
            if max(stamps) - min(stamps) < self.slop_ns:
                matched = tuple(q.pop(s) for q, s in zip(self.queues, stamps))
                for i in range(len(self.queues)):
                    self._matched[i] += 1
                return matched
        return None

    def counts(self) -> SyncCounts:
        """The tallies so far (``pending``: messages still waiting in the queues)."""
        return SyncCounts(list(self._received), list(self._matched), list(self._evicted),
                          [len(q) for q in self.queues])


def pair_stamps(streams: list[list[int]], *, slop_ns: int, queue_size: int = 10
                ) -> list[tuple[int, ...]]:
    """The sets ``ApproximateTimeSynchronizer`` emits when the messages of ``streams`` (one
    list of stamps per topic) arrive in global stamp order (ties: lower topic index first).
    A convenience for tests and tools: each set is a tuple of stamps, one per topic."""
    arrivals: list[tuple[int, int]] = sorted(
        ((s, i) for i, stream in enumerate(streams) for s in stream))
    sync = ApproximateTimeSynchronizer(len(streams), slop_ns=slop_ns, queue_size=queue_size)
    out = []
    for stamp, index in arrivals:
        emitted = sync.add(index, stamp, stamp)
        if emitted is not None:
            out.append(emitted)
    return out
