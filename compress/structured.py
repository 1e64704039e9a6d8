"""Structured filter pruning: whole filters removed, dependency-aware (torch-pruning).

Removing filter k of a convolution also removes channel k of its BatchNorm and input channel k
of every consumer: the next convolution, and for pool3 / pool4 / fc7 the score classifier,
whose input is [features, pooled height] (RGB-H early fusion). ``torch_pruning``'s dependency
graph traces the net and finds those groups. Filters are ranked by L1 norm within each layer,
the same fraction ``ratio`` per layer, removed in rounds with fine-tuning between them
(iterative pruning, as Torch-Pruning and NNCF do), kept counts rounded to a multiple the
engines' convolution kernels block by (``compress.channel_multiple``; docs/export.md has the
8 / 16 / 32 measurement); convolutions with at most ``compress.min_filters`` filters keep
them all: the thin full- and half-resolution blocks of a narrow net are memory-bound in the
engines, so filters removed there cost accuracy and MACs but buy almost no time (measured on
the default model: docs/export.md, "Thin layers"). The decoder (classifiers over a fixed class
count, the fixed bilinear upsamplers) and the CRF keep their shapes. The graph stays dense,
so MACs and measured latency fall (the manifest measures both).
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Iterator

import torch
from torch import nn

from edgeseg.errors import InputError


def round_channels(kept: int, current: int, multiple: int) -> int:
    """The filter count to keep: ``kept`` rounded to the nearest multiple of ``multiple`` (halves
    up), at
    least one multiple, never more than the ``current`` count (layers thinner than one
    multiple keep what they have)."""
    if multiple <= 1:
        return min(max(kept, 1), current)
    rounded = max(multiple, int(kept / multiple + 0.5) * multiple)  # halves round up
    return min(rounded, current)


class IterativeFilterPruner:
    """Removes ``ratio`` of the filters of every convolution of ``net.fcn``'s VGG16 streams
    and fc6/fc7 in ``rounds`` equal rounds (Torch-Pruning's linear schedule: after round k
    each layer keeps C₀ · (1 − ratio · k / rounds) filters, C₀ its original count, rounded by
    ``round_channels`` to ``channel_multiple``). Convolutions with at most ``min_filters``
    filters are left whole (0: none). Between rounds the caller fine-tunes.

    The counts after round k depend only on (C₀, ratio, k, rounds, multiple, min_filters), not on the
    weights, so a resumed run can rebuild the shapes of round k on a fresh copy of the parent
    and load the saved weights into them. ``example_size`` (H, W): the tracing input.
    """

    def __init__(self, net: nn.Module, ratio: float, *, rounds: int = 1, channel_multiple: int = 1,
                 min_filters: int = 0, example_size: tuple[int, int] = (96, 128)) -> None:
        import torch_pruning as tp

        if not 0.0 < ratio < 1.0:
            raise InputError(f"--structured: expected a filter fraction in (0, 1), got {ratio}")
        if rounds < 1:
            raise InputError(f"compress.structured_rounds: expected at least 1, got {rounds}")
        self.net, self.rounds, self.done = net, rounds, 0
        fcn = net.fcn
        h, w = example_size
        inputs: tuple[torch.Tensor, ...] = (torch.randn(1, 3, h, w),)
        if net.depth_channels:
            inputs = inputs + (torch.randn(1, net.depth_channels, h, w),)
        if min_filters < 0:
            raise InputError(f"compress.min_filters: expected 0 or more, got {min_filters}")
        ignored = [m for name, m in fcn.named_modules() if name.endswith("decoder")]
        ignored += [m for m in fcn.modules() if type(m) is nn.Conv2d and m.out_channels <= min_filters]

        class _NearestMultiple(tp.pruner.MagnitudePruner):
            # Torch-Pruning rounds the kept count down, which can leave a thin layer with 0
            # filters at a large multiple; nearest with one multiple at least.
            def _round_to(self, n_pruned: int, current_channels: int, round_to: int) -> int:
                kept = round_channels(current_channels - n_pruned, current_channels, round_to)
                return current_channels - kept

        with _quiet():
            self.pruner = _NearestMultiple(
                fcn, example_inputs=inputs, importance=tp.importance.MagnitudeImportance(p=1),
                pruning_ratio=ratio, iterative_steps=rounds, ignored_layers=ignored,
                round_to=channel_multiple if channel_multiple > 1 else None)

    def step(self) -> None:
        """Run the next round (L1-norm ranking within each layer on the current weights)."""
        if self.done >= self.rounds:
            raise InputError(f"structured pruning: expected at most {self.rounds} rounds, got another")
        fcn = self.net.fcn
        was_training = fcn.training
        fcn.eval()
        with _quiet():
            self.pruner.step()
        fcn.train(was_training)
        self.done += 1


def prune_filters(net: nn.Module, ratio: float, *, channel_multiple: int = 1, min_filters: int = 0,
                  example_size: tuple[int, int] = (96, 128)) -> nn.Module:
    """Remove ``ratio`` of the filters of every FCN convolution with more than ``min_filters``
    at once (one round of ``IterativeFilterPruner``) in place; returns ``net``."""
    IterativeFilterPruner(net, ratio, rounds=1, channel_multiple=channel_multiple,
                          min_filters=min_filters, example_size=example_size).step()
    return net


def filter_counts(net: nn.Module) -> dict[str, int]:
    """Output channels of every Conv2d of ``net.fcn`` by module name."""
    return {name: m.out_channels for name, m in net.fcn.named_modules() if type(m) is nn.Conv2d}


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    # torch-pruning warns about the decoder's per-class scale parameters, which are ignored.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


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
