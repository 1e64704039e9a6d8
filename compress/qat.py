"""Quantisation-aware fine-tuning for the INT8 graphs (Jacob et al. 2018; NNCF's recipe).

When ONNX Runtime's static calibration (``edgeseg.compress.int8``) costs more than
``compress.qat_above_points`` mIU points, the FP32 net is fine-tuned with the rounding of
that INT8 graph simulated in its forward pass, then exported and statically quantised again:
the weights have learned to sit where the int8 grid puts them.

What is simulated is what ``quantize_int8`` quantises: every Conv2d of the FCN except the
classifiers (the convolutions into the class count, kept FP32 there) and the first layer
(fewer than 8 input channels), with

- weights: symmetric int8 per output channel, scale = max|w_c| / 127. The exporter folds
  BatchNorm into the kernel (w'_c = s_c · w_c); a per-channel scale commutes with that fold,
  so rounding w_c on its own grid is rounding w'_c on its;
- inputs: asymmetric uint8 per tensor over [min(0, lo), max(0, hi)], lo/hi the running
  (EMA) minimum and maximum of the batches seen, as min/max calibration measures them.

Gradients pass the rounding straight through (``torch.fake_quantize_*``), inside the clip
range. ``detach_fake_quant`` removes everything and leaves the plain FP32 net.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn
from torch.nn.utils import parametrize

from edgeseg.compress.int8 import MIN_INT8_INPUT_CHANNELS

EMA_MOMENTUM = 0.05


class _WeightFakeQuant(nn.Module):
    """Per-output-channel symmetric int8 rounding of a (C_out, …) kernel."""

    def forward(self, weight: torch.Tensor) -> torch.Tensor:
        absmax = weight.detach().abs().flatten(1).amax(dim=1).clamp_min(1e-12)
        scale = (absmax / 127.0).float()
        zero = torch.zeros_like(scale, dtype=torch.int32)
        return torch.fake_quantize_per_channel_affine(weight, scale, zero, 0, -127, 127)


class InputObserver(nn.Module):
    """Running min/max of a conv's input and its uint8 fake quantisation."""

    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("low", torch.tensor(0.0))
        self.register_buffer("high", torch.tensor(0.0))
        self.register_buffer("seen", torch.tensor(0))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.training:
            with torch.no_grad():
                low, high = x.min().clamp_max(0.0), x.max().clamp_min(0.0)
                if int(self.seen) == 0:
                    self.low.copy_(low)
                    self.high.copy_(high)
                else:
                    self.low.lerp_(low, EMA_MOMENTUM)
                    self.high.lerp_(high, EMA_MOMENTUM)
                self.seen += 1
        span = float(self.high - self.low)
        if span <= 0.0:
            return x
        scale = span / 255.0
        zero_point = int(round(-float(self.low) / scale))
        return torch.fake_quantize_per_tensor_affine(x, scale, zero_point, 0, 255)


def quantised_convs(net: nn.Module, num_classes: int) -> list[tuple[str, nn.Conv2d]]:
    """(name, conv) of the FCN's convolutions the INT8 graph quantises: all but those into the
    class count and those with fewer than ``MIN_INT8_INPUT_CHANNELS`` inputs (the first)."""
    # isinstance: a parametrised conv is a generated subclass of Conv2d.
    return [(name, m) for name, m in net.fcn.named_modules()
            if isinstance(m, nn.Conv2d) and m.out_channels != num_classes
            and m.in_channels // m.groups >= MIN_INT8_INPUT_CHANNELS]


def attach_fake_quant(net: nn.Module, num_classes: int) -> list[str]:
    """Add weight and input fake quantisation to ``net``'s quantised convolutions in place;
    returns their names."""
    names = []
    for name, conv in quantised_convs(net, num_classes):
        parametrize.register_parametrization(conv, "weight", _WeightFakeQuant())
        conv.input_observer = InputObserver()
        conv._fake_quant_hook = conv.register_forward_pre_hook(
            lambda module, args: (module.input_observer(args[0]),) + tuple(args[1:]))
        names.append(name)
    return names


def detach_fake_quant(net: nn.Module) -> nn.Module:
    """Remove what ``attach_fake_quant`` added; the FP32 weights stay as trained."""
    for module in net.fcn.modules():
        if isinstance(module, nn.Conv2d) and parametrize.is_parametrized(module, "weight"):
            parametrize.remove_parametrizations(module, "weight", leave_parametrized=False)
        hook = getattr(module, "_fake_quant_hook", None)
        if hook is not None:
            hook.remove()
            del module._fake_quant_hook
            del module.input_observer
    return net


def observed_ranges(net: nn.Module) -> dict[str, Any]:
    """{conv name: (low, high)} of the input observers (for the manifest)."""
    return {name: (float(m.input_observer.low), float(m.input_observer.high))
            for name, m in net.fcn.named_modules() if hasattr(m, "input_observer")}
