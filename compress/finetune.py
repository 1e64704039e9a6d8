"""Brief fine-tuning of a compressed network with the training recipe (thesis § 4.5 stages).

Compression changes a trained net (decimated fc6, pruned or hashed weights, removed filters);
a few hundred steps of the training loop's own pieces — the profile's augmentation, random
crops, loss and optimiser — recover most of what it costs. The recipe is the profile's last
stage (``crf`` for a net with a CRF: unbalanced where the profile says so), at its learning
rate unless given. ``after_step`` runs after every optimiser step: pruning re-applies its masks
there (pruned weights stay zero) and raises the sparsity on its schedule.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from edgeseg.config.schema import Profile
from edgeseg.config.train import STAGE_ORDER
from edgeseg.errors import InputError

AfterStep = Callable[[int], None]


def finetune(net: torch.nn.Module, profile: Profile, data_dir: str | Path, *, steps: int,
             learning_rate: float | None = None, after_step: AfterStep | None = None,
             progress: bool = False, seed: int = 0) -> list[float]:
    """Train ``net`` (a ``SegmentationNet``, modified in place) for ``steps`` optimiser steps on
    the train split of ``data_dir``; returns the loss of each step. Leaves ``net`` in eval mode.

    after_step(step): called after each step with the 1-based step number.
    """
    from edgeseg.data.reader import DatasetReader
    from edgeseg.data.torch_dataset import SegmentationDataset
    from edgeseg.train.loss import segmentation_loss
    from edgeseg.train.optim import build_optimizer, build_scheduler
    from edgeseg.train.samples import PositionSampler, SampleStream, dropout_seed

    if steps < 1:
        raise InputError(f"--finetune-steps: expected at least 1, got {steps}")
    cfg = profile.train
    stage = "crf" if getattr(net, "crf", None) is not None else cfg.stages[-1]
    stage_cfg = cfg.stage(stage)
    if learning_rate is not None:
        stage_cfg = replace(stage_cfg, learning_rate=learning_rate)
    stage_cfg = replace(stage_cfg, iterations=steps)
    reader = DatasetReader(data_dir, split=cfg.train_split, validate=False)
    if len(reader) == 0:
        raise InputError(f"--data {data_dir}: expected frames in split {cfg.train_split!r}, got none")
    profile.classes.require(reader.info.class_names, reader.info.root)
    balance = profile.balance if stage_cfg.balance else replace(profile.balance, method="none")
    frames = SegmentationDataset(reader, profile, augment=cfg.augment,
                                 balance_labels=stage_cfg.balance, seed=seed)
    class_pixels = reader.class_pixels() if balance.method == "median_frequency" else None
    # A stage index past the training stages: fine-tuning draws samples the training did not.
    stage_index = len(STAGE_ORDER) + 1
    stream = SampleStream(frames, seed=seed, stage_index=stage_index, crop_size=cfg.crop_size,
                          ignore_index=profile.classes.ignore_index)
    sampler = PositionSampler(start_step=0, end_step=steps, batch_size=cfg.batch_size,
                              accumulate_steps=cfg.accumulate_steps, rank=0, world_size=1)
    loader = torch.utils.data.DataLoader(stream, batch_size=cfg.batch_size, sampler=sampler,
                                         num_workers=0)
    optimizer = build_optimizer(net, train=cfg, stage=stage_cfg)
    scheduler = build_scheduler(optimizer, train=cfg, iterations=steps)
    net.train()
    batches = iter(loader)
    losses: list[float] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=steps, desc="fine-tune", unit="step", dynamic_ncols=True)
    try:
        for step in range(1, steps + 1):
            optimizer.zero_grad(set_to_none=True)
            step_losses = []
            for _ in range(cfg.accumulate_steps):
                batch = next(batches)
                torch.manual_seed(dropout_seed(seed, stage_index, int(batch["position"][0])))
                depth = batch["depth"] if net.depth_channels else None
                loss = segmentation_loss(net(batch["rgb"], depth), batch["labels"], balance=balance,
                                         ignore_index=profile.classes.ignore_index,
                                         dataset_class_pixels=class_pixels)
                (loss / cfg.accumulate_steps).backward()
                step_losses.append(float(loss.detach()))
            optimizer.step()
            scheduler.step()
            losses.append(float(np.mean(step_losses)))
            if not np.isfinite(losses[-1]):
                raise InputError(f"fine-tuning: expected a finite loss, got {losses[-1]} at step "
                                 f"{step} (lower --finetune-lr)")
            if after_step is not None:
                with torch.no_grad():
                    after_step(step)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{losses[-1]:.4f}")
    finally:
        if bar is not None:
            bar.close()
        net.eval()
    return losses
