"""Per-thread scratch arrays for the stages around the network.

The upsample stage's vote works on a few arrays of about 1.5 MB whose size changes from
frame to frame (it follows the number of boundary cells). Freshly allocated, each costs
hundreds of page faults per frame (glibc returns large freed blocks to the system): measured
about 1,500 minor faults per 960x540 frame, a large part of the stage on cores shared with
the engine. A ``Workspace`` keeps one growing buffer per name and thread and hands out views
of it, so a steady stream of frames allocates nothing. Contents are left from earlier calls
(like ``np.empty``); callers overwrite what they read, and nothing from a workspace may be
returned to the caller.
"""

from __future__ import annotations

import threading

import numpy as np

_GROWTH = 1.5  # a buffer that is too small grows to 1.5x what is asked, so sizes settle fast


class Workspace:
    """Named scratch arrays, one set per thread (a segmenter may serve several threads)."""

    def __init__(self) -> None:
        self._local = threading.local()

    def array(self, name: str, shape: tuple[int, ...], dtype: type = np.float32) -> np.ndarray:
        """An uninitialised C-contiguous array of ``shape`` and ``dtype``, a view of this
        thread's buffer ``name`` (valid until the next request for ``name`` on this thread)."""
        buffers = self._local.__dict__.setdefault("buffers", {})
        dtype = np.dtype(dtype)
        size = int(np.prod(shape, dtype=np.int64))
        buffer = buffers.get(name)
        if buffer is None or buffer.dtype != dtype or buffer.size < size:
            buffer = np.empty(max(size, int(size * _GROWTH) if buffer is not None else size), dtype)
            buffers[name] = buffer
        return buffer[:size].reshape(shape)
