"""The training loss: pixel-wise multinomial log-loss with the profile's class balancing.

E = -(1/N) Σ_n w_{l_n} log p_{n, l_n} over the N labelled pixels (thesis eq. 4.4), with
w = 1 (methods ``none`` and ``ignore_subsample``, whose balancing happened in the labels),
per-batch inverse frequencies (``inverse_frequency``) or training-set median frequencies.
``edgeseg.data.balance.weighted_log_loss`` is the numpy reference it is tested against.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from edgeseg.config.data import BalanceConfig
from edgeseg.data.balance import loss_class_weights


def segmentation_loss(scores: torch.Tensor, labels: torch.Tensor, *, balance: BalanceConfig,
                      ignore_index: int = 255,
                      dataset_class_pixels: np.ndarray | None = None) -> torch.Tensor:
    """Scalar loss of scores (N, C, H, W) float logits against labels (N, H, W) int64.

    A batch without labelled pixels gives 0 (still connected to the graph, so DDP's gradient
    all-reduce sees every parameter).
    """
    num_classes = scores.shape[1]
    weights = loss_class_weights(labels.cpu().numpy(), balance, num_classes, ignore_index,
                                 dataset_class_pixels)
    weight = None if weights is None else torch.from_numpy(weights).to(scores.device, scores.dtype)
    log_probs = F.log_softmax(scores, dim=1)
    total = F.nll_loss(log_probs, labels, weight=weight, ignore_index=ignore_index, reduction="sum")
    count = int((labels != ignore_index).sum())
    return total / max(count, 1)
