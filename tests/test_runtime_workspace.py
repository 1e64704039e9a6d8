"""The per-thread scratch arrays of the runtime stages (edgeseg.runtime.workspace)."""

from __future__ import annotations

import threading

import numpy as np

from edgeseg.runtime.workspace import Workspace


def test_views_are_reused_per_name_grow_and_are_private_to_a_thread() -> None:
    ws = Workspace()
    a = ws.array("x", (4, 5))
    assert a.shape == (4, 5) and a.dtype == np.float32 and a.flags.c_contiguous
    a[:] = 7.0
    b = ws.array("x", (2, 3))  # smaller: a view of the same buffer
    assert np.shares_memory(a, b)
    assert not np.shares_memory(a, ws.array("y", (4, 5)))
    c = ws.array("x", (10, 10))  # larger: a new buffer
    assert c.shape == (10, 10) and not np.shares_memory(a, c)
    assert ws.array("x", (6,), np.uint8).dtype == np.uint8
    other = []
    thread = threading.Thread(target=lambda: other.append(ws.array("x", (10, 10))))
    thread.start()
    thread.join()
    assert not np.shares_memory(other[0], ws.array("x", (10, 10)))
