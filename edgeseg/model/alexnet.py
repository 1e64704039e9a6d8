"""AlexNet (Krizhevsky et al.) as an FCN-32s: the light HHA stream of thesis config (e).

conv1 11x11/4 → pool → conv2 5x5 → pool → conv3–5 3x3 → pool5 (stride 32) → fc6 6x6 → fc7 →
score → 32x learnable bilinear upsampling. Pools are 3x3/2 with padding 1 and conv1 is padded
by 5, so a stride-s map is ceil(H/s) x ceil(W/s) like the VGG16 stream; the even 6x6 fc6 is
padded by 3 and its one extra row/column cropped.
"""

from __future__ import annotations

import torch
from torch import nn

from edgeseg.model.layers import bilinear_upsampler, crop_to
from edgeseg.model.vgg import scaled


class AlexNetFCN32s(nn.Module):
    """forward(x (N, in_channels, H, W)) → class scores (N, num_classes, H, W)."""

    def __init__(self, *, in_channels: int, num_classes: int, width_multiplier: float,
                 dropout: float) -> None:
        super().__init__()
        c1, c2, c3, c4, c5, fc = (scaled(c, width_multiplier) for c in (96, 256, 384, 384, 256, 4096))
        self.conv1 = nn.Conv2d(in_channels, c1, 11, stride=4, padding=5)
        self.conv2 = nn.Conv2d(c1, c2, 5, padding=2)
        self.conv3 = nn.Conv2d(c2, c3, 3, padding=1)
        self.conv4 = nn.Conv2d(c3, c4, 3, padding=1)
        self.conv5 = nn.Conv2d(c4, c5, 3, padding=1)
        self.pool = nn.MaxPool2d(3, 2, padding=1)
        self.fc6 = nn.Conv2d(c5, fc, 6, padding=3)
        self.fc7 = nn.Conv2d(fc, fc, 1)
        self.relu = nn.ReLU(inplace=True)
        self.drop6 = nn.Dropout(dropout)
        self.drop7 = nn.Dropout(dropout)
        self.score_fr = nn.Conv2d(fc, num_classes, 1)
        self.upscore32 = bilinear_upsampler(num_classes, 32, learnable=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        height, width = x.shape[-2:]
        x = self.pool(self.relu(self.conv1(x)))
        x = self.pool(self.relu(self.conv2(x)))
        x = self.relu(self.conv3(x))
        x = self.relu(self.conv4(x))
        x = self.pool(self.relu(self.conv5(x)))
        h32, w32 = x.shape[-2:]
        x = crop_to(self.drop6(self.relu(self.fc6(x))), h32, w32)
        x = self.drop7(self.relu(self.fc7(x)))
        return crop_to(self.upscore32(self.score_fr(x)), height, width)
