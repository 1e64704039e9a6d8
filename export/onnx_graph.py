"""Export a SegmentationNet (FCN + CRF) to one ONNX graph with dynamic height and width.

``export_onnx`` traces the network in eval mode (CRF with its inference iterations, or the
FCN alone with ``crf="stage"``/``"none"``: the runtime then runs the trained CRF as its own
stage) with standard ops only (MatMul, Conv, Resize, AveragePool, Pad, Softmax, …: no custom ops, no
Unfold/Col2Im), rewrites the transposed-convolution upsamplers as Conv + DepthToSpace
(``edgeseg.export.subpixel``), optionally simplifies it, runs ``onnx.checker`` with the full check, attaches
the pipeline metadata, writes it to a temporary name, optionally checks it against torch on
real frames, and only then renames it. ``verify_onnx`` compares a written file with torch on
one input (max abs difference, argmax agreement).
"""

from __future__ import annotations

import io
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from edgeseg.atomic import atomic_write
from edgeseg.config.schema import Profile
from edgeseg.errors import ExportCheckError, InputError
from edgeseg.export.metadata import attach_pipeline_metadata, train_camera_of
from edgeseg.export.parity import (
    NetFrame,
    ParityReport,
    compare_scores,
    onnx_scores,
    ort_session,
    torch_scores,
)
from edgeseg.export.simplify import simplify_graph
from edgeseg.export.subpixel import rewrite_conv_transposes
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


