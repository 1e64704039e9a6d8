"""Can a profile's network fit a handful of frames? The overfit check behind the edge profile.

Trains one stage's network (``stage_profile``) on the first ``--frames`` whole frames of a split
— no augmentation, no class balancing, batches of 4 drawn with a fixed seed — with the
profile's optimiser (``train.optimizer``, momentum, weight decay) at the stage's learning rate
held constant, and prints the training-set PA / mIU in eval mode six times. A net that
cannot fit 16 frames in a few hundred steps will not learn the dataset in 90 minutes: this
is how ``profiles/edge.yaml`` chose BatchNorm, Adam and its width (docs/training.md).

Run: ``python -m edgeseg.benchmarks.fit_check --profile edge --data DIR [--stage rgb]
[--frames 16] [--steps 300] [--set k=v ...]``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    import torch
    import torch.nn.functional as F

    from edgeseg.config.loader import load_profile
    from edgeseg.data.reader import DatasetReader
    from edgeseg.data.torch_dataset import SegmentationDataset
    from edgeseg.model import build_model_from_profile
    from edgeseg.train.optim import build_optimizer
    from edgeseg.train.stages import stage_profile
    from edgeseg.train.validation import validate

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="edge")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--data", required=True, help="dataset folder")
    parser.add_argument("--split", default="train")
    parser.add_argument("--stage", default="rgb", choices=("rgb", "rgbh", "crf"))
    parser.add_argument("--frames", type=int, default=16)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--batch", type=int, default=4)
    args = parser.parse_args(argv)

    profile = stage_profile(load_profile(args.profile, args.overrides), args.stage)
    dataset = SegmentationDataset(DatasetReader(args.data, split=args.split), profile)
    samples = [dataset[i] for i in range(min(args.frames, len(dataset)))]
    rgb = torch.stack([s["rgb"] for s in samples])
    depth = torch.stack([s["depth"] for s in samples])
    labels = torch.stack([s["labels"] for s in samples])
    net = build_model_from_profile(profile, seed=profile.train.seed).train()
    optimizer = build_optimizer(net, train=profile.train, stage=profile.train.stage(args.stage))
    generator = torch.Generator().manual_seed(0)
    started = time.perf_counter()
    for step in range(1, args.steps + 1):
        pick = torch.randint(0, len(samples), (args.batch,), generator=generator)
        scores = net(rgb[pick], depth[pick] if net.depth_channels else None)
        loss = F.cross_entropy(scores, labels[pick], ignore_index=profile.classes.ignore_index)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if step % max(1, args.steps // 6) == 0 or step == args.steps:
            s = validate(net, dataset, class_names=profile.classes.names,
                         ignore_index=profile.classes.ignore_index, trimap_widths_px=(),
                         max_frames=len(samples))
            print(f"fit_check: step {step}: loss {float(loss.detach()):.3f}, train PA {s['PA']:.3f}, "
                  f"mIU {s['mIU']:.3f} ({time.perf_counter() - started:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
