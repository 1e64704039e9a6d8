"""``run_pipelined``: a chain of stage functions over a stream, one thread per stage.

Stage k of item i runs while stage k+1 works on item i-1, so a stream's throughput is set by
its slowest stage instead of the sum of all (numpy, OpenCV, ONNX Runtime and OpenVINO release
the GIL in their heavy calls). Stages are joined by bounded queues: the input is read only as
fast as the chain drains, and at most ``len(stages) * (queue_size + 1)`` items are in flight.
Each stage is one thread, so items leave in the order they came.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

_END = object()
_POLL_S = 0.05  # how often a blocked put/get looks whether the consumer has gone


class _Fatal:
    """An exception that ends the stream (from the input iterator or not in ``catch``)."""

    def __init__(self, error: BaseException) -> None:
        self.error = error


def run_pipelined(items: Iterable[Any], stages: Sequence[Callable[[Any], Any]], *,
                  queue_size: int = 2,
                  catch: tuple[type[BaseException], ...] = ()) -> Iterator[Any]:
    """Yield ``stages[-1](… stages[0](item))`` for every item, in order.

    An exception of a type in ``catch`` raised by a stage skips that item's later stages and
    is yielded in place of its result; any other exception (also one raised while reading
    ``items``) is raised here after the items before it, and ends the stream. Closing the
    generator early stops the threads.
    """
    if queue_size < 1:
        raise ValueError(f"queue_size: expected at least 1, got {queue_size}")
    stop = threading.Event()
    queues = [queue.Queue(maxsize=queue_size) for _ in stages]

    def put(q: queue.Queue, value: Any) -> bool:
        while not stop.is_set():
            try:
                q.put(value, timeout=_POLL_S)
                return True
            except queue.Full:
                continue
        return False

    def get(q: queue.Queue) -> Any:
        while not stop.is_set():
            try:
                return q.get(timeout=_POLL_S)
            except queue.Empty:
                continue
        return _END

    def apply(stage: Callable[[Any], Any], value: Any) -> Any:
        if isinstance(value, (_Fatal, *catch)):
            return value  # an earlier stage failed: pass the failure on
        try:
            return stage(value)
        except catch as err:
            return err
        except BaseException as err:  # noqa: BLE001 - handed to the consumer, raised there
            return _Fatal(err)

    def first() -> None:
        try:
            for item in items:
                if stop.is_set() or not put(queues[0], apply(stages[0], item)):
                    return
        except BaseException as err:  # noqa: BLE001 - the input failed: raised by the consumer
            put(queues[0], _Fatal(err))
        put(queues[0], _END)

    def later(k: int) -> None:
        while True:
            value = get(queues[k - 1])
            if value is _END:
                put(queues[k], _END)
                return
            if not put(queues[k], apply(stages[k], value)):
                return

    threads = [threading.Thread(target=first, name="edgeseg-stage-0", daemon=True)]
    threads += [threading.Thread(target=later, args=(k,), name=f"edgeseg-stage-{k}", daemon=True)
                for k in range(1, len(stages))]
    for thread in threads:
        thread.start()
    try:
        while True:
            value = get(queues[-1])
            if value is _END:
                return
            if isinstance(value, _Fatal):
                raise value.error
            yield value
    finally:
        stop.set()
        for thread in threads:
            thread.join()
