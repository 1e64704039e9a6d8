"""Validation during training: whole frames of the val split → confusion → thesis metrics."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from edgeseg.data.torch_dataset import SegmentationDataset
from edgeseg.evaluation.metrics import ConfusionAccumulator
from edgeseg.model.net import SegmentationNet


def predict_labels(net: SegmentationNet, rgb: torch.Tensor, depth: torch.Tensor | None) -> np.ndarray:
    """uint8 (N, H, W) argmax labels of ``net`` in eval mode on batched inputs."""
    with torch.no_grad():
        scores = net(rgb, depth if net.depth_channels else None)
    # argmax along the class axis of an NCHW tensor takes torch's strided path, about 12 ms
    # for one 6 x 180 x 320 frame against 1 ms along the innermost axis: the class axis is
    # moved last (a copy for NCHW scores, none for channels-last). Same ties: the first class.
    return scores.permute(0, 2, 3, 1).contiguous().argmax(-1).to(torch.uint8).cpu().numpy()


def frames_validated(available: int, max_frames: int) -> int:
    """How many of ``available`` validation frames a validation reads (``max_frames`` <= 0:
    all)."""
    return available if max_frames <= 0 else min(max_frames, available)


def validate(net: SegmentationNet, frames: SegmentationDataset, *, class_names: Sequence[str],
             ignore_index: int, trimap_widths_px: Sequence[float], max_frames: int = 0,
             device: torch.device | None = None) -> dict[str, Any]:
    """``ConfusionAccumulator.scores()`` of ``net`` over (the first ``max_frames`` of) ``frames``.

    The net is put in eval mode (CRF with its inference iterations) and back in train mode.
    """
    device = device or torch.device("cpu")
    accumulator = ConfusionAccumulator(class_names, ignore_index, trimap_widths_px)
    count = frames_validated(len(frames), max_frames)
    was_training = net.training
    net.eval()
    try:
        for index in range(count):
            sample = frames[index]
            rgb = sample["rgb"][None].to(device)
            depth = sample["depth"][None].to(device)
            predicted = predict_labels(net, rgb, depth)[0]
            accumulator.add(sample["labels"].numpy(), predicted)
    finally:
        net.train(was_training)
    return accumulator.scores()
