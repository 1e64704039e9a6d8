"""Export a SegmentationNet (FCN + CRF) to one ONNX graph with dynamic height and width.

``export_onnx`` traces the network in eval mode (CRF with its inference iterations, or the
FCN alone with ``crf="stage"``/``"none"``) with
standard ops only (MatMul, Conv, Resize, AveragePool, Pad, Softmax, …: no custom ops, no
Unfold/Col2Im), runs ``onnx.checker`` with the full check, attaches the pipeline metadata and
writes the file atomically. ``verify_onnx`` runs the file in ONNX Runtime and compares with
torch (max abs difference, argmax agreement).
"""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from edgeseg.atomic import atomic_write_bytes
from edgeseg.config.schema import Profile
from edgeseg.errors import InputError
from edgeseg.export.metadata import attach_pipeline_metadata, train_camera_of
from edgeseg.runtime.crf import CRFParameters
from edgeseg.runtime.model_file import (
    CRF_PLACEMENTS,
    INPUT_DEPTH,
    INPUT_RGB,
    OUTPUT_SCORES,
    CRFPlacement,
    TrainCamera,
)


def _example_inputs(net: Any, height: int, width: int) -> tuple[Any, ...]:
    import torch

    generator = torch.Generator().manual_seed(0)
    rgb = torch.randn(1, 3, height, width, generator=generator) * 50.0
    if net.depth_channels == 0:
        return (rgb,)
    return rgb, torch.randn(1, net.depth_channels, height, width, generator=generator) * 50.0


def crf_parameters_of(net: Any) -> CRFParameters:
    """The trained CRF parameters of a ``SegmentationNet`` with a CRF, as numpy arrays."""
    if getattr(net, "crf", None) is None:
        raise InputError("crf 'stage': expected a net with a CRF, got one without (use crf='none')")
    state = {k: v.detach().cpu().numpy() for k, v in net.crf.state_dict().items()}
    return CRFParameters.from_state(state, prefix="")


def _fcn_only(net: Any) -> Any:
    import torch

    class FCNOnly(torch.nn.Module):
        """The net's ``forward_fcn``: the graph of ``crf="stage"`` / ``"none"`` exports."""

        def __init__(self) -> None:
            super().__init__()
            self.net = net

        def forward(self, *inputs: Any) -> Any:
            return self.net.forward_fcn(*inputs)

    return FCNOnly().eval()


def export_onnx(net: Any, profile: Profile, path: str | Path, *, example_size: tuple[int, int] = (64, 96),
                opset: int = 17, crf: CRFPlacement = "graph", variant: str | None = None,
                train_camera: TrainCamera | None = None, scale_stage: bool = True) -> Path:
    """Write ``net`` (a ``SegmentationNet``) as ONNX with dynamic batch, height and width.

    Inputs: ``rgb`` (N, 3, H, W) float32 and, for RGB-H / RGB-HHA nets, ``depth``
    (N, 1|3, H, W) float32 (``prepare_network_input``'s outputs). Output: ``scores``
    (N, C, H, W) float32 logits.

    crf: "graph" puts the CRF (with its inference iterations) inside the graph; "stage"
    exports the FCN alone and writes the trained CRF (weights, compatibility, θ, iterations,
    grid factor) into the metadata, for the runtime's ``SeparableCRF`` stage; "none" exports
    the FCN alone without a CRF. A net without a CRF accepts only "none".
    variant: a name stored in the metadata (e.g. "fp32"). train_camera: the training frames'
    focal lengths (default: the profile's scene camera at ``data.resolution``);
    scale_stage=False stores none (the runtime then feeds frames at their own size).
    """
    import onnx
    import torch

    if crf not in CRF_PLACEMENTS:
        raise InputError(f"crf: expected one of {list(CRF_PLACEMENTS)}, got {crf!r}")
    has_crf = getattr(net, "crf", None) is not None
    if crf == "graph" and not has_crf:
        crf = "none"  # a net without a CRF: the graph is the FCN either way
    if crf == "stage" and not has_crf:
        raise InputError("crf 'stage': expected a net with a CRF, got one without (use crf='none')")
    net = net.eval()
    parameters = crf_parameters_of(net) if crf == "stage" else None
    graph_module = net if crf == "graph" else _fcn_only(net)
    if crf == "none" and profile.crf.enabled:
        profile = replace(profile, crf=replace(profile.crf, enabled=False))
    if train_camera is None and scale_stage:
        train_camera = train_camera_of(profile)
    inputs = _example_inputs(net, *example_size)
    names = [INPUT_RGB] + ([INPUT_DEPTH] if len(inputs) == 2 else [])
    axes = {name: {0: "batch", 2: "height", 3: "width"} for name in names + [OUTPUT_SCORES]}
    buffer = io.BytesIO()
    with torch.no_grad(), warnings.catch_warnings():
        # The TorchScript exporter's deprecation and constant-folding notes are not actionable.
        warnings.simplefilter("ignore", category=UserWarning)
        warnings.simplefilter("ignore", category=DeprecationWarning)
        torch.onnx.export(graph_module, inputs, buffer, input_names=names, output_names=[OUTPUT_SCORES],
                          dynamic_axes=axes, opset_version=opset, dynamo=False)
    model = onnx.load_from_string(buffer.getvalue())
    onnx.checker.check_model(model, full_check=True)
    attach_pipeline_metadata(model, profile, crf=crf, crf_parameters=parameters,
                             train_camera=train_camera, variant=variant)
    return atomic_write_bytes(path, model.SerializeToString())


@dataclass(frozen=True)
class OnnxParity:
    """ONNX Runtime vs torch on one input: max |Δscores| and argmax agreement (fraction)."""

    max_abs_diff: float
    argmax_agreement: float


def verify_onnx(path: str | Path, net: Any, rgb: Any, depth: Any = None,
                threads: int = 2, crf: CRFPlacement = "graph") -> OnnxParity:
    """Run ``path`` in ONNX Runtime on (rgb, depth) torch tensors and compare with ``net``
    (its full forward for ``crf="graph"``, its FCN alone otherwise)."""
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
        net = net.eval()
        reference = (net(rgb, depth) if crf == "graph" else net.forward_fcn(rgb, depth)).numpy()
    return OnnxParity(float(np.abs(ours - reference).max()),
                      float((ours.argmax(1) == reference.argmax(1)).mean()))
