"""Weight initialisation from scratch (thesis § 4.4.1): MSRA (He et al.) or Xavier (Glorot).

Convolutions get the selected filler with zero bias; the 1x1 classifiers (``score_*``) a
Gaussian with a small standard deviation; transposed convolutions keep their bilinear
weights, L2 scales and CRF parameters their configured initial values.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import nn


def init_weights(net: nn.Module, *, method: Literal["msra", "xavier"], classifier_std: float,
                 seed: int | None = 0) -> None:
    """Re-initialise every convolution of ``net`` in place (see the module docstring)."""
    generator = torch.Generator().manual_seed(seed) if seed is not None else None
    with torch.no_grad():
        for name, module in net.named_modules():
            if not isinstance(module, nn.Conv2d):
                continue
            weight = module.weight
            if name.rsplit(".", 1)[-1].startswith("score"):
                weight.normal_(0.0, classifier_std, generator=generator)
            elif method == "msra":
                fan_in = weight.shape[1] * weight.shape[2] * weight.shape[3]
                weight.normal_(0.0, (2.0 / fan_in) ** 0.5, generator=generator)
            else:
                fan_in = weight.shape[1] * weight.shape[2] * weight.shape[3]
                fan_out = weight.shape[0] * weight.shape[2] * weight.shape[3]
                bound = (6.0 / (fan_in + fan_out)) ** 0.5
                weight.uniform_(-bound, bound, generator=generator)
            if module.bias is not None:
                module.bias.zero_()
