"""``SegmentationResult``: what ``Segmenter`` returns for one frame.

Attributes (always present):

- ``labels``: uint8 (H, W) class indices at the *input* frame's size (index into
  ``class_names``).
- ``timings_ms``: per-stage wall time in milliseconds, in pipeline order: ``scale``,
  ``preprocess`` (plane + depth encoding + network input), ``infer``, ``crf`` (0 when the CRF
  is inside the graph or off), ``upsample``, and ``total``.
- ``probabilities``: float32 (C, H, W) softmax of the final scores at the input size, or
  None unless ``RuntimeConfig(probabilities=True)``.
- ``frame``: the input ``Frame`` (points float32 (H, W, 3) camera frame, metres, NaN = no
  return; rgb uint8 (H, W, 3)); ``plane``: the ``GroundPlane`` used (camera frame);
  ``model_size``: (h, w) the net ran at; ``class_names``, ``class_colours`` (RGB per class);
  ``warnings``: one line per thing the runtime changed about the frame (e.g. the scale
  stage's area cap), empty normally.

On demand (computed when called, nothing is paid otherwise):

- ``overlay(alpha=0.55)``: uint8 (H, W, 3) class colours blended over the RGB image;
- ``colour_labels()``: uint8 (H, W, 3) class colours alone;
- ``colored_cloud()``: (points float32 (H, W, 3), colours uint8 (H, W, 3)), organized;
- ``write_cloud(path)``: ``.pcd`` (organized, with labels) or ``.ply`` (valid points);
- ``objects(min_pixels=…)``: ``DetectedObject`` list (``edgeseg.runtime.objects``), nearest
  first, with camera- and ground-frame positions and distances;
- ``to_dict()``: JSON-ready summary (size, timings, class pixel counts).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edgeseg.errors import InputError
from edgeseg.frame import Frame
from edgeseg.geometry.plane import GroundPlane
from edgeseg.runtime.cloud import write_colored_pcd, write_colored_ply
from edgeseg.runtime.objects import OBJECT_CLASSES, DetectedObject, find_objects

STAGES = ("scale", "preprocess", "infer", "crf", "upsample")


@dataclass(frozen=True)
class SegmentationResult:
    """One frame's segmentation (see the module docstring for every field)."""

    labels: np.ndarray
    timings_ms: dict[str, float]
    frame: Frame
    plane: GroundPlane
    class_names: tuple[str, ...]
    class_colours: tuple[tuple[int, int, int], ...]
    model_size: tuple[int, int]
    probabilities: np.ndarray | None = None
    engine: str = "onnxruntime"
    warnings: tuple[str, ...] = ()
    _cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    def colour_labels(self) -> np.ndarray:
        """uint8 (H, W, 3) RGB class colours of ``labels`` (unknown indices white)."""
        lut = np.full((256, 1, 3), 255, np.uint8)
        lut[: len(self.class_colours), 0] = np.asarray(self.class_colours, np.uint8)
        # One OpenCV table look-up per channel: 5x faster than numpy's lut[labels] here.
        return cv2.LUT(cv2.merge([self.labels] * 3), lut)

    def overlay(self, alpha: float = 0.55) -> np.ndarray:
        """uint8 (H, W, 3): class colours blended over the frame's RGB with weight ``alpha``
        (rounded to nearest, one OpenCV blend)."""
        if not 0.0 <= alpha <= 1.0:
            raise InputError(f"alpha: expected a weight in [0, 1], got {alpha}")
        return cv2.addWeighted(np.ascontiguousarray(self.frame.rgb), 1.0 - alpha,
                               self.colour_labels(), alpha, 0.0)

    def colored_cloud(self) -> tuple[np.ndarray, np.ndarray]:
        """The organized cloud and its class colours: (float32 (H, W, 3), uint8 (H, W, 3))."""
        return self.frame.points, self.colour_labels()

    def write_cloud(self, path: str | Path) -> Path:
        """Write the coloured cloud as ``.pcd`` (organized) or ``.ply`` (valid points)."""
        path = Path(path)
        points, colours = self.colored_cloud()
        if path.suffix.lower() == ".pcd":
            return write_colored_pcd(path, points, colours, self.labels)
        if path.suffix.lower() == ".ply":
            return write_colored_ply(path, points, colours, self.labels)
        raise InputError(f"expected a .pcd or .ply path, got {path}")

    def objects(self, *, min_pixels: int | None = None,
                classes: tuple[str, ...] = OBJECT_CLASSES) -> list[DetectedObject]:
        """Connected regions of ``classes`` with their 3D statistics, nearest first.

        min_pixels: smallest region kept (default: 0.01 % of the image, at least 20 px).
        """
        h, w = self.labels.shape
        if min_pixels is None:
            min_pixels = max(20, h * w // 10_000)
        key = f"objects:{min_pixels}:{classes}"
        if key not in self._cache:
            self._cache[key] = find_objects(self.labels, self.frame.points, self.class_names,
                                            plane=self.plane, classes=classes,
                                            min_pixels=min_pixels)
        return self._cache[key]

    def class_pixels(self) -> dict[str, int]:
        """Pixels per class name."""
        counts = np.bincount(self.labels.reshape(-1), minlength=len(self.class_names))
        return {n: int(counts[i]) for i, n in enumerate(self.class_names)}

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary: frame name and size, model size, engine, timings, class pixels."""
        h, w = self.labels.shape
        return {"frame": self.frame.name, "size": [w, h],
                "model_size": [self.model_size[1], self.model_size[0]], "engine": self.engine,
                "timings_ms": {k: round(v, 3) for k, v in self.timings_ms.items()},
                "class_pixels": self.class_pixels(), "plane": self.plane.coefficients,
                "warnings": list(self.warnings)}


def summarize_timings(timings: list[dict[str, float]]) -> dict[str, dict[str, float]]:
    """Per-stage statistics over frames: {stage: {p50, p90, p99, mean}} in milliseconds, for
    every key of ``SegmentationResult.timings_ms`` (stages in pipeline order, then total)."""
    if not timings:
        return {}
    out = {}
    for stage in timings[0]:
        values = np.asarray([t[stage] for t in timings], np.float64)
        p50, p90, p99 = np.percentile(values, [50, 90, 99])
        out[stage] = {"p50": float(p50), "p90": float(p90), "p99": float(p99),
                      "mean": float(values.mean())}
    return out
