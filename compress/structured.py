"""Structured filter pruning: whole filters removed, dependency-aware (torch-pruning).

Removing filter k of a convolution also removes channel k of its BatchNorm and input channel k
of every consumer: the next convolution, and for pool3 / pool4 / fc7 the score classifier,
whose input is [features, pooled height] (RGB-H early fusion). ``torch_pruning``'s dependency
graph traces the net and finds those groups. Filters are ranked by L1 norm within each layer,
the same fraction ``ratio`` per layer; the decoder (classifiers over a fixed class count, the
fixed bilinear upsamplers) and the CRF keep their shapes. The graph stays dense, so MACs and
measured latency fall (the manifest measures both).
"""

from __future__ import annotations

import torch
from torch import nn

from edgeseg.errors import InputError


def prune_filters(net: nn.Module, ratio: float, *, example_size: tuple[int, int] = (96, 128)) -> nn.Module:
    """Remove ``ratio`` of the filters of every convolution of ``net.fcn``'s VGG16 streams and
    fc6/fc7 in place; returns ``net``. ``example_size`` (H, W): the tracing input."""
    import warnings

    import torch_pruning as tp

    if not 0.0 < ratio < 1.0:
        raise InputError(f"--structured: expected a filter fraction in (0, 1), got {ratio}")
    fcn = net.fcn
    h, w = example_size
    inputs: tuple[torch.Tensor, ...] = (torch.randn(1, 3, h, w),)
    if net.depth_channels:
        inputs = inputs + (torch.randn(1, net.depth_channels, h, w),)
    ignored = [m for name, m in fcn.named_modules() if name.endswith("decoder")]
    was_training = fcn.training
    fcn.eval()
    with warnings.catch_warnings():
        # torch-pruning warns about the decoder's per-class scale parameters, which are ignored.
        warnings.simplefilter("ignore")
        pruner = tp.pruner.MagnitudePruner(fcn, example_inputs=inputs,
                                           importance=tp.importance.MagnitudeImportance(p=1),
                                           pruning_ratio=ratio, ignored_layers=ignored)
        pruner.step()
    fcn.train(was_training)
    return net


def fcn_macs(net: nn.Module, height: int, width: int) -> int:
    """Multiply-accumulates of the FCN's convolutions (CRF excluded) on one (height x width)
    frame: Σ output elements · (C_in / groups) · kh · kw for Conv2d and ConvTranspose2d."""
    total = [0]

    def hook(module: nn.Module, args: tuple, output: torch.Tensor) -> None:
        kh, kw = module.kernel_size
        if isinstance(module, nn.ConvTranspose2d):
            total[0] += args[0].numel() * module.out_channels // module.groups * kh * kw
        else:
            total[0] += output.numel() * module.in_channels // module.groups * kh * kw

    from edgeseg.compress.hashing import HashedConv2d

    handles = []
    for m in net.fcn.modules():
        if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
            handles.append(m.register_forward_hook(hook))
        elif isinstance(m, HashedConv2d):
            handles.append(m.register_forward_hook(
                lambda mod, args, out: total.__setitem__(
                    0, total[0] + out.numel() * mod.spec.shape[1] * mod.spec.shape[2] * mod.spec.shape[3])))
    try:
        with torch.no_grad():
            rgb = torch.zeros(1, 3, height, width)
            depth = torch.zeros(1, net.depth_channels, height, width) if net.depth_channels else None
            net.eval().forward_fcn(rgb, depth)
    finally:
        for handle in handles:
            handle.remove()
    return total[0]
