"""``FramePreprocessor``: frames of one sequence → ground plane → encoded depth, timed per stage."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from edgeseg.config.schema import EncodingConfig, GroundConfig
from edgeseg.frame import Frame
from edgeseg.plane import GroundPlane
from edgeseg.preprocess.depth_encoding import EncodedDepth, encode_depth
from edgeseg.preprocess.ground_plane import GroundPlaneTracker


@dataclass(frozen=True)
class PreprocessedFrame:
    """A frame's encoded depth, the plane used, and stage times in milliseconds."""

    encoded: EncodedDepth
    plane: GroundPlane
    plane_fitted: bool
    timings_ms: dict[str, float] = field(default_factory=dict)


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
        """Encode one frame; the plane is fitted or reused as configured."""
        t0 = time.perf_counter()
        if frame.ground_plane is not None:
            plane, fitted = frame.ground_plane, False
        else:
            plane, fitted = self.tracker.update(frame.points)
        t1 = time.perf_counter()
        encoded = encode_depth(frame.points, plane, self.encoding)
        t2 = time.perf_counter()
        return PreprocessedFrame(encoded, plane, fitted,
                                 {"plane_ms": (t1 - t0) * 1e3, "encode_ms": (t2 - t1) * 1e3})
