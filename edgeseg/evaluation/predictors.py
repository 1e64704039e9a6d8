"""The two model kinds ``edgeseg eval`` runs: an edgeseg checkpoint (torch) or an ONNX file.

Both take the same frames through the same preprocessing (``FramePreprocessor.network_input``,
one plane fit per frame as in training) and give
uint8 (H, W) labels, so their metrics on one split can be compared number for number.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Protocol

import numpy as np

from edgeseg.config.schema import Profile
from edgeseg.errors import EdgesegError, InputError
from edgeseg.frame import Frame
from edgeseg.preprocess.pipeline import FramePreprocessor
from edgeseg.runtime.config import RuntimeConfig
from edgeseg.runtime.segmenter import Segmenter


class Predictor(Protocol):
    """What evaluation needs from a model."""

    profile: Profile
    kind: str

    def predict(self, frame: Frame) -> np.ndarray:
        """uint8 (H, W) class indices for one frame."""
        ...


class OnnxPredictor:
    """An exported model through the edge runtime (``edgeseg.runtime.Segmenter``), no torch:
    the stages a robot runs (scale, CRF stage, upsample), so eval measures what ships. Frames
    are independent (one plane fit per frame without a recorded plane, as in training)."""

    kind = "onnx"

    def __init__(self, path: str | Path, threads: int | None = None,
                 config: RuntimeConfig | None = None) -> None:
        if threads is not None and threads < 1:
            raise InputError(f"--threads: expected at least 1, got {threads}")
        config = config or RuntimeConfig(engine="onnxruntime", threads=threads,
                                         plane_policy="per_frame")
        try:
            self.segmenter = Segmenter.from_onnx(path, config)
        except EdgesegError as err:
            if str(path) in str(err):
                raise
            raise type(err)(f"{path}: {err}") from None  # e.g. a bad profile inside the file
        except (KeyError, TypeError, AttributeError, ValueError) as err:
            # The metadata parser met a payload it did not expect (bad JSON, a wrong type, a
            # missing key): the file is at fault, not the program.
            raise InputError(f"{path}: expected valid edgeseg pipeline metadata (edgeseg "
                             f"export writes it), got {type(err).__name__}: {err}") from None
        self.path = Path(path)
        self.profile = self.segmenter.profile
        self.profile.classes.require(self.segmenter.class_names, self.path)

    def predict(self, frame: Frame) -> np.ndarray:
        # The segmenter checks the score channels against the class list (ModelError).
        return self.segmenter(frame).labels


class CheckpointPredictor:
    """An edgeseg checkpoint (``RUN/model.pt`` or ``RUN/<stage>/last.pt``) in torch, eval mode."""

    kind = "checkpoint"

    def __init__(self, path: str | Path, device: str = "cpu", *, without_crf: bool = False) -> None:
        import torch

        from edgeseg.train.checkpoint import load_trained_net
        from edgeseg.train.devices import check_torch_device

        check_torch_device(device)
        self.net, self.profile, _ = load_trained_net(path)
        if without_crf:
            # The same weights with the CRF-RNN taken off: the FCN's own scores (the CRF
            # ablation of issue 14: what the CRF adds to exactly this net).
            self.net.crf = None
        self.path = Path(path)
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
        return labels_from_scores(scores[0].float().cpu().numpy(), self.profile, self.path)


def labels_from_scores(scores: np.ndarray, profile: Profile, path: Path) -> np.ndarray:
    """uint8 (H, W) argmax of float (C, H, W) scores, after checking that C is the number of
    classes and that every score is finite: a model that breaks either would otherwise be
    scored as if it were right (NaN argmaxes to class 0 everywhere)."""
    classes = len(profile.classes.names)
    if scores.ndim != 3 or scores.shape[0] != classes:
        raise InputError(f"{path}: expected scores with one channel per class ({classes}: "
                         f"{list(profile.classes.names)}), got shape {tuple(scores.shape)}")
    if not np.isfinite(scores).all():
        raise InputError(f"{path}: expected finite scores, got "
                         f"{int(np.count_nonzero(~np.isfinite(scores)))} NaN/inf values (a "
                         "damaged model, or NaN/inf in its input)")
    return scores.argmax(0).astype(np.uint8)


def open_model(path: str | Path, *, device: str = "cpu", threads: int | None = None,
               without_crf: bool = False) -> Predictor:
    """``.onnx`` → ``OnnxPredictor``; anything else is read as an edgeseg checkpoint.

    device: a torch device for checkpoints (``cpu``, ``cuda``, ``cuda:N``); ONNX files run on
    ONNX Runtime's CPU provider, so anything but ``cpu`` is an error for them.
    without_crf: evaluate a checkpoint's FCN without its CRF-RNN (checkpoints only).
    """
    path = Path(path)
    if not path.is_file():
        what = "the folder" if path.is_dir() else "missing path"
        raise InputError(f"--model: expected a checkpoint (.pt) or an ONNX file, got {what} "
                         f"{path}")
    if not re.fullmatch(r"cpu|cuda(:\d+)?", device):
        raise InputError(f"--device: expected cpu, cuda or cuda:N, got {device!r}")
    if path.suffix.lower() == ".onnx":
        if without_crf:
            raise InputError(f"--no-crf: expected a checkpoint (.pt), got the ONNX file {path} "
                             "(its CRF is part of the graph)")
        if device != "cpu":
            raise InputError(f"--device: expected cpu for an ONNX model (it runs on ONNX "
                             f"Runtime's CPU provider), got {device!r}")
        return OnnxPredictor(path, threads=threads)
    return CheckpointPredictor(path, device=device, without_crf=without_crf)
