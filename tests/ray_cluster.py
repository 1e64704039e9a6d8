"""What the cluster tests share: the local Ray cluster (2 CPUs on this machine, 127.0.0.1),
the model and the options every command of theirs takes."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

MODEL = Path(__file__).resolve().parents[1] / "edgeseg" / "pretrained" / "edge_rgbh_crf.onnx"
# the mOSD frames of the test bags are a table-top rig; one ONNX Runtime thread per task
COMMON = ["--model", str(MODEL), "--ground-profile", "mosd", "--threads", "1", "--no-progress"]


@contextlib.contextmanager
def local_ray_cluster(ray: Any) -> Iterator[str]:
    """A Ray cluster of 2 CPUs, so 2 worker processes run tasks, with this process as its
    driver; yields its GCS address, shuts it down at the end. One node on this machine (Ray
    registers 127.0.0.1 under the host's own address)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("OMP_NUM_THREADS", "1")  # the cluster's processes inherit it
        for attempt in (1, 2):
            try:
                ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1",
                         logging_level="WARNING", log_to_driver=False)
                break
            except Exception:
                # On a machine loaded far past its cores the raylet can give up waiting
                # (about 15 s) for its dashboard agent to start ("node timed out during
                # startup"); the second start finds Ray's modules in the page cache.
                ray.shutdown()
                if attempt == 2:
                    raise
    try:
        yield ray.get_runtime_context().gcs_address
    finally:
        ray.shutdown()