def fcn_only(net: Any) -> Any:
    """A module whose forward is ``net.forward_fcn``: the graph of ``crf="stage"``/``"none"``."""
    import torch

    class FCNOnly(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.net = net
            self.num_classes = net.num_classes
            self.depth_channels = net.depth_channels

        def forward(self, *inputs: Any) -> Any:
            return self.net.forward_fcn(*inputs)

    return FCNOnly().eval()


# An FP32 export whose ONNX Runtime scores drift further than this from its parent, relative
# to the scores' own scale (max |reference logit|), is a failure; a quantised graph is held to
# its accuracy guard instead. Relative, because an in-graph CRF's 10 mean-field iterations end
# on logits of ~20 whose float32 rounding differs by up to 0.023 (1.3e-3 of the scale) at a
# near-tied pixel of the shipped model's own test frames, where labels still agree on every
# pixel; a graph with 2 % noise on its convolutions drifts by 5e-2 of the scale.
MAX_REL_DIFF = 1e-2
MIN_ARGMAX_AGREEMENT = 0.999
SUPPORTED_OPSETS = (13, 20)


@dataclass(frozen=True)
class ExportReport:
    """What ``export_onnx`` wrote: the file, its parity against torch on real frames (None
    without ``verify``) and the node counts before and after graph simplification."""

    path: Path
    parity: ParityReport | None
    nodes_traced: int
    nodes: int


def trace_onnx(net: Any, *, example_size: tuple[int, int] = (64, 96), opset: int = 17) -> Any:
    """The ``onnx.ModelProto`` of ``net`` (a ``SegmentationNet``, traced in eval mode) with
    dynamic batch, height and width and a static class dimension of ``scores``."""
    import onnx
    import torch

    if not SUPPORTED_OPSETS[0] <= opset <= SUPPORTED_OPSETS[1]:
        raise InputError(f"opset: expected {SUPPORTED_OPSETS[0]}..{SUPPORTED_OPSETS[1]} (the ops of "
                         f"this graph, the torch exporter), got {opset}")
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
    # contract: consumers size their buffers by the class count; the tracer leaves it symbolic.
    dim = model.graph.output[0].type.tensor_type.shape.dim[1]
    dim.Clear()
    dim.dim_value = int(net.num_classes)
    return model


def write_checked(model: Any, path: str | Path, *, check: Callable[[Path], ParityReport] | None,
                  max_rel_diff: float | None = MAX_REL_DIFF,
                  min_agreement: float = MIN_ARGMAX_AGREEMENT) -> ParityReport | None:
    """Write ``model`` to a temporary file beside ``path``, run ``check`` on it, rename.

    check: temporary path → ``ParityReport``; a report outside the limits (argmax agreement
    ≥ ``min_agreement`` and ``ParityReport.max_rel_diff`` ≤ ``max_rel_diff``; None: argmax
    agreement only) raises ``ExportCheckError`` and, like any exception or Ctrl-C, leaves no
    file behind. Returns the report (None without a check).
    """
    import onnx

    onnx.checker.check_model(model, full_check=True)
    report: list[ParityReport | None] = [None]

    def write(tmp: Path) -> None:
        tmp.write_bytes(model.SerializeToString())
        if check is None:
            return
        parity = check(tmp)
        report[0] = parity
        too_far = max_rel_diff is not None and not parity.max_rel_diff <= max_rel_diff
        if too_far or not parity.argmax_agreement >= min_agreement:
            limit = f"|Δ| ≤ {max_rel_diff:g} of the score scale, " if max_rel_diff is not None else ""
            raise ExportCheckError(
                f"{Path(path).name}: expected ONNX Runtime to match {parity.reference} ({limit}argmax "
                f"agreement ≥ {min_agreement}), got max |Δ| {parity.max_abs_diff:.3g} = "
                f"{parity.max_rel_diff:.2e} of the scale {parity.score_scale:.3g}, agreement "
                f"{parity.argmax_agreement:.5f} on {parity.frames} frame(s); nothing written")

    atomic_write(path, write)
    return report[0]


def export_onnx(net: Any, profile: Profile, path: str | Path, *, example_size: tuple[int, int] = (64, 96),
                opset: int = 17, verify: bool = False, frames: Sequence[NetFrame] | None = None,
                simplify: bool = False, transform: Callable[[Any], Any] | None = None,
                max_rel_diff: float | None = MAX_REL_DIFF, crf: CRFPlacement = "graph",
                variant: str | None = None, train_camera: TrainCamera | None = None,
                scale_stage: bool = True) -> ExportReport:
    """Write ``net`` (a ``SegmentationNet``) as ONNX with dynamic batch, height and width.

    Inputs: ``rgb`` (N, 3, H, W) float32 and, for RGB-H / RGB-HHA nets, ``depth``
    (N, 1|3, H, W) float32 (``FramePreprocessor.network_input``'s outputs). Output: ``scores``
    (N, C, H, W) float32 logits (after the CRF when the net has one), C static.

    verify: run the written graph in ONNX Runtime on ``frames`` (real frames,
        ``edgeseg.export.parity.load_net_frames``) against ``net`` in torch; a mismatch
        (argmax agreement < 0.999, or max |Δscores| > ``max_rel_diff`` of the scores' scale)
        raises ``ExportCheckError`` and writes nothing (temporary file → check → rename).
    simplify: run onnxslim on the traced graph (constant folding, shape-op elimination).
    transform: ModelProto → ModelProto applied last (after simplification), e.g. the
        in-graph rebuilding of hashed weights (``edgeseg.compress.hashing``).
    crf: "graph" puts the CRF (with its inference iterations) inside the graph; "stage"
        exports the FCN alone and writes the trained CRF (weights, compatibility, θ,
        iterations, grid factor) into the metadata, for the runtime's ``SeparableCRF`` stage;
        "none" exports the FCN alone without a CRF. A net without a CRF gets "none".
    variant: a name stored in the metadata (e.g. "fp32"). train_camera: the training frames'
        focal lengths (default: the profile's scene camera at ``data.resolution``);
        scale_stage=False stores none (the runtime then feeds frames at their own size).
    """
    if crf not in CRF_PLACEMENTS:
        raise InputError(f"crf: expected one of {list(CRF_PLACEMENTS)}, got {crf!r}")
    has_crf = getattr(net, "crf", None) is not None
    if crf == "graph" and not has_crf:
        crf = "none"  # a net without a CRF: the graph is the FCN either way
    # "stage" without a CRF: crf_parameters_of refuses it before anything is traced.
    parameters = crf_parameters_of(net) if crf == "stage" else None
    graph_module = net.eval() if crf == "graph" else fcn_only(net)
    if crf == "none" and profile.crf.enabled:
        profile = replace(profile, crf=replace(profile.crf, enabled=False))
    if train_camera is None and scale_stage:
        train_camera = train_camera_of(profile)
    model = trace_onnx(graph_module, example_size=example_size, opset=opset)
    traced = len(model.graph.node)
    # The score upsamplers as Conv + DepthToSpace: the same map, several times cheaper in both
    # engines (export/subpixel.py); the parity check below still compares with torch.
    model, _ = rewrite_conv_transposes(model)
    if simplify:
        model = simplify_graph(model)
    if transform is not None:
        model = transform(model)
    attach_pipeline_metadata(model, profile, crf=crf, crf_parameters=parameters,
                             train_camera=train_camera, variant=variant)
    check = None
    if verify:
        if not frames:
            raise InputError("verify: expected real frames to compare on (frames=…), got none")
        reference = torch_scores(graph_module, list(frames))

        def check(tmp: Path) -> ParityReport:
            return compare_scores(onnx_scores(ort_session(tmp), list(frames)), reference, "torch")

    parity = write_checked(model, path, check=check, max_rel_diff=max_rel_diff)
    return ExportReport(Path(path), parity, traced, len(model.graph.node))


@dataclass(frozen=True)
class OnnxParity:
    """ONNX Runtime vs torch on one input: max |Δscores| and argmax agreement (fraction)."""

    max_abs_diff: float
    argmax_agreement: float


def verify_onnx(path: str | Path, net: Any, rgb: Any, depth: Any = None,
                threads: int = 2, crf: CRFPlacement = "graph") -> OnnxParity:
    """Run ``path`` in ONNX Runtime on (rgb, depth) torch tensors of one frame (batch of 1)
    and compare with ``net``
    (its full forward for ``crf="graph"``, its FCN alone otherwise)."""
    frame = NetFrame("input", rgb[0].numpy().astype(np.float32),
                     None if depth is None else depth[0].numpy().astype(np.float32),
                     np.zeros(rgb.shape[2:], np.uint8))
    try:
        ours = onnx_scores(ort_session(path, threads), [frame])
    except InputError as err:
        raise InputError(f"{path}: {err}") from None
    module = net.eval() if crf == "graph" else fcn_only(net)
    parity = compare_scores(ours, torch_scores(module, [frame]), "torch")
    return OnnxParity(parity.max_abs_diff, parity.argmax_agreement)
