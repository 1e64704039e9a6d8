"""VGG16 (Simonyan & Zisserman; thesis fig. 4.5) convolutionalised: conv1_1 … pool5, fc6, fc7.

Layer names follow the thesis/Caffe model (``conv3_2``, ``fc6``); ``TORCHVISION_CONV_INDEX``
maps them to torchvision's ``features.N`` keys for weight import. Channel counts are scaled
by a width multiplier so tests use thin versions of the same graph.
"""

from __future__ import annotations

import torch
from torch import nn

# (stage, convs per stage, channels at full width)
VGG16_STAGES = ((1, 2, 64), (2, 2, 128), (3, 3, 256), (4, 3, 512), (5, 3, 512))
CONV_NAMES = tuple(f"conv{s}_{i + 1}" for s, n, _ in VGG16_STAGES for i in range(n))
# torchvision.models.vgg16().features indices of the 13 convolutions (ReLU/pool in between).
TORCHVISION_CONV_INDEX = dict(zip(CONV_NAMES, (0, 2, 5, 7, 10, 12, 14, 17, 19, 21, 24, 26, 28)))


def scaled(channels: int, width_multiplier: float) -> int:
    """A channel count thinned by ``width_multiplier`` (at least 1)."""
    return max(1, int(round(channels * width_multiplier)))


class VGG16Features(nn.Module):
    """conv1_1 … pool5 with ReLUs; 2x2 max-pools in ceil mode so any input size works.

    ``batch_norm`` puts a BatchNorm (``bn1_1`` …) between each convolution and its ReLU: not
    in the thesis (it fine-tuned ImageNet weights); it lets thin nets train from scratch, and
    the ONNX export (eval mode) folds it into the convolution.

    forward(x (N, in_channels, H, W)) → (pool3, pool4, pool5) at strides 8, 16, 32.
    """

    def __init__(self, in_channels: int = 3, width_multiplier: float = 1.0,
                 batch_norm: bool = False) -> None:
        super().__init__()
        self.channels: dict[str, int] = {}
        self.batch_norm = batch_norm
        previous = in_channels
        for stage, count, width in VGG16_STAGES:
            for i in range(count):
                out = scaled(width, width_multiplier)
                self.add_module(f"conv{stage}_{i + 1}", nn.Conv2d(previous, out, 3, padding=1))
                if batch_norm:
                    self.add_module(f"bn{stage}_{i + 1}", nn.BatchNorm2d(out))
                previous = out
            self.channels[f"pool{stage}"] = previous
        self.relu = nn.ReLU(inplace=True)
        self.pool = nn.MaxPool2d(2, 2, ceil_mode=True)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        pools = []
        for stage, count, _ in VGG16_STAGES:
            for i in range(count):
                x = getattr(self, f"conv{stage}_{i + 1}")(x)
                if self.batch_norm:
                    x = getattr(self, f"bn{stage}_{i + 1}")(x)
                x = self.relu(x)
            x = self.pool(x)
            pools.append(x)
        return pools[2], pools[3], pools[4]


class FullyConvHead(nn.Module):
    """fc6 (k x k conv, "same" padding, optional dilation) → ReLU → dropout → fc7 (1x1) → ReLU →
    dropout: the fully connected layers of VGG16 as convolutions (thesis fig. 2.7);
    ``batch_norm`` adds ``bn6`` / ``bn7`` before the ReLUs (see ``VGG16Features``).

    forward(pool5 (N, C5, h, w)) → fc7 (N, fc_channels, h, w).
    """

    def __init__(self, in_channels: int, fc_channels: int, kernel_size: int, dilation: int,
                 dropout: float, batch_norm: bool = False) -> None:
        super().__init__()
        self.fc6 = nn.Conv2d(in_channels, fc_channels, kernel_size,
                             padding=dilation * (kernel_size // 2), dilation=dilation)
        self.fc7 = nn.Conv2d(fc_channels, fc_channels, 1)
        self.bn6 = nn.BatchNorm2d(fc_channels) if batch_norm else nn.Identity()
        self.bn7 = nn.BatchNorm2d(fc_channels) if batch_norm else nn.Identity()
        self.relu = nn.ReLU(inplace=True)
        self.drop6 = nn.Dropout(dropout)
        self.drop7 = nn.Dropout(dropout)
        self.out_channels = fc_channels

    def forward(self, pool5: torch.Tensor) -> torch.Tensor:
        x = self.drop6(self.relu(self.bn6(self.fc6(pool5))))
        return self.drop7(self.relu(self.bn7(self.fc7(x))))
