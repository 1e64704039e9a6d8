"""What a label would teach: the model's uncertainty on a frame, and how alike two frames look."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edgeseg.errors import EdgesegError, InputError

EMBEDDING_SIZE = (16, 12)  # (W, H) of the thumbnails compared for near-duplicates


@dataclass(frozen=True)
class Uncertainty:
    """mean_entropy: per-pixel softmax entropy / log(C), averaged (0 = certain, 1 = uniform);
    mean_margin: 1 − (top-1 − top-2 probability), averaged (0 = certain, 1 = a tie)."""

    mean_entropy: float
    mean_margin: float


def open_segmenter(model: Path, threads: int | None, ground_profile: str | None = None) -> Any:
    """The runtime ``Segmenter`` of an ONNX file, returning probabilities, one plane fit per
    frame (frames of a folder are not a sequence; a frame's recorded plane wins), with the
    ground-plane prior of ``ground_profile`` (a profile name or path, e.g. ``mosd`` for a
    table-top rig; None: the model's); an ``InputError`` naming ``--model``."""
    from edgeseg.config import load_profile
    from edgeseg.robot.segment import onnx_segmenter
    from edgeseg.runtime.config import RuntimeConfig

    check_model_options(model, threads)
    config = RuntimeConfig(engine="onnxruntime", threads=threads, plane_policy="per_frame",
                           probabilities=True)
    ground = load_profile(ground_profile).ground if ground_profile else None
    try:
        return onnx_segmenter(model, ground=ground, config=config)
    except EdgesegError as err:
        raise type(err)(f"--model {model}: {err}") from None


def check_model_options(model: Path, threads: int | None) -> None:
    """``model`` an ONNX file and ``threads`` None or at least 1, else an ``InputError``
    naming the option (checked before any work is handed out)."""
    if not (Path(model).is_file() and Path(model).suffix.lower() == ".onnx"):
        raise InputError(f"--model: expected an ONNX file (edgeseg export writes one from a "
                         f"checkpoint), got {model}{'' if Path(model).exists() else ' (no such file)'}")
    if threads is not None and threads < 1:
        raise InputError(f"--threads: expected at least 1, got {threads}")


def uncertainty(probabilities: np.ndarray) -> Uncertainty:
    """The uncertainty of float (C, H, W) class probabilities (summing to 1 over C)."""
    p = np.clip(np.asarray(probabilities, np.float64), 1e-12, 1.0)
    classes = p.shape[0]
    entropy = -(p * np.log(p)).sum(axis=0) / np.log(classes)
    top = np.sort(p, axis=0)
    margin = 1.0 - (top[-1] - top[-2])
    return Uncertainty(float(entropy.mean()), float(margin.mean()))


def embedding(rgb: np.ndarray, depth_m: np.ndarray | None = None,
              max_depth_m: float = 10.0) -> np.ndarray:
    """float32 vector of a frame's look: its grey image (and depth, when given, over
    [0, ``max_depth_m``]) as 16x12 thumbnails in [0, 1]. Near-duplicates are close in it."""
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32) / 255.0
    parts = [cv2.resize(grey, EMBEDDING_SIZE, interpolation=cv2.INTER_AREA)]
    if depth_m is not None:
        depth = np.nan_to_num(np.clip(depth_m, 0.0, max_depth_m) / max_depth_m, nan=0.0)
        parts.append(cv2.resize(depth.astype(np.float32), EMBEDDING_SIZE,
                                interpolation=cv2.INTER_AREA))
    return np.concatenate([p.reshape(-1) for p in parts])


def distance(a: np.ndarray, b: np.ndarray) -> float:
    """Mean absolute difference of two embeddings (0 = alike, 1 = opposite)."""
    return float(np.abs(a - b).mean())
