"""SGD with momentum and L2 weight decay (thesis § 4.3) or Adam(W), and the learning-rate schedule.

Weight decay applies to convolution kernels only: biases, L2-normalisation scales and CRF
weights are not pulled towards zero (Caffe's FCN recipe sets ``decay_mult: 0`` on biases).
The CRF's parameters have their own learning rate (``train.crf_lr_multiplier``).
Frozen tensors (the fixed bilinear 2x upsamplers, thesis § 4.4.2) are not optimised.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from edgeseg.config.train import StageConfig, TrainConfig


def build_optimizer(net: nn.Module, *, train: TrainConfig, stage: StageConfig,
                    fused: bool = False) -> torch.optim.Optimizer:
    """``train.optimizer`` over ``net``'s trainable parameters: groups with and without
    weight decay (SGD: L2 added to the gradient; Adam: decoupled, as AdamW), and, when the
    net has a CRF, a third group of its parameters (undecayed) at ``stage.learning_rate x
    train.crf_lr_multiplier``. The schedule scales every group's rate by the same factor.

    fused: torch's fused kernel (the ``fused_optimizer`` lever): the same update in one pass
    per parameter, equal to the default implementation up to float32 rounding."""
    decay, no_decay, crf = [], [], []
    for name, param in net.named_parameters():
        if not param.requires_grad:
            continue
        if name.startswith("crf."):
            crf.append(param)
        elif param.dim() > 1:
            decay.append(param)
        else:
            no_decay.append(param)
    groups = [{"params": decay, "weight_decay": train.weight_decay},
              {"params": no_decay, "weight_decay": 0.0}]
    if crf:
        groups.append({"params": crf, "weight_decay": 0.0,
                       "lr": stage.learning_rate * train.crf_lr_multiplier})
    # Not fused: torch's default implementation (on a CPU the loop over parameter tensors).
    kernel = {"fused": True} if fused else {}
    if train.optimizer == "adam":
        return torch.optim.AdamW(groups, lr=stage.learning_rate, betas=(train.momentum, 0.999),
                                 **kernel)
    return torch.optim.SGD(groups, lr=stage.learning_rate, momentum=train.momentum, **kernel)


def learning_rate_factor(step: int, *, train: TrainConfig, iterations: int) -> float:
    """The schedule's multiplier of the base learning rate at optimiser step ``step``.

    A warm-up (``train.warmup_steps``) ramps linearly from 1/warmup to 1 over its steps; the
    schedule then runs over the remaining steps (warm-up + cosine = the one-cycle shape).
    """
    warmup = min(train.warmup_steps, max(iterations - 1, 0))
    if step < warmup:
        return (step + 1) / warmup
    step, iterations = step - warmup, iterations - warmup
    if train.lr_schedule == "poly":
        return max(0.0, 1.0 - step / iterations) ** train.lr_power
    if train.lr_schedule == "step":
        return train.lr_gamma ** (step // train.lr_step_every)
    if train.lr_schedule == "cosine":
        return 0.5 * (1.0 + math.cos(math.pi * min(step / iterations, 1.0)))
    return 1.0


def uses_fused_kernel(optimizer: torch.optim.Optimizer) -> bool:
    """Whether ``optimizer`` steps with torch's fused kernel. After ``load_state_dict`` this is
    the saved state's kernel: torch restores each group's ``fused`` with the state."""
    return any(bool(group.get("fused")) for group in optimizer.param_groups)


def build_scheduler(optimizer: torch.optim.Optimizer, *, train: TrainConfig,
                    iterations: int) -> torch.optim.lr_scheduler.LambdaLR:
    """A ``LambdaLR`` stepping once per optimiser step with ``learning_rate_factor``."""
    return torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda step: learning_rate_factor(step, train=train, iterations=iterations))
