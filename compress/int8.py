"""INT8: ONNX Runtime static quantization (QDQ, per-channel) with calibration on real frames,
and the accuracy guard.

Formats chosen by measurement (issue 11, this CPU class): uint8 activations with int8 weights
ran 1.3-1.4x faster than int8/int8 in ONNX Runtime, and an int8 x int8 MatMulInteger ~50x
slower, so only the convolutions are quantised (uint8/int8, per output channel, QDQ) and the
CRF's MatMuls and Softmaxes stay FP32. The classifiers (score_fr, score_pool4, score_pool3: the
convolutions into the class count) stay FP32 too: their outputs are L2-normalised per pixel
(thesis eq. 4.9), which turns the rounding of small score vectors into large errors —
measured on a tiny RGB-H net: argmax agreement with the FP32 parent 0.015 with them quantised,
0.996 without. The first layer stays FP32 as well (``MIN_INT8_INPUT_CHANNELS``: its 3 input
channels made ONNX Runtime's QLinearConv several times slower than the FP32 Conv), and so do
the score upsamplers' sub-pixel convolutions. QDQ files also run in OpenVINO. Calibration frames go
through the one preprocessing (``edgeseg.export.parity.load_net_frames``). The guard compares
per-class IU of the INT8 graph with its FP32 parent on a named split and warns when person or
pallet IU drops by more than 2 points.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from edgeseg.errors import InputError
from edgeseg.export.parity import NetFrame
from edgeseg.export.provenance import copy_metadata

GUARDED_CLASSES = ("person", "pallet")
GUARD_POINTS = 2.0


class FrameCalibrationReader:
    """An ``onnxruntime.quantization.CalibrationDataReader`` over preprocessed frames."""

    def __init__(self, frames: list[NetFrame], input_names: set[str]) -> None:
        self.frames = list(frames)
        self.input_names = input_names
        self.position = 0

    def get_next(self) -> dict[str, Any] | None:
        if self.position >= len(self.frames):
            return None
        frame = self.frames[self.position]
        self.position += 1
        feed = {"rgb": frame.rgb[None]}
        if "depth" in self.input_names and frame.depth is not None:
            feed["depth"] = frame.depth[None]
        return feed

    def rewind(self) -> None:
        self.position = 0


def quantize_int8(model: Any, calibration: list[NetFrame]) -> Any:
    """The QDQ INT8 ``onnx.ModelProto`` of an FP32 ModelProto, calibrated (min/max) on frames.

    Convolutions only: uint8 activations, int8 per-channel weights; metadata kept.
    """
    import onnx
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static

    if not calibration:
        raise InputError("--quantize int8: expected calibration frames (--calib DATA), got none")
    names = {i.name for i in model.graph.input}
    excluded = fp32_convs(model)
    with tempfile.TemporaryDirectory(prefix="edgeseg-int8-") as tmp:
        source, target = Path(tmp) / "fp32.onnx", Path(tmp) / "int8.onnx"
        source.write_bytes(model.SerializeToString())
        quantize_static(str(source), str(target), FrameCalibrationReader(calibration, names),
                        quant_format=QuantFormat.QDQ, per_channel=True,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                        op_types_to_quantize=["Conv"], nodes_to_exclude=excluded,
                        calibrate_method=CalibrationMethod.MinMax)
        quantized = onnx.load(str(target))
    copy_metadata(model, quantized)
    for before, after in zip(model.graph.output, quantized.graph.output):
        after.type.CopyFrom(before.type)
    return quantized


# ONNX Runtime's QLinearConv on the first convolution (3 input channels: im2col over 27
# values per output, plus quantising the image) took 7x its FP32 Conv at 320x180 (ORT node
# profile, docs/export.md): a convolution with fewer input channels than this stays FP32.
MIN_INT8_INPUT_CHANNELS = 8


def fp32_convs(model: Any) -> list[str]:
    """Conv nodes that stay FP32: those into the class count (classifiers, CRF compatibility),
    those outside the FCN (the CRF's filters), those whose kernel is not an initializer, those
    with fewer than ``MIN_INT8_INPUT_CHANNELS`` input channels per group (the first layer) and the
    score upsamplers' sub-pixel convolutions (a Conv feeding a DepthToSpace,
    ``export/subpixel.py``; with fewer than 8 classes the channel rule covers them too)."""
    out = model.graph.output[0].type.tensor_type.shape.dim
    classes = out[1].dim_value if len(out) > 1 else 0
    kernels = {i.name: list(i.dims) for i in model.graph.initializer}
    shuffled = {node.input[0] for node in model.graph.node if node.op_type == "DepthToSpace"}
    keep = []
    for node in model.graph.node:
        if node.op_type != "Conv":
            continue
        dims = kernels.get(node.input[1])
        if (dims is None or dims[0] == classes or not node.name.startswith("/fcn/")
                or dims[1] < MIN_INT8_INPUT_CHANNELS or node.output[0] in shuffled):
            keep.append(node.name)
    return keep


@dataclass(frozen=True)
class GuardResult:
    """Per-class IU change (points, child − parent) and the classes over the limit."""

    iu_change_points: dict[str, float]
    warnings: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not self.warnings


def accuracy_guard(parent_iu: dict[str, float | None], child_iu: dict[str, float | None],
                   classes: tuple[str, ...] = GUARDED_CLASSES,
                   limit_points: float = GUARD_POINTS) -> GuardResult:
    """Compare per-class IU (fractions) of a child graph with its parent."""
    change = {}
    for name, before in parent_iu.items():
        after = child_iu.get(name)
        if before is not None and after is not None:
            change[name] = round(100.0 * (after - before), 3)
    warnings = tuple(f"{name} IU dropped {-change[name]:.2f} points (limit {limit_points})"
                     for name in classes if name in change and change[name] < -limit_points)
    return GuardResult(change, warnings)
