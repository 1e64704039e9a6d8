"""Small building blocks of the FCN: bilinear upsampling, L2 score normalisation, cropping.

All tensors are NCHW float32. Sizes follow one rule so any input size works (not only
multiples of 32): a stride-s feature map of an H x W input is ceil(H/s) x ceil(W/s).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def bilinear_kernel(channels: int, kernel_size: int) -> torch.Tensor:
    """Weights (C, C, k, k) of a channel-wise bilinear interpolation (Long et al.'s filler)."""
    factor = (kernel_size + 1) // 2
    center = factor - 1 if kernel_size % 2 == 1 else factor - 0.5
    taps = 1.0 - (torch.arange(kernel_size, dtype=torch.float32) - center).abs() / factor
    weight = torch.zeros(channels, channels, kernel_size, kernel_size)
    weight[range(channels), range(channels)] = taps[:, None] * taps[None, :]
    return weight


def bilinear_upsampler(channels: int, factor: int, *, learnable: bool) -> nn.ConvTranspose2d:
    """A transposed convolution that upsamples by ``factor`` (2 or 8 …), initialised bilinear.

    Kernel 2·factor, padding factor/2: output = factor·input, pixel centres aligned like
    ``F.interpolate(..., align_corners=False)``. ``learnable=False`` freezes the weights
    (the thesis keeps the 2x layers fixed and trains the last one).
    """
    layer = nn.ConvTranspose2d(channels, channels, 2 * factor, stride=factor, padding=factor // 2,
                               bias=False)
    with torch.no_grad():
        layer.weight.copy_(bilinear_kernel(channels, 2 * factor))
    layer.weight.requires_grad_(learnable)
    return layer


def crop_to(x: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """The top-left ``height`` x ``width`` of an NCHW tensor (undo over-sized upsampling)."""
    return x[:, :, :height, :width]


def pool_to_stride(x: torch.Tensor, stride: int) -> torch.Tensor:
    """Average-pool NCHW ``x`` to ``stride`` (ceil(H/stride) x ceil(W/stride), partial cells
    averaged over their valid pixels), as the height image of fig. 4.14 is downsized."""
    if stride == 1:
        return x
    return F.avg_pool2d(x, stride, stride, ceil_mode=True, count_include_pad=False)


class L2NormScale(nn.Module):
    """x_i* = s_i · x_i / ||x||₂ across channels (thesis eq. 4.9–4.10), s learned per channel.

    x: (N, C, H, W) → (N, C, H, W). ``scale_init`` is the initial s (the thesis: 100 for
    the coarsest classifier, 10 for the others; ParseNet used 10–20).
    """

    def __init__(self, channels: int, scale_init: float, eps: float = 1e-10) -> None:
        super().__init__()
        self.scale = nn.Parameter(torch.full((channels,), float(scale_init)))
        self.eps = eps

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        norm = torch.sqrt((x * x).sum(dim=1, keepdim=True) + self.eps)
        return x / norm * self.scale.view(1, -1, 1, 1)
