"""FCN-8s skip architecture (thesis § 2.2.3, fig. 2.8, § 4.4.2) and its RGB-D fusion variants.

Scores on fc7 (stride 32), pool4 (16) and pool3 (8) are fused by element-wise sums after 2x,
2x upsampling; the stride-8 result is upsampled 8x. Options: L2-normalised scores with learned
per-class scale (fig. 4.8), the height image pooled to each classifier's stride and
concatenated to its features (RGB-H, fig. 4.14), two-stream RGB-HHA nets fused early (fc7
concatenation) or late (score sum). All modules return (N, num_classes, H, W) scores for an
(N, ·, H, W) input of any size.
"""

from __future__ import annotations

import torch
from torch import nn

from edgeseg.model.layers import L2NormScale, bilinear_upsampler, crop_to, pool_to_stride
from edgeseg.model.vgg import FullyConvHead, VGG16Features


class SkipDecoder(nn.Module):
    """score_fr / score_pool4 / score_pool3 classifiers, optional L2 normalisation, fusion, 8x up.

    forward(fc7, pool4, pool3, height=None, size=(H, W)) → scores (N, C, H, W); ``height``
    (N, 1, H, W) is pooled to strides 32/16/8 and concatenated to each classifier's input.
    """

    def __init__(self, *, fc7_channels: int, pool4_channels: int, pool3_channels: int,
                 num_classes: int, height_channels: int, score_l2_norm: bool,
                 score_scale_init: tuple[float, float, float], learn_final_upsample: bool) -> None:
        super().__init__()
        self.height_channels = height_channels
        self.score_fr = nn.Conv2d(fc7_channels + height_channels, num_classes, 1)
        self.score_pool4 = nn.Conv2d(pool4_channels + height_channels, num_classes, 1)
        self.score_pool3 = nn.Conv2d(pool3_channels + height_channels, num_classes, 1)
        self.norms = None
        if score_l2_norm:
            self.norms = nn.ModuleList(L2NormScale(num_classes, s) for s in score_scale_init)
        # thesis § 4.4.2: the 2x layers are bilinear and fixed, the last 8x one is learned.
        self.upscore2 = bilinear_upsampler(num_classes, 2, learnable=False)
        self.upscore_pool4 = bilinear_upsampler(num_classes, 2, learnable=False)
        self.upscore8 = bilinear_upsampler(num_classes, 8, learnable=learn_final_upsample)

    def _classify(self, index: int, layer: nn.Conv2d, features: torch.Tensor,
                  height: torch.Tensor | None, stride: int) -> torch.Tensor:
        if height is not None:
            features = torch.cat([features, pool_to_stride(height, stride)], dim=1)
        scores = layer(features)
        return self.norms[index](scores) if self.norms is not None else scores

    def forward(self, fc7: torch.Tensor, pool4: torch.Tensor, pool3: torch.Tensor,
                height: torch.Tensor | None, size: tuple[int, int]) -> torch.Tensor:
        s32 = self._classify(0, self.score_fr, fc7, height, 32)
        s16 = self._classify(1, self.score_pool4, pool4, height, 16)
        s8 = self._classify(2, self.score_pool3, pool3, height, 8)
        # contract: stride-s maps are ceil(H/s) large, so each 2x upsampling covers the next.
        fuse16 = crop_to(self.upscore2(s32), s16.shape[2], s16.shape[3]) + s16
        fuse8 = crop_to(self.upscore_pool4(fuse16), s8.shape[2], s8.shape[3]) + s8
        return crop_to(self.upscore8(fuse8), size[0], size[1])


def _decoder(features: VGG16Features, head: FullyConvHead, *, fc7_channels: int, num_classes: int,
             height_channels: int, score_l2_norm: bool, score_scale_init: tuple[float, float, float],
             learn_final_upsample: bool) -> SkipDecoder:
    return SkipDecoder(fc7_channels=fc7_channels, pool4_channels=features.channels["pool4"],
                       pool3_channels=features.channels["pool3"], num_classes=num_classes,
                       height_channels=height_channels, score_l2_norm=score_l2_norm,
                       score_scale_init=score_scale_init, learn_final_upsample=learn_final_upsample)


