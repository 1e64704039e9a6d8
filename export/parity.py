"""Real frames for export checks: network inputs through the one preprocessing, and the
comparison of a graph against its parent (torch net or ONNX file) on them.

Random noise is a poor test input for a segmentation net (every pixel is an outlier and
argmax ties are frequent); parity is measured on frames of a dataset split, preprocessed by
``FramePreprocessor.network_input`` exactly as the runtime does.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from edgeseg.config.schema import Profile
from edgeseg.errors import InputError
from edgeseg.runtime.model_file import INPUT_DEPTH, INPUT_RGB, OUTPUT_SCORES


@dataclass(frozen=True)
class NetFrame:
    """One frame as the network sees it: rgb (3, H, W) float32, depth (D, H, W) float32 or
    None, labels (H, W) uint8 class indices (ignore_index where unlabelled)."""

    name: str
    rgb: np.ndarray
    depth: np.ndarray | None
    labels: np.ndarray


@dataclass(frozen=True)
class ParityReport:
    """A graph against its parent on ``frames`` real frames.

    max_abs_diff: max |Δscores| over all pixels and classes; argmax_agreement: the fraction of
    pixels whose argmax class agrees; score_scale: max |reference score| over the frames (the
    scale the logits live on: ~20 after an in-graph CRF's mean-field iterations, ~5 for a
    tiny FCN); max_prob_diff: max |Δ softmax probability|; reference: what it was compared with.
    """

    max_abs_diff: float
    argmax_agreement: float
    frames: int
    reference: str
    score_scale: float
    max_prob_diff: float

    @property
    def max_rel_diff(self) -> float:
        """max |Δscores| / score_scale (a scale below 1 counts as 1: near-zero logits are
        compared absolutely, so an all-zero reference is not divided by zero)."""
        return self.max_abs_diff / max(self.score_scale, 1.0)

    def as_dict(self) -> dict[str, Any]:
        return {"max_abs_diff": self.max_abs_diff, "max_rel_diff": self.max_rel_diff,
                "score_scale": self.score_scale, "max_prob_diff": self.max_prob_diff,
                "argmax_agreement": self.argmax_agreement, "frames": self.frames,
                "reference": self.reference}


def load_net_frames(data_dir: str | Path, profile: Profile, *, split: str | None,
                    max_frames: int) -> list[NetFrame]:
    """The first ``max_frames`` frames of ``split`` (None: all splits) as network inputs.

    Uses the profile's ground and encoding sections (a plane recorded with a frame is used,
    else one is fitted per frame, as in evaluation).
    """
    from edgeseg.data.reader import DatasetReader
    from edgeseg.preprocess.pipeline import FramePreprocessor

    reader = DatasetReader(data_dir, split=split, validate=False)
    if len(reader) == 0:
        raise InputError(f"{data_dir}: expected frames in split {split!r}, got none")
    profile.classes.require(reader.info.class_names, reader.info.root)
    pre = FramePreprocessor(profile.ground, profile.encoding, plane_policy="per_frame")
    depth_channels = profile.encoding.num_depth_channels if profile.model.input != "rgb" else 0
    frames = []
    for index in range(min(max_frames, len(reader))):
        frame = reader[index]
        net_input = pre.network_input(frame)
        depth = net_input.depth.astype(np.float32) if depth_channels else None
        frames.append(NetFrame(frame.name, net_input.rgb.astype(np.float32), depth, frame.labels))
    return frames


def ort_session(path: str | Path, threads: int = 1) -> Any:
    """An ONNX Runtime CPU session with ``threads`` intra-op threads."""
    import onnxruntime as ort

    from edgeseg.runtime.model_file import open_session

    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.log_severity_level = 3
    return open_session(path, options)


def feed_of(session: Any, frame: NetFrame) -> dict[str, np.ndarray]:
    """The input dict of ``session`` for one frame (batch of 1)."""
    feed = {INPUT_RGB: frame.rgb[None]}
    if frame.depth is not None:
        feed[INPUT_DEPTH] = frame.depth[None]
    expected = {i.name for i in session.get_inputs()}
    if set(feed) != expected:
        raise InputError(f"expected graph inputs {sorted(feed)}, got {sorted(expected)}")
    return feed


def onnx_scores(session: Any, frames: list[NetFrame]) -> list[np.ndarray]:
    """(C, H, W) float32 scores of each frame from an ONNX Runtime session."""
    return [session.run([OUTPUT_SCORES], feed_of(session, f))[0][0] for f in frames]


def torch_scores(net: Any, frames: list[NetFrame]) -> list[np.ndarray]:
    """(C, H, W) float32 scores of each frame from a torch ``SegmentationNet`` in eval mode."""
    import torch

    net = net.eval()
    out = []
    with torch.no_grad():
        for f in frames:
            depth = None if f.depth is None else torch.from_numpy(f.depth)[None]
            out.append(net(torch.from_numpy(f.rgb)[None], depth)[0].numpy())
    return out


def _softmax(scores: np.ndarray) -> np.ndarray:
    z = np.exp(scores - scores.max(axis=0, keepdims=True))
    return z / z.sum(axis=0, keepdims=True)


def compare_scores(ours: list[np.ndarray], reference: list[np.ndarray], what: str) -> ParityReport:
    """Max |Δ| (absolute, relative to the reference's scale, on softmax probabilities) and
    argmax agreement of two lists of (C, H, W) float32 scores."""
    if not ours or len(ours) != len(reference):
        raise InputError(f"expected equally many score maps (≥ 1), got {len(ours)} and "
                         f"{len(reference)}")
    diff = max(float(np.abs(a - b).max()) for a, b in zip(ours, reference))
    scale = max(float(np.abs(b).max()) for b in reference)
    prob_diff = max(float(np.abs(_softmax(a) - _softmax(b)).max()) for a, b in zip(ours, reference))
    agree = sum(int((a.argmax(0) == b.argmax(0)).sum()) for a, b in zip(ours, reference))
    pixels = sum(a.shape[1] * a.shape[2] for a in ours)
    return ParityReport(diff, agree / pixels, len(ours), what, score_scale=scale,
                        max_prob_diff=prob_diff)
