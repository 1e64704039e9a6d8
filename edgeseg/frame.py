"""``Frame``: one RGB-D capture, the unit every stage (data, training, runtime) passes around."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from edgeseg.errors import InputError, describe_array
from edgeseg.geometry.camera import Intrinsics, check_points
from edgeseg.geometry.plane import GroundPlane


@dataclass(frozen=True)
class Frame:
    """An RGB-D frame.

    points: float32 (H, W, 3), camera frame, metres, NaN = no return (registered to rgb).
    rgb: uint8 (H, W, 3) RGB, or None for depth-only captures.
    labels: uint8 (H, W) class indices (255 = ignore), or None.
    intrinsics: the colour camera's pinhole model, or None when unknown.
    ground_plane: the known floor plane (e.g. from a generator), or None.
    timestamp_s: capture time in seconds, or None.
    """

    points: np.ndarray
    rgb: np.ndarray | None = None
    labels: np.ndarray | None = None
    intrinsics: Intrinsics | None = None
    ground_plane: GroundPlane | None = None
    timestamp_s: float | None = None
    name: str = "frame"

    def __post_init__(self) -> None:
        check_points(self.points, f"{self.name}: points")
        size = self.points.shape[:2]
        if self.rgb is not None:
            if not (isinstance(self.rgb, np.ndarray) and self.rgb.dtype == np.uint8
                    and self.rgb.ndim == 3 and self.rgb.shape[2] == 3):
                raise InputError(f"{self.name}: rgb: expected uint8 (H, W, 3), got "
                                 f"{describe_array(self.rgb)}")
            if self.rgb.shape[:2] != size:
                raise InputError(f"{self.name}: expected RGB of the cloud's size {size}, got "
                                 f"{self.rgb.shape[:2]}")
        if self.labels is not None:
            if not (isinstance(self.labels, np.ndarray) and self.labels.dtype == np.uint8
                    and self.labels.shape == size):
                raise InputError(f"{self.name}: labels: expected uint8 {size}, got "
                                 f"{describe_array(self.labels)}")
        if self.intrinsics is not None and (self.intrinsics.height, self.intrinsics.width) != size:
            raise InputError(f"{self.name}: expected intrinsics for {size[1]}x{size[0]}, got "
                             f"{self.intrinsics.width}x{self.intrinsics.height}")

    @property
    def size(self) -> tuple[int, int]:
        """(height, width) in pixels."""
        return self.points.shape[0], self.points.shape[1]
