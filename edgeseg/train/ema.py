"""An exponential moving average of a network's weights, for validation and export.

Averaging the last few hundred steps' weights smooths the noise of a high learning rate, so a
short run's averaged net validates better than its last iterate (Polyak averaging; the EMA of
timm and of most segmentation recipes). BatchNorm running statistics are averaged with the
weights; integer buffers (``num_batches_tracked``) are copied.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager

import torch
from torch import nn


class WeightEMA:
    """EMA of ``net.state_dict()``: ``update(net)`` after every optimiser step.

    The decay warms up as min(decay, (1 + t) / (10 + t)) over the t updates so far, so the
    average of a young run is not dominated by its random initialisation.
    """

    def __init__(self, net: nn.Module, decay: float,
                 state: Mapping[str, torch.Tensor] | None = None, updates: int = 0) -> None:
        if not 0.0 < decay < 1.0:
            raise ValueError(f"decay: expected a number in (0, 1), got {decay}")
        self.decay = decay
        self.updates = int(updates)
        source = state if state is not None else net.state_dict()
        self.state = {k: v.detach().clone() for k, v in source.items()}

    def current_decay(self) -> float:
        """The decay the next ``update`` applies."""
        return min(self.decay, (1.0 + self.updates) / (10.0 + self.updates))

    @torch.no_grad()
    def update(self, net: nn.Module) -> None:
        """Move the average towards ``net``'s current weights by one step."""
        decay = self.current_decay()
        for name, value in net.state_dict().items():
            average = self.state[name]
            if average.is_floating_point():
                average.lerp_(value.detach(), 1.0 - decay)
            else:
                average.copy_(value)
        self.updates += 1

    def state_dict(self) -> dict[str, torch.Tensor]:
        """A CPU copy of the averaged weights, keyed like ``net.state_dict()``."""
        return {k: v.detach().cpu().clone() for k, v in self.state.items()}

    @contextmanager
    def applied(self, net: nn.Module) -> Iterator[nn.Module]:
        """``net`` holding the averaged weights inside the block, its own weights after it."""
        own = {k: v.detach().clone() for k, v in net.state_dict().items()}
        net.load_state_dict(self.state)
        try:
            yield net
        finally:
            net.load_state_dict(own)
