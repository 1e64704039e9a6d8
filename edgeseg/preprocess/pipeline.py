"""``FramePreprocessor``: frames of one sequence → ground plane → encoded depth, timed per stage."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from edgeseg.camera import mask_invalid_points
from edgeseg.config.schema import EncodingConfig, GroundConfig
from edgeseg.frame import Frame
from edgeseg.plane import GroundPlane
from edgeseg.preprocess.depth_encoding import EncodedDepth, encode_depth
from edgeseg.preprocess.ground_plane import GroundPlaneTracker


@dataclass(frozen=True)
class PreprocessedFrame:
    """A frame's encoded depth, the plane used, stage times in milliseconds, and how many
    points were set to "no return" because no camera can measure them (±inf, z ≤ 0)."""

    encoded: EncodedDepth
    plane: GroundPlane
    plane_fitted: bool
    timings_ms: dict[str, float] = field(default_factory=dict)
    invalid_points: int = 0


class FramePreprocessor:
    """The shared preprocessing for a sequence: a static plane (thesis § 4.1) + depth encoding.

    A plane known for the frame (``frame.ground_plane``, e.g. from the generator) or given
    here is used as is; otherwise the tracker fits it on the first frame and re-estimates as
    ``ground`` says.
    """

    def __init__(self, ground: GroundConfig, encoding: EncodingConfig,
                 plane: GroundPlane | None = None) -> None:
        self.encoding = encoding
        self.tracker = GroundPlaneTracker(ground, plane)

    def process(self, frame: Frame) -> PreprocessedFrame:
        """Encode one frame; the plane is fitted or reused as configured.

        Points no camera can measure (±inf, z ≤ 0: ``mask_invalid_points``) count as no
        return, like NaN; ``invalid_points`` in the result says how many there were.
        """
        t0 = time.perf_counter()
        points, invalid = mask_invalid_points(frame.points)
        if frame.ground_plane is not None:
            plane, fitted = frame.ground_plane, False
        else:
            plane, fitted = self.tracker.update(points)
        t1 = time.perf_counter()
        encoded = encode_depth(points, plane, self.encoding)
        t2 = time.perf_counter()
        return PreprocessedFrame(encoded, plane, fitted,
                                 {"plane_ms": (t1 - t0) * 1e3, "encode_ms": (t2 - t1) * 1e3},
                                 invalid_points=invalid)
