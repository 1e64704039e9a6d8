"""Row-band parallelism for full-frame passes of the preprocessing.

A frame is cut into horizontal bands; band 0 runs on the calling thread, the others on a
small shared worker pool. OpenCV and numpy release the GIL, so the bands really run at the
same time on separate cores; a pass that is bound by one core's memory bandwidth (the masked
copies and resizes of the hole filling) gets close to 2x on our 2-core machines.

Callers make each band's work depend only on its own rows (plus read-only inputs), so the
result is bit-identical for any number of bands — the tests check that.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TypeVar

T = TypeVar("T")

_POOL: ThreadPoolExecutor | None = None
_POOL_LOCK = threading.Lock()
_WORKER = threading.local()  # marks the pool's own threads


# Below this many pixels a frame's passes are too short to hand half of them to a thread:
# the H encoding in two bands against one, interleaved (2026-12-25, quiet, 2 cores): 320x180
# 1.68-1.76x slower, 640x360 1.25x, 960x540 0.97-1.08x, 1280x720 0.88-0.91x, 1920x1080 0.83x.
# At the wash of 960x540 one band leaves the other core to the stages of the next frame.
MIN_BAND_PIXELS = 600_000


def default_band_count(pixels: int | None = None) -> int:
    """Bands to use by default for a frame of ``pixels`` pixels (None: any size): one per
    core this process may run on, at most 2, and 1 below ``MIN_BAND_PIXELS``.

    More than 2 gains nothing on the frame sizes we encode (the per-band work is then below
    the cost of waking a thread).
    """
    if pixels is not None and pixels < MIN_BAND_PIXELS:
        return 1
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cores = os.cpu_count() or 1
    return max(1, min(2, cores))


def split_rows(n_rows: int, count: int, align: int = 1) -> list[tuple[int, int]]:
    """Cut rows [0, n_rows) into at most ``count`` contiguous bands of near-equal height.

    Every inner band edge is a multiple of ``align`` (a block-averaging step needs whole
    blocks per band); bands never come out empty. Returns [(first row, end row), ...].
    """
    if n_rows < 0 or count < 1 or align < 1:
        raise ValueError(f"expected n_rows >= 0, count >= 1, align >= 1, got {n_rows}, {count}, "
                         f"{align}")
    blocks = -(-n_rows // align)
    count = max(1, min(count, blocks))
    edges = [min(n_rows, round(blocks * i / count) * align) for i in range(count + 1)]
    return [(a, b) for a, b in zip(edges[:-1], edges[1:]) if b > a] or [(0, n_rows)]


def run_in_row_bands(task: Callable[[int, int], None], bands: list[tuple[int, int]]) -> None:
    """Run ``task(first_row, end_row)`` for every band, the first on the calling thread.

    Exceptions from any band propagate after all bands have finished (none is left running
    on a buffer the caller is about to reuse). Called from a band itself, it runs every band
    inline: waiting on the pool from inside the pool could deadlock.
    """
    if len(bands) == 1 or getattr(_WORKER, "active", False):
        for a, b in bands:
            task(a, b)
        return
    futures = [_pool().submit(_in_worker, task, a, b) for a, b in bands[1:]]
    try:
        task(*bands[0])
    finally:
        for future in futures:
            future.exception()  # waits; the first raised exception is re-raised below
    for future in futures:
        future.result()


def submit(task: Callable[..., T], *args: object) -> Future[T]:
    """Run ``task(*args)`` on the shared worker pool (the threads the bands run on).

    For work beside the caller's own, such as the HHA angle channel; row bands it starts run
    inline, as in any band.
    """
    return _pool().submit(_in_worker, task, *args)


def _in_worker(task: Callable[..., T], *args: object) -> T:
    _WORKER.active = True
    try:
        return task(*args)
    finally:
        _WORKER.active = False


def _forget_pool() -> None:
    # A forked child (DataLoader workers) inherits the pool object but not its threads: work
    # submitted to it would never run. The child starts a pool of its own on first use.
    global _POOL
    _POOL = None


if hasattr(os, "register_at_fork"):  # POSIX; elsewhere there is no fork to survive
    os.register_at_fork(after_in_child=_forget_pool)


def _pool() -> ThreadPoolExecutor:
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = ThreadPoolExecutor(max_workers=max(1, default_band_count() - 1),
                                       thread_name_prefix="edgeseg-bands")
        return _POOL
