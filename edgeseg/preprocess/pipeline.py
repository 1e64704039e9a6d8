"""``FramePreprocessor``: the one way from a frame to the network input.

frame → ground plane (by an explicit policy) → encoded depth → network input, timed per stage.
Training (``data.torch_dataset``), evaluation (``evaluation.predictors``) and the runtime
(``runtime.segmenter``) all call ``network_input``, so they cannot feed a network differently.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from edgeseg.config.schema import EncodingConfig, GroundConfig
from edgeseg.errors import InputError
from edgeseg.frame import Frame
from edgeseg.geometry.camera import mask_invalid_points
from edgeseg.geometry.plane import GroundPlane
from edgeseg.preprocess.depth_encoding import EncodedDepth, encode_depth
from edgeseg.preprocess.ground_plane import GroundPlaneTracker, PlaneFit, fit_ground_plane
from edgeseg.preprocess.network_input import prepare_network_input, prepare_rgb_input

# per_frame: a frame without a recorded plane gets its own fit (training and evaluation:
# frames of a dataset are independent). per_sequence: one static plane per sequence, fitted
# on the first frame and re-estimated as the profile's ``ground`` says (thesis § 4.1; a robot).
PlanePolicy = Literal["per_frame", "per_sequence"]
PLANE_POLICIES: tuple[str, ...] = ("per_frame", "per_sequence")


@dataclass(frozen=True)
class PreprocessedFrame:
    """A frame's encoded depth, the plane used, its fit (None when the plane was reused or
    recorded with the frame), stage times in milliseconds (``plane_ms``, ``encode_ms``) and
    how many points were set to "no return" because no camera can measure them (±inf, z ≤ 0)."""

    encoded: EncodedDepth
    plane: GroundPlane
    fit: PlaneFit | None
    timings_ms: dict[str, float] = field(default_factory=dict)
    invalid_points: int = 0

    @property
    def plane_fitted(self) -> bool:
        """Whether the plane was fitted on this frame."""
        return self.fit is not None


@dataclass(frozen=True)
class NetworkInput:
    """What every model path feeds its network: rgb float32 (3, H, W) and depth float32
    (C, H, W), each minus the profile's 8-bit means, plus the preprocessing behind them
    (plane, fit statistics, encoded depth) and its timings (``input_ms`` added)."""

    rgb: np.ndarray
    depth: np.ndarray
    preprocessed: PreprocessedFrame
    timings_ms: dict[str, float] = field(default_factory=dict)


class FramePreprocessor:
    """The shared preprocessing: ground plane (by ``plane_policy``) + depth encoding + input.

    A plane recorded with the frame (``frame.ground_plane``, e.g. by the generator) is used
    as is; otherwise a plane given here, or fitted per frame / per sequence. Safe to call from
    several threads: the sequence plane is checked and updated under a lock.
    """

    def __init__(self, ground: GroundConfig, encoding: EncodingConfig,
                 plane: GroundPlane | None = None, *,
                 plane_policy: PlanePolicy = "per_sequence") -> None:
        if plane_policy not in PLANE_POLICIES:
            raise InputError(f"plane_policy: expected one of {PLANE_POLICIES}, got {plane_policy!r}")
        self.ground = ground
        self.encoding = encoding
        self.plane_policy = plane_policy
        self._fixed_plane = plane
        self._tracker = GroundPlaneTracker(ground, plane)
        self._lock = threading.Lock()

    @property
    def fit_count(self) -> int:
        """How many times the sequence plane has been fitted (``per_sequence`` policy)."""
        return self._tracker.fit_count

    def reset_sequence(self) -> None:
        """Start a new sequence: forget the cached plane (the next frame is fitted afresh), as
        a new preprocessor would. One loaded model can then serve many recordings in turn."""
        with self._lock:
            self._tracker = GroundPlaneTracker(self.ground, self._fixed_plane)

    def ground_plane(self, frame: Frame) -> tuple[GroundPlane, PlaneFit | None]:
        """The plane for ``frame`` and its fit (None when recorded, given or reused)."""
        if frame.ground_plane is not None:
            return frame.ground_plane, None
        if self._fixed_plane is not None:
            return self._fixed_plane, None
        if self.plane_policy == "per_frame":
            fit = fit_ground_plane(frame.points, self.ground)
            return fit.plane, fit
        with self._lock:
            plane, fitted = self._tracker.update(frame.points)
            return plane, (self._tracker.last_fit if fitted else None)

    def with_ground_plane(self, frame: Frame) -> Frame:
        """``frame`` with its ground plane set (fitted as the policy says when missing)."""
        if frame.ground_plane is not None:
            return frame
        return replace(frame, ground_plane=self.ground_plane(frame)[0])

    def process(self, frame: Frame) -> PreprocessedFrame:
        """Encode one frame's depth; the plane is recorded, fitted or reused as configured.

        Points no camera can measure (±inf, z ≤ 0: ``mask_invalid_points``) count as no
        return, like NaN; ``invalid_points`` in the result says how many there were.
        """
        t0 = time.perf_counter()
        points, invalid = mask_invalid_points(frame.points)
        if invalid:
            frame = replace(frame, points=points)
        plane, fit = self.ground_plane(frame)
        t1 = time.perf_counter()
        encoded = encode_depth(points, plane, self.encoding)
        t2 = time.perf_counter()
        return PreprocessedFrame(encoded, plane, fit,
                                 {"plane_ms": (t1 - t0) * 1e3, "encode_ms": (t2 - t1) * 1e3},
                                 invalid_points=invalid)

    def rgb_input(self, frame: Frame) -> np.ndarray:
        """The colour input of one frame alone, float32 (3, H, W) minus the 8-bit means: the
        ``rgb`` of ``network_input``, bit for bit, without the plane and the depth encoding a
        net without a depth input does not read (training's rgb stage)."""
        if frame.rgb is None:
            raise InputError(f"{frame.name}: expected a frame with an RGB image, got none")
        return prepare_rgb_input(frame.rgb, self.encoding)

    def network_input(self, frame: Frame) -> NetworkInput:
        """The network input of one frame (points + RGB): the only frame → network path."""
        if frame.rgb is None:
            raise InputError(f"{frame.name}: expected a frame with an RGB image, got none")
        pre = self.process(frame)
        t0 = time.perf_counter()
        rgb, depth = prepare_network_input(frame.rgb, pre.encoded.image_u8, self.encoding)
        timings = dict(pre.timings_ms, input_ms=(time.perf_counter() - t0) * 1e3)
        return NetworkInput(rgb, depth, pre, timings)
