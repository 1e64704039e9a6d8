"""What the robot code needs from a segmenter: ``FrameSegmenter`` (frame → ``FrameResult``).

Replay, the live worker and the ROS 2 node all drive a plain callable, so the segmenter is
swapped in one place. ``OnnxFrameSegmenter`` wraps the runtime's ``OnnxSegmenter`` (CRF in
the graph) and adds what the outputs need: the colour overlay, the coloured cloud's colours
and the objects (connected regions of object classes with their 3-D boxes).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from edgeseg.config.schema import GroundConfig
from edgeseg.data.format import default_colours
from edgeseg.frame import Frame
from edgeseg.preprocess.pipeline import FramePreprocessor
from edgeseg.robot.messages import DetectedObject
from edgeseg.runtime import OnnxSegmenter

# Classes that are surfaces or background, not objects to put a box around.
NON_OBJECT_CLASSES = ("ground", "void")


@dataclass(frozen=True)
class FrameResult:
    """One frame's outputs.

    labels: uint8 (H, W) class indices. overlay: uint8 (H, W, 3) RGB, the labels' colours
    blended onto the image. points: float32 (H, W, 3) camera frame, metres, NaN = no return
    (the input cloud). colours: uint8 (H, W, 3) RGB per point. objects: detected objects.
    timings_ms: the segmenter's stages.
    """

    labels: np.ndarray
    overlay: np.ndarray
    points: np.ndarray
    colours: np.ndarray
    objects: tuple[DetectedObject, ...]
    timings_ms: dict[str, float] = field(default_factory=dict)


FrameSegmenter = Callable[[Frame], FrameResult]


def overlay_labels(rgb: np.ndarray, labels: np.ndarray, palette: np.ndarray,
                   alpha: float = 0.5) -> np.ndarray:
    """uint8 (H, W, 3): ``alpha`` x class colour + (1 - alpha) x image (labels ≥ len(palette),
    e.g. 255 = none, keep the image)."""
    colour = palette[np.minimum(labels, len(palette) - 1)]
    out = cv2.addWeighted(colour, alpha, rgb, 1.0 - alpha, 0.0)
    keep = labels >= len(palette)
    if keep.any():
        out[keep] = rgb[keep]
    return out


def objects_from_labels(labels: np.ndarray, points: np.ndarray, class_names: Sequence[str], *,
                        min_pixels: int = 50, skip: Sequence[str] = NON_OBJECT_CLASSES
                        ) -> tuple[DetectedObject, ...]:
    """Connected regions (8-neighbour) of each object class with ≥ ``min_pixels`` pixels, as
    boxes: centroid = mean of the region's valid points; extent = their 5th-95th percentile
    span per axis (robust to stray depth at edges). Regions without valid points are left
    out. Sorted by class, then by size (largest first)."""
    found: list[DetectedObject] = []
    valid = np.isfinite(points).all(axis=2)
    for class_id, name in enumerate(class_names):
        if name in skip:
            continue
        mask = (labels == class_id).astype(np.uint8)
        if int(mask.sum()) < min_pixels:
            continue
        count, components, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        regions = []
        for region in range(1, count):
            pixels = int(stats[region, cv2.CC_STAT_AREA])
            if pixels < min_pixels:
                continue
            xyz = points[(components == region) & valid]
            if len(xyz) == 0:
                continue
            low, high = np.percentile(xyz, [5, 95], axis=0)
            centroid = xyz.mean(axis=0)
            regions.append(DetectedObject(
                class_id, name, tuple(float(v) for v in centroid),
                tuple(float(v) for v in high - low), pixels))
        found.extend(sorted(regions, key=lambda o: -o.pixels))
    return tuple(found)


class OnnxFrameSegmenter:
    """``edgeseg.runtime.OnnxSegmenter`` as a ``FrameSegmenter``.

    ground: the ground-plane prior (default: the one in the model's profile; a different
    rig, e.g. a table-top sensor, needs its own). threads: ONNX Runtime intra-op threads.
    """

    def __init__(self, model: str | Path, *, ground: GroundConfig | None = None,
                 threads: int | None = None, min_object_pixels: int = 50) -> None:
        self.segmenter = OnnxSegmenter(model, threads=threads)
        if ground is not None:
            self.segmenter.preprocessor = FramePreprocessor(ground,
                                                            self.segmenter.profile.encoding)
        self.class_names = tuple(self.segmenter.class_names)
        self.colours = tuple(default_colours(self.class_names))
        self.palette = np.array(self.colours, np.uint8)
        self.min_object_pixels = min_object_pixels

    def __call__(self, frame: Frame) -> FrameResult:
        """Segment ``frame`` (points + RGB) and derive the outputs."""
        segmentation = self.segmenter.segment(frame)
        t0 = time.perf_counter()
        assert frame.rgb is not None  # the segmenter raised InputError otherwise
        overlay = overlay_labels(frame.rgb, segmentation.labels, self.palette)
        objects = objects_from_labels(segmentation.labels, frame.points, self.class_names,
                                      min_pixels=self.min_object_pixels)
        timings = dict(segmentation.timings_ms)
        timings["outputs_ms"] = (time.perf_counter() - t0) * 1e3
        return FrameResult(segmentation.labels, overlay, frame.points, overlay, objects, timings)
