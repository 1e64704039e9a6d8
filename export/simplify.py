"""Graph simplification with onnxslim: constant folding, dead-node and shape-op elimination.

The TorchScript exporter leaves hundreds of Shape/Gather/Unsqueeze/Concat nodes for the
dynamic-size crops and the CRF's grid; onnxslim folds what is constant and fuses the rest.
Dynamic batch, height and width stay dynamic. The pipeline metadata is copied over (the
simplifier rebuilds the ModelProto). Node counts and the latency effect are in the manifest
(``edgeseg.export.manifest``).
"""

from __future__ import annotations

from typing import Any

from edgeseg.export.provenance import copy_metadata


def simplify_graph(model: Any) -> Any:
    """A simplified copy of an ``onnx.ModelProto`` (same inputs, outputs and metadata)."""
    import onnxslim

    slim = onnxslim.slim(model)
    copy_metadata(model, slim)
    # contract: the static class dimension of ``scores`` survives simplification.
    for before, after in zip(model.graph.output, slim.graph.output):
        after.type.CopyFrom(before.type)
    return slim
