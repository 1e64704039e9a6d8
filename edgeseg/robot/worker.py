"""``LiveWorker``: segment frames on a background thread without ever building a backlog.

A camera delivers frames at its rate whatever the segmenter's speed. The worker keeps a
bounded queue (``queue_size``, default 1) and drops the *oldest* waiting frame when a new one
arrives at a full queue, so the next frame segmented is always the newest one and a slow
frame costs at most one frame of staleness. The runtime's ``Segmenter`` runs as a stream
(``Segmenter.stream``: the stages of consecutive frames overlapped, one frame between
stages), so the worker keeps up with a camera as fast as the slowest stage rather than their
sum. Latency is measured from the frame's sensor stamp to the moment its result is handed
over (``clock_ns``: the clock the stamps are in, wall time for a live sensor).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from edgeseg.errors import EdgesegError, InputError
from edgeseg.frame import Frame
from edgeseg.robot.segment import FrameSegmenter
from edgeseg.robot.stats import LatencyStats
from edgeseg.runtime import SegmentationResult


@dataclass(frozen=True)
class WorkItem:
    """A frame to segment: the frame, its sensor stamp (ns) and whatever the caller needs to
    publish the result (e.g. the input headers)."""

    frame: Frame
    stamp_ns: int
    context: Any = None


@dataclass(frozen=True)
class WorkerStats:
    """submitted, processed, dropped (pushed out unprocessed), failed (segmenter errors),
    latency (sensor stamp → result, ms) and segment (segmenter call, ms) statistics."""

    submitted: int
    processed: int
    dropped: int
    failed: int
    latency: dict[str, float | int]
    segment: dict[str, float | int]


class LiveWorker:
    """Run ``segment`` on the newest submitted frames in a background thread.

    on_result(item, result, latency_ms) is called on the worker thread for each result;
    on_error(item, error) for frames the segmenter rejects (``EdgesegError``; default:
    counted and skipped). Use as a context manager or call ``start``/``stop``.
    """

    def __init__(self, segment: FrameSegmenter,
                 on_result: Callable[[WorkItem, SegmentationResult, float], None], *,
                 queue_size: int = 1, clock_ns: Callable[[], int] = time.time_ns,
                 on_error: Callable[[WorkItem, EdgesegError], None] | None = None) -> None:
        if queue_size < 1:
            raise InputError(f"queue size: expected at least 1, got {queue_size}")
        self.segment = segment
        self.on_result = on_result
        self.on_error = on_error
        self.clock_ns = clock_ns
        self._queue: deque[WorkItem] = deque()
        self._queue_size = queue_size
        self._cond = threading.Condition()
        self._stopping = False
        self._thread: threading.Thread | None = None
        self._submitted = self._processed = self._dropped = self._failed = 0
        self._latency = LatencyStats()
        self._segment_ms = LatencyStats()
        self._busy = 0  # frames handed to the segmenter, result not yet handed over
        self._in_flight: deque[tuple[WorkItem, float]] = deque()

    def start(self) -> LiveWorker:
        """Start the worker thread."""
        if self._thread is None:
            self._stopping = False
            self._thread = threading.Thread(target=self._run, name="edgeseg-worker", daemon=True)
            self._thread.start()
        return self

    def submit(self, frame: Frame, stamp_ns: int, context: Any = None) -> bool:
        """Queue a frame; returns False if that pushed an older waiting frame out."""
        with self._cond:
            self._submitted += 1
            pushed_out = len(self._queue) >= self._queue_size
            if pushed_out:
                self._queue.popleft()
                self._dropped += 1
            self._queue.append(WorkItem(frame, int(stamp_ns), context))
            self._cond.notify()
        return not pushed_out

    def drain(self, timeout_s: float | None = None) -> bool:
        """Wait until the queue is empty and no frame is in work; False on timeout."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        with self._cond:
            while self._queue or self._busy:
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return False
                self._cond.wait(remaining)
        return True

    def stop(self, *, drain: bool = False) -> None:
        """Stop the thread (after finishing the queue when ``drain``; else waiting frames are
        counted as dropped)."""
        if drain:
            self.drain()
        with self._cond:
            self._stopping = True
            self._dropped += len(self._queue)
            self._queue.clear()
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join()
            self._thread = None

    def __enter__(self) -> LiveWorker:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stats(self) -> WorkerStats:
        """The counters and latency statistics so far."""
        with self._cond:
            return WorkerStats(self._submitted, self._processed, self._dropped, self._failed,
                               self._latency.to_dict(), self._segment_ms.to_dict())

    def _frames(self) -> Iterator[Frame]:
        """The newest waiting frames, one at a time, until ``stop``."""
        while True:
            with self._cond:
                while not self._queue and not self._stopping:
                    self._cond.wait()
                if self._stopping:
                    return
                item = self._queue.popleft()
                self._busy += 1
                self._in_flight.append((item, time.perf_counter()))
            yield item.frame

    def _run(self) -> None:
        # A segmenter with ``stream`` (the runtime's) overlaps the stages of consecutive
        # frames (one frame per queue between its stage threads); other callables run per frame.
        stream = getattr(self.segment, "stream", None)
        if stream is not None:
            results = stream(self._frames(), queue_size=1, errors="yield")
        else:
            results = (self._call(frame) for frame in self._frames())
        for result in results:
            with self._cond:
                item, t0 = self._in_flight.popleft()
            try:
                if isinstance(result, EdgesegError):
                    with self._cond:
                        self._failed += 1
                    if self.on_error is not None:
                        self.on_error(item, result)
                    continue
                segment_ms = (time.perf_counter() - t0) * 1e3
                latency_ms = (self.clock_ns() - item.stamp_ns) / 1e6
                with self._cond:
                    self._processed += 1
                    self._latency.add(latency_ms)
                    self._segment_ms.add(segment_ms)
                self.on_result(item, result, latency_ms)
            finally:
                with self._cond:
                    self._busy -= 1
                    self._cond.notify_all()

    def _call(self, frame: Frame) -> SegmentationResult | EdgesegError:
        try:
            return self.segment(frame)
        except EdgesegError as err:
            return err
