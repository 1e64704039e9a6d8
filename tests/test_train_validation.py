"""Validation during training: the labels it scores and how many frames it reads."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from edgeseg.train.validation import frames_validated, predict_labels


class FixedScores(torch.nn.Module):
    """A stand-in net that returns the scores it was given, in the memory format asked."""

    depth_channels = 0

    def __init__(self, scores: torch.Tensor) -> None:
        super().__init__()
        self.scores = scores

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor | None) -> torch.Tensor:
        return self.scores


@pytest.mark.parametrize("memory_format", [torch.contiguous_format, torch.channels_last])
def test_predicted_labels_are_numpys_argmax_with_its_ties(memory_format: torch.memory_format) -> None:
    rng = np.random.default_rng(0)
    # Small integers: many pixels have two or more classes at the maximum (a tie goes to the
    # first class, as np.argmax does).
    scores = rng.integers(0, 3, size=(2, 6, 9, 13)).astype(np.float32)
    tensor = torch.from_numpy(scores).contiguous(memory_format=memory_format)
    labels = predict_labels(FixedScores(tensor), torch.zeros(2, 3, 9, 13), None)
    expected = scores.argmax(axis=1)
    ties = (scores == scores.max(axis=1, keepdims=True)).sum(axis=1) > 1
    assert ties.mean() > 0.3
    assert labels.dtype == np.uint8 and labels.shape == (2, 9, 13)
    np.testing.assert_array_equal(labels, expected)


def test_frames_validated_reads_all_or_the_first_max_frames() -> None:
    assert frames_validated(140, 0) == 140
    assert frames_validated(140, -1) == 140
    assert frames_validated(140, 40) == 40
    assert frames_validated(20, 40) == 20