class FCN8s(nn.Module):
    """VGG16 FCN-8s; with ``height_channels=1`` the RGB-H net of fig. 4.14.

    forward(x (N, in_channels, H, W), height (N, 1, H, W) | None) → scores (N, C, H, W).
    """

    def __init__(self, *, in_channels: int, num_classes: int, width_multiplier: float,
                 fc_channels: int, fc6_kernel: int, fc6_dilation: int, dropout: float,
                 height_channels: int, score_l2_norm: bool,
                 score_scale_init: tuple[float, float, float], learn_final_upsample: bool,
                 batch_norm: bool = False) -> None:
        super().__init__()
        self.features = VGG16Features(in_channels, width_multiplier, batch_norm)
        self.head = FullyConvHead(self.features.channels["pool5"], fc_channels, fc6_kernel,
                                  fc6_dilation, dropout, batch_norm)
        self.decoder = _decoder(self.features, self.head, fc7_channels=fc_channels,
                                num_classes=num_classes, height_channels=height_channels,
                                score_l2_norm=score_l2_norm, score_scale_init=score_scale_init,
                                learn_final_upsample=learn_final_upsample)

    def forward(self, x: torch.Tensor, height: torch.Tensor | None = None) -> torch.Tensor:
        pool3, pool4, pool5 = self.features(x)
        return self.decoder(self.head(pool5), pool4, pool3, height, (x.shape[2], x.shape[3]))


class EarlyFusionFCN(nn.Module):
    """RGB-HHA early fusion (thesis § 4.4.3): fc7 of a colour and an HHA VGG16 concatenated
    (optionally each L2-normalised with learned scale) under one score_fr; colour skips.

    forward(rgb (N, 3, H, W), hha (N, 3, H, W)) → scores (N, C, H, W).
    """

    def __init__(self, *, num_classes: int, width_multiplier: float, fc_channels: int,
                 fc6_kernel: int, fc6_dilation: int, dropout: float, score_l2_norm: bool,
                 score_scale_init: tuple[float, float, float], fc7_l2_norm: bool,
                 fc7_scale_init: float, learn_final_upsample: bool,
                 batch_norm: bool = False) -> None:
        super().__init__()
        self.rgb_features = VGG16Features(3, width_multiplier, batch_norm)
        self.depth_features = VGG16Features(3, width_multiplier, batch_norm)
        pool5 = self.rgb_features.channels["pool5"]
        self.rgb_head = FullyConvHead(pool5, fc_channels, fc6_kernel, fc6_dilation, dropout,
                                      batch_norm)
        self.depth_head = FullyConvHead(pool5, fc_channels, fc6_kernel, fc6_dilation, dropout,
                                        batch_norm)
        self.fc7_norms = None
        if fc7_l2_norm:
            self.fc7_norms = nn.ModuleList(L2NormScale(fc_channels, fc7_scale_init) for _ in range(2))
        self.decoder = _decoder(self.rgb_features, self.rgb_head, fc7_channels=2 * fc_channels,
                                num_classes=num_classes, height_channels=0,
                                score_l2_norm=score_l2_norm, score_scale_init=score_scale_init,
                                learn_final_upsample=learn_final_upsample)

    def forward(self, rgb: torch.Tensor, hha: torch.Tensor) -> torch.Tensor:
        pool3, pool4, pool5 = self.rgb_features(rgb)
        fc7_rgb = self.rgb_head(pool5)
        fc7_depth = self.depth_head(self.depth_features(hha)[2])
        if self.fc7_norms is not None:
            fc7_rgb, fc7_depth = self.fc7_norms[0](fc7_rgb), self.fc7_norms[1](fc7_depth)
        fc7 = torch.cat([fc7_rgb, fc7_depth], dim=1)
        return self.decoder(fc7, pool4, pool3, None, (rgb.shape[2], rgb.shape[3]))


class LateFusionFCN(nn.Module):
    """RGB-HHA late fusion (thesis § 4.4.3): the scores of a colour and an HHA net summed.

    forward(rgb (N, 3, H, W), hha (N, 3, H, W)) → scores (N, C, H, W).
    """

    def __init__(self, rgb_net: nn.Module, depth_net: nn.Module) -> None:
        super().__init__()
        self.rgb_net = rgb_net
        self.depth_net = depth_net

    def forward(self, rgb: torch.Tensor, hha: torch.Tensor) -> torch.Tensor:
        return self.rgb_net(rgb) + self.depth_net(hha)
