"""Can a profile's network fit a handful of frames? The overfit check behind the edge profile.

Trains one stage's network (``stage_profile``) on the first ``frames`` whole frames of a split
— no augmentation, no class balancing, batches drawn with a fixed seed — with the profile's
optimiser (``train.optimizer``, momentum, weight decay) at the stage's learning rate held
constant, and scores the training-set PA / mIU in eval mode six times. A net that cannot fit
16 frames in a few hundred steps will not learn the dataset in 90 minutes: this is how
``profiles/edge.yaml`` chose BatchNorm, Adam and its width (docs/training.md).

Run: ``edgeseg bench fit-check --profile edge --data DIR [--stage rgb] [--frames 16]
[--steps 300] [--set k=v ...]``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from edgeseg.config.schema import Profile
from edgeseg.errors import InputError


@dataclass(frozen=True)
class FitPoint:
    """One score of the fit: the step, its training loss, training-set PA and mIU, seconds."""

    step: int
    loss: float
    pa: float
    miu: float
    seconds: float

    def line(self) -> str:
        """The progress line ``edgeseg bench fit-check`` prints."""
        return (f"fit_check: step {self.step}: loss {self.loss:.3f}, train PA {self.pa:.3f}, "
                f"mIU {self.miu:.3f} ({self.seconds:.0f} s)")


def fit_check(profile: Profile, data: Path, *, split: str = "train", stage: str = "rgb",
              frames: int = 16, steps: int = 300, batch: int = 4,
              on_point: Callable[[FitPoint], None] | None = None) -> list[FitPoint]:
    """Train ``stage``'s network of ``profile`` on ``frames`` frames of ``data``/``split`` for
    ``steps`` steps of ``batch`` frames; returns the six (or fewer) scores along the way."""
    import torch
    import torch.nn.functional as F

    from edgeseg.data.reader import DatasetReader
    from edgeseg.data.torch_dataset import SegmentationDataset
    from edgeseg.model import build_model_from_profile
    from edgeseg.train.optim import build_optimizer
    from edgeseg.train.stages import stage_profile
    from edgeseg.train.validation import validate

    for name, value in (("frames", frames), ("steps", steps), ("batch", batch)):
        if value < 1:
            raise InputError(f"--{name}: expected at least 1, got {value}")
    profile = stage_profile(profile, stage)
    dataset = SegmentationDataset(DatasetReader(data, split=split), profile)
    samples = [dataset[i] for i in range(min(frames, len(dataset)))]
    rgb = torch.stack([s["rgb"] for s in samples])
    depth = torch.stack([s["depth"] for s in samples])
    labels = torch.stack([s["labels"] for s in samples])
    net = build_model_from_profile(profile, seed=profile.train.seed).train()
    optimizer = build_optimizer(net, train=profile.train, stage=profile.train.stage(stage))
    generator = torch.Generator().manual_seed(0)
    torch.manual_seed(0)  # dropout masks: the same fit in any process, whatever ran before
    started = time.perf_counter()
    points = []
    for step in range(1, steps + 1):
        pick = torch.randint(0, len(samples), (batch,), generator=generator)
        scores = net(rgb[pick], depth[pick] if net.depth_channels else None)
        loss = F.cross_entropy(scores, labels[pick], ignore_index=profile.classes.ignore_index)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if step % max(1, steps // 6) == 0 or step == steps:
            s = validate(net, dataset, class_names=profile.classes.names,
                         ignore_index=profile.classes.ignore_index, trimap_widths_px=(),
                         max_frames=len(samples))
            points.append(FitPoint(step, float(loss.detach()), s["PA"], s["mIU"],
                                   time.perf_counter() - started))
            if on_point is not None:
                on_point(points[-1])
    return points
