"""Run a model over a dataset split: confusion matrices (whole image and trimap bands), timing
and colourised overlays of the first frames (thesis § 4.2: the evaluation tool)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from edgeseg.data.reader import DatasetReader
from edgeseg.evaluation.metrics import ConfusionAccumulator, scores_from_confusion
from edgeseg.evaluation.predictors import Predictor
from edgeseg.reports.visualize import colorize_labels, side_by_side

DEFAULT_TRIMAP_WIDTHS_PX = (2, 5, 10, 20, 40, 80)


@dataclass
class EvalResult:
    """Scores (``ConfusionAccumulator.scores()`` plus per-class trimap scores at the headline
    width), frames, wall time, and (name, uint8 RGB image) overlays."""

    scores: dict[str, Any]
    frames: int
    seconds: float
    overlays: list[tuple[str, np.ndarray]] = field(default_factory=list)


def overlay_image(rgb: np.ndarray, labels: np.ndarray, predicted: np.ndarray,
                  colours: Sequence[Sequence[int]], ignore_index: int = 255) -> np.ndarray:
    """[image | ground truth | prediction over the image | errors in red], uint8 RGB."""
    truth = colorize_labels(labels, colours, ignore_index)
    guess = colorize_labels(predicted, colours, ignore_index)
    blended = (0.45 * rgb.astype(np.float32) + 0.55 * guess.astype(np.float32)).astype(np.uint8)
    wrong = (labels != predicted) & (labels != ignore_index)
    errors = (rgb.astype(np.float32) * 0.35).astype(np.uint8)
    errors[wrong] = (255, 0, 0)
    return side_by_side([rgb, truth, blended, errors],
                        ["image", "ground truth", "prediction", "errors"])


def evaluate_split(predictor: Predictor, reader: DatasetReader, *,
                   trimap_widths_px: Sequence[float] = DEFAULT_TRIMAP_WIDTHS_PX,
                   trimap_width_px: float = 20.0, overlay_frames: int = 4,
                   max_frames: int = 0, progress: bool = False) -> EvalResult:
    """Evaluate ``predictor`` on every frame of ``reader`` (the first ``max_frames`` if > 0).

    Frames without a recorded ground plane get one fitted per frame by the predictor's
    preprocessing (as in training).
    """
    profile = predictor.profile
    names = tuple(profile.classes.names)
    profile.classes.require(reader.info.class_names, reader.info.root)
    widths = tuple(sorted({float(w) for w in trimap_widths_px} | {float(trimap_width_px)}))
    accumulator = ConfusionAccumulator(names, profile.classes.ignore_index, widths)
    count = len(reader) if max_frames <= 0 else min(max_frames, len(reader))
    overlays = []
    indices = range(count)
    if progress:
        from tqdm import tqdm

        indices = tqdm(indices, desc="eval", unit="frame")
    started = time.perf_counter()
    for index in indices:
        frame = reader[index]
        predicted = predictor.predict(frame)
        accumulator.add(frame.labels, predicted)
        if index < overlay_frames:
            overlays.append((frame.name, overlay_image(frame.rgb, frame.labels, predicted,
                                                       reader.info.class_colours,
                                                       profile.classes.ignore_index)))
    seconds = time.perf_counter() - started
    scores = accumulator.scores()
    band = scores_from_confusion(accumulator.bands[float(trimap_width_px)], names)
    scores["trimap_width_px"] = float(trimap_width_px)
    scores["trimap_per_class"] = {n: {"PA": band["per_class"][n]["PA"],
                                      "IU": band["per_class"][n]["IU"]} for n in names}
    return EvalResult(scores, count, seconds, overlays)
