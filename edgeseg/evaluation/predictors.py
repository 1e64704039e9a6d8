"""The two model kinds ``edgeseg eval`` runs: an edgeseg checkpoint (torch) or an ONNX file.

Both take the same frames through the same preprocessing (``FramePreprocessor.network_input``,
one plane fit per frame as in training) and give
uint8 (H, W) labels, so their metrics on one split can be compared number for number.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np

from edgeseg.config.schema import Profile
from edgeseg.errors import InputError
from edgeseg.frame import Frame
from edgeseg.preprocess.pipeline import FramePreprocessor
from edgeseg.runtime.segmenter import OnnxSegmenter


class Predictor(Protocol):
    """What evaluation needs from a model."""

    profile: Profile
    kind: str

    def predict(self, frame: Frame) -> np.ndarray:
        """uint8 (H, W) class indices for one frame."""
        ...


class OnnxPredictor:
    """An exported model on ONNX Runtime (``edgeseg.runtime.segmenter``), no torch."""

    kind = "onnx"

    def __init__(self, path: str | Path, threads: int | None = None) -> None:
        self.segmenter = OnnxSegmenter(path, threads=threads, plane_policy="per_frame")
        self.profile = self.segmenter.profile

    def predict(self, frame: Frame) -> np.ndarray:
        return self.segmenter.segment(frame).labels


class CheckpointPredictor:
    """An edgeseg checkpoint (``RUN/model.pt`` or ``RUN/<stage>/last.pt``) in torch, eval mode."""

    kind = "checkpoint"

    def __init__(self, path: str | Path, device: str = "cpu") -> None:
        import torch

        from edgeseg.train.checkpoint import load_trained_net

        self.net, self.profile, _ = load_trained_net(path)
        self.device = torch.device(device)
        self.net.to(self.device).eval()
        self.preprocessor = FramePreprocessor(self.profile.ground, self.profile.encoding,
                                              plane_policy="per_frame")

    def predict(self, frame: Frame) -> np.ndarray:
        import torch

        net_input = self.preprocessor.network_input(frame)
        with torch.no_grad():
            scores = self.net(torch.from_numpy(net_input.rgb)[None].to(self.device),
                              torch.from_numpy(net_input.depth)[None].to(self.device)
                              if self.net.depth_channels else None)
        return scores[0].argmax(0).to(torch.uint8).cpu().numpy()


def open_model(path: str | Path, *, device: str = "cpu", threads: int | None = None) -> Predictor:
    """``.onnx`` → ``OnnxPredictor``; anything else is read as an edgeseg checkpoint."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"--model: expected a checkpoint (.pt) or an ONNX file, got missing path "
                         f"{path}")
    if path.suffix.lower() == ".onnx":
        return OnnxPredictor(path, threads=threads)
    return CheckpointPredictor(path, device=device)
