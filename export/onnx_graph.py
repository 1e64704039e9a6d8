"""Export a SegmentationNet (FCN + CRF) to one ONNX graph with dynamic height and width.

``export_onnx`` traces the network in eval mode (CRF with its inference iterations) with
standard ops only (MatMul, Conv, Resize, AveragePool, Pad, Softmax, …: no custom ops, no
Unfold/Col2Im), runs ``onnx.checker`` with the full check, attaches the pipeline metadata and
writes the file atomically. ``verify_onnx`` runs the file in ONNX Runtime and compares with
torch (max abs difference, argmax agreement).
"""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from edgeseg.atomic import atomic_write_bytes
from edgeseg.config.schema import Profile
from edgeseg.errors import InputError
from edgeseg.export.metadata import attach_pipeline_metadata
from edgeseg.runtime.model_file import INPUT_DEPTH, INPUT_RGB, OUTPUT_SCORES


def _example_inputs(net: Any, height: int, width: int) -> tuple[Any, ...]:
    import torch

    generator = torch.Generator().manual_seed(0)
    rgb = torch.randn(1, 3, height, width, generator=generator) * 50.0
    if net.depth_channels == 0:
        return (rgb,)
    return rgb, torch.randn(1, net.depth_channels, height, width, generator=generator) * 50.0


def export_onnx(net: Any, profile: Profile, path: str | Path, *, example_size: tuple[int, int] = (64, 96),
                opset: int = 17) -> Path:
    """Write ``net`` (a ``SegmentationNet``) as ONNX with dynamic batch, height and width.

    Inputs: ``rgb`` (N, 3, H, W) float32 and, for RGB-H / RGB-HHA nets, ``depth``
    (N, 1|3, H, W) float32 (``prepare_network_input``'s outputs). Output: ``scores``
    (N, C, H, W) float32 logits (after the CRF when the net has one).
    """
    import onnx
    import torch

    net = net.eval()
    inputs = _example_inputs(net, *example_size)
    names = [INPUT_RGB] + ([INPUT_DEPTH] if len(inputs) == 2 else [])
    axes = {name: {0: "batch", 2: "height", 3: "width"} for name in names + [OUTPUT_SCORES]}
    buffer = io.BytesIO()
    with torch.no_grad(), warnings.catch_warnings():
        # The TorchScript exporter's deprecation and constant-folding notes are not actionable.
        warnings.simplefilter("ignore", category=UserWarning)
        warnings.simplefilter("ignore", category=DeprecationWarning)
        torch.onnx.export(net, inputs, buffer, input_names=names, output_names=[OUTPUT_SCORES],
                          dynamic_axes=axes, opset_version=opset, dynamo=False)
    model = onnx.load_from_string(buffer.getvalue())
    onnx.checker.check_model(model, full_check=True)
    attach_pipeline_metadata(model, profile)
    return atomic_write_bytes(path, model.SerializeToString())


@dataclass(frozen=True)
class OnnxParity:
    """ONNX Runtime vs torch on one input: max |Δscores| and argmax agreement (fraction)."""

    max_abs_diff: float
    argmax_agreement: float


def verify_onnx(path: str | Path, net: Any, rgb: Any, depth: Any = None,
                threads: int = 2) -> OnnxParity:
    """Run ``path`` in ONNX Runtime on (rgb, depth) torch tensors and compare with ``net``."""
    import onnxruntime as ort
    import torch

    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    feed = {INPUT_RGB: rgb.numpy().astype(np.float32)}
    if depth is not None:
        feed[INPUT_DEPTH] = depth.numpy().astype(np.float32)
    expected_inputs = {i.name for i in session.get_inputs()}
    if set(feed) != expected_inputs:
        raise InputError(f"{path}: expected inputs {sorted(expected_inputs)}, got {sorted(feed)}")
    ours = session.run([OUTPUT_SCORES], feed)[0]
    with torch.no_grad():
        reference = net.eval()(rgb, depth).numpy()
    return OnnxParity(float(np.abs(ours - reference).max()),
                      float((ours.argmax(1) == reference.argmax(1)).mean()))
