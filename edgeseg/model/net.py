"""SegmentationNet: the FCN (any fusion variant) with the optional CRF-RNN on top.

The one module training, export and tests hold. It checks its inputs against the configuration
before torch sees them, so a wrong channel count or a height map of another size is an
``InputError`` naming both sides instead of a shape error deep inside a convolution.
"""

from __future__ import annotations

import torch
from torch import nn

from edgeseg.config.model import CRFConfig, ModelConfig
from edgeseg.errors import InputError
from edgeseg.model.crf import CRFRNN

DEPTH_CHANNELS = {"rgb": 0, "rgb_h": 1, "rgb_hha": 3}


class SegmentationNet(nn.Module):
    """forward(rgb, depth=None) → class scores (N, num_classes, H, W), float32 logits.

    rgb: (N, 3, H, W) float32, 8-bit colour minus the profile's rgb_mean (RGB order), i.e.
    ``prepare_network_input``'s output. depth: (N, 1, H, W) encoded height (input "rgb_h") or
    (N, 3, H, W) HHA (input "rgb_hha"), minus depth_mean; None for input "rgb". With a CRF the
    scores are the CRF's refined logits; ``forward_fcn`` gives the FCN's scores alone.
    """

    def __init__(self, *, fcn: nn.Module, crf: CRFRNN | None, model_config: ModelConfig,
                 crf_config: CRFConfig, num_classes: int) -> None:
        super().__init__()
        self.fcn = fcn
        self.crf = crf
        self.model_config = model_config
        self.crf_config = crf_config
        self.num_classes = num_classes
        self.depth_channels = DEPTH_CHANNELS[model_config.input]
        # Training may run the FCN under autocast (torch.bfloat16 on CPUs with native bf16,
        # edgeseg.train.levers); the CRF and everything after it stay float32.
        self.fcn_autocast: torch.dtype | None = None

    def check_inputs(self, rgb: torch.Tensor, depth: torch.Tensor | None) -> None:
        """Raise ``InputError`` unless rgb/depth have the shapes this configuration expects."""
        if torch.jit.is_tracing():  # shapes are symbolic while exporting; checked in eager mode
            return
        if not isinstance(rgb, torch.Tensor) or rgb.dim() != 4 or rgb.shape[1] != 3:
            got = tuple(rgb.shape) if isinstance(rgb, torch.Tensor) else type(rgb).__name__
            raise InputError(f"rgb: expected (N, 3, H, W) float32, got {got}")
        if not rgb.is_floating_point():
            raise InputError(f"rgb: expected float32 (8-bit values minus rgb_mean), got {rgb.dtype}")
        kind, channels = self.model_config.input, self.depth_channels
        if channels == 0:
            if depth is not None:
                raise InputError(f"depth: model.input 'rgb' expects no depth image, got "
                                 f"{tuple(depth.shape)}")
            return
        n, _, h, w = rgb.shape
        if depth is None:
            raise InputError(f"depth: model.input {kind!r} expects (N, {channels}, H, W) = "
                             f"{(n, channels, h, w)}, got None")
        if depth.dim() != 4 or depth.shape[1] != channels:
            raise InputError(f"depth: model.input {kind!r} expects {channels} channel(s), got shape "
                             f"{tuple(depth.shape)}")
        if tuple(depth.shape) != (n, channels, h, w):
            raise InputError(f"depth: expected (N, {channels}, H, W) = {(n, channels, h, w)} to match "
                             f"rgb {tuple(rgb.shape)}, got {tuple(depth.shape)}")

    def forward_fcn(self, rgb: torch.Tensor, depth: torch.Tensor | None = None) -> torch.Tensor:
        """The FCN's scores (N, C, H, W) without the CRF."""
        self.check_inputs(rgb, depth)
        if self.depth_channels == 0:
            return self.fcn(rgb)
        return self.fcn(rgb, depth)

    def fcn_scores(self, rgb: torch.Tensor, depth: torch.Tensor | None = None) -> torch.Tensor:
        """``forward_fcn`` under the training lever ``fcn_autocast`` (None: as it is; a dtype:
        the FCN autocast to it), scores (N, C, H, W) always float32 for the CRF and the loss."""
        if self.fcn_autocast is None:
            return self.forward_fcn(rgb, depth)
        with torch.autocast(rgb.device.type, dtype=self.fcn_autocast):
            scores = self.forward_fcn(rgb, depth)
        return scores.float()

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor | None = None) -> torch.Tensor:
        scores = self.fcn_scores(rgb, depth)
        if self.crf is None:
            return scores
        height = depth[:, :1] if self.crf_config.use_height and depth is not None else None
        return self.crf(scores, rgb, height)
