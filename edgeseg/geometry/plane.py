"""The ground plane as a value: unit normal + offset in the camera frame.

Convention: ``height(p) = normal · p + offset_m`` is the signed height of point p over the
plane in metres, positive on the camera's side. So the normal points from the floor towards
the camera ("up") and ``offset_m`` is the camera's height above the plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from edgeseg.errors import InputError, describe_array


@dataclass(frozen=True)
class GroundPlane:
    """A plane in the camera frame; ``normal`` is unit length, ``offset_m`` ≥ 0."""

    normal: tuple[float, float, float]
    offset_m: float

    @classmethod
    def from_coefficients(cls, coefficients: np.ndarray | list[float]) -> GroundPlane:
        """From ``[a, b, c, d]`` with ``a x + b y + c z + d = 0`` (thesis eq. 4.1), any scale.

        The result is normalised and oriented so the camera (origin) has positive height.
        """
        coef = np.asarray(coefficients, dtype=np.float64).reshape(-1)
        if coef.shape != (4,) or not np.isfinite(coef).all():
            raise InputError(f"expected 4 finite plane coefficients [a, b, c, d], got {coef.tolist()}")
        norm = float(np.linalg.norm(coef[:3]))
        if norm < 1e-12:
            raise InputError(f"expected a non-zero plane normal, got {coef[:3].tolist()}")
        coef = coef / norm
        if coef[3] < 0:
            coef = -coef
        return cls((float(coef[0]), float(coef[1]), float(coef[2])), float(coef[3]))

    @property
    def coefficients(self) -> list[float]:
        """``[a, b, c, d]`` with unit normal, for YAML/JSON."""
        return [*self.normal, self.offset_m]

    @property
    def camera_height_m(self) -> float:
        """Height of the camera centre above the plane, metres."""
        return self.offset_m

    def tilt_deg(self, expected_normal: tuple[float, float, float] | np.ndarray) -> float:
        """Angle between this plane's up-normal and ``expected_normal`` (any length), degrees."""
        e = np.asarray(expected_normal, np.float64)
        cos = float(np.dot(self.normal, e) / np.linalg.norm(e))
        return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))

    def height_of(self, points: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Signed height over the plane of (..., 3) points, metres, float32; NaN stays NaN.

        out: optional float32 array of shape points.shape[:-1] to write into (an organized
            cloud's (H, W) height, e.g. one row band of a larger image); returned.
        """
        import cv2

        pts = np.asarray(points, dtype=np.float32)
        if out is not None and (out.shape != pts.shape[:-1] or out.dtype != np.float32):
            raise InputError(f"out: expected float32 {pts.shape[:-1]}, got "
                             f"{describe_array(out)}")
        if pts.ndim == 3 and pts.shape[2] == 3:
            # cv2.transform is one multithreaded pass: faster than numpy's 3 multiply-adds.
            m = np.array([[*self.normal, self.offset_m]], dtype=np.float32)
            if not pts.size:
                return pts[..., 0].copy() if out is None else out
            if out is not None and out.flags.c_contiguous:
                cv2.transform(pts, m, dst=out)
                return out
            height = cv2.transform(pts, m)
            height = height[..., 0] if height.ndim == 3 else height  # cv2 drops a single channel
            if out is None:
                return height
            out[...] = height
            return out
        n = np.asarray(self.normal, np.float32)
        height = pts @ n + np.float32(self.offset_m)
        if out is None:
            return height
        out[...] = height
        return out
