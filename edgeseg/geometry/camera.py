"""Pinhole camera model: depth image + intrinsics ↔ organized point cloud.

Frames and units: camera frame (x right, y down, z forward along the optical axis), metres.
An organized cloud is float32 (H, W, 3) in the image's pixel order; NaN = no return.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from edgeseg.errors import InputError, describe_array


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels for an image of ``width`` x ``height`` pixels."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        if not (self.fx > 0 and self.fy > 0):
            raise InputError(f"expected positive focal lengths, got fx={self.fx}, fy={self.fy}")
        if not (self.width > 0 and self.height > 0):
            raise InputError(f"expected a positive image size, got {self.width}x{self.height}")

    @classmethod
    def from_matrix(cls, matrix: np.ndarray, width: int, height: int) -> Intrinsics:
        """From a 3x3 camera matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``."""
        k = np.asarray(matrix, dtype=np.float64)
        if k.shape != (3, 3):
            raise InputError(f"expected a 3x3 intrinsics matrix, got {describe_array(k)}")
        if not (np.allclose(k[2], [0, 0, 1]) and k[1, 0] == 0 and k[0, 1] == 0):
            raise InputError(f"expected a pinhole matrix [[fx,0,cx],[0,fy,cy],[0,0,1]], got "
                             f"{k.tolist()}")
        return cls(float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]), width, height)

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix, float64."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]], np.float64)

    def scaled(self, width: int, height: int) -> Intrinsics:
        """The same camera resampled to ``width`` x ``height`` (pixel-centre convention)."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5,
                          (self.cy + 0.5) * sy - 0.5, width, height)

    def to_dict(self) -> dict[str, float | int]:
        """Plain data for YAML/JSON."""
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
                "width": self.width, "height": self.height}



def check_points(points: np.ndarray, name: str = "points") -> np.ndarray:
    """Validate an organized cloud: float32 (H, W, 3). Returns it unchanged."""
    if not isinstance(points, np.ndarray) or points.ndim != 3 or points.shape[2] != 3:
        raise InputError(f"{name}: expected an organized cloud of shape (H, W, 3), got "
                         f"{describe_array(points)}")
    if points.dtype != np.float32:
        raise InputError(f"{name}: expected dtype float32, got {describe_array(points)}")
    return points


def mask_invalid_points(points: np.ndarray) -> tuple[np.ndarray, int]:
    """(points, n) with every point that no depth camera can measure set to NaN in x, y and z:
    a coordinate ±inf (some drivers' "out of range"), or z ≤ 0 (on or behind the camera).
    ``n`` counts the points changed. The array comes back unchanged (no copy) when
    there are none, which two fast passes establish.

    points: float32 (H, W, 3), camera frame, metres.
    """
    check_points(points)
    z = points[..., 2]
    if not (np.isinf(points).any() or np.less_equal(z, 0).any()):
        return points, 0
    bad = ~(np.isfinite(points).all(axis=2) & (z > 0))
    count = int(np.count_nonzero(bad & ~np.isnan(z)))  # NaN z: already "no return"
    cleaned = points.copy()
    cleaned[bad] = np.nan
    return cleaned, count


def _ray_coordinates(pixels: np.ndarray, centre: float, focal: float) -> np.ndarray:
    """(pixel − c) / f in float32: one axis of a pixel's ray (the same steps everywhere)."""
    return (pixels.astype(np.float32) - np.float32(centre)) / np.float32(focal)


def pixel_rays(intrinsics: Intrinsics) -> np.ndarray:
    """Ray directions ((u - cx) / fx, (v - cy) / fy, 1) of every pixel (u, v), float32
    (H, W, 3), camera frame: a point at depth z on pixel (u, v) is z times its ray."""
    u = _ray_coordinates(np.arange(intrinsics.width), intrinsics.cx, intrinsics.fx)
    v = _ray_coordinates(np.arange(intrinsics.height), intrinsics.cy, intrinsics.fy)
    rays = np.empty((intrinsics.height, intrinsics.width, 3), np.float32)
    rays[..., 0] = u[None, :]
    rays[..., 1] = v[:, None]
    rays[..., 2] = 1.0
    return rays


def rays_at(intrinsics: Intrinsics, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """``pixel_rays(intrinsics)[ys, xs]`` without the whole grid: float32 (N, 3) rays of the
    pixels (xs[i], ys[i]), the same values bit for bit."""
    rays = np.empty((len(xs), 3), np.float32)
    rays[:, 0] = _ray_coordinates(xs, intrinsics.cx, intrinsics.fx)
    rays[:, 1] = _ray_coordinates(ys, intrinsics.cy, intrinsics.fy)
    rays[:, 2] = 1.0
    return rays


def depth_to_points(depth_m: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Back-project a depth image to an organized cloud.

    depth_m: float (H, W), metres along the optical axis; 0, NaN or negative = no return.
    Returns float32 (H, W, 3), camera frame, metres, NaN where there is no return.
    """
    if not isinstance(depth_m, np.ndarray) or depth_m.ndim != 2:
        raise InputError(f"depth: expected a 2-D depth image (H, W), got {describe_array(depth_m)}")
    if depth_m.shape != (intrinsics.height, intrinsics.width):
        raise InputError(f"depth: expected {intrinsics.height}x{intrinsics.width} pixels to match "
                         f"the intrinsics, got {depth_m.shape[0]}x{depth_m.shape[1]}")
    z = depth_m.astype(np.float32, copy=True)
    z[~(z > 0)] = np.nan
    rays = pixel_rays(intrinsics)
    points = np.empty(z.shape + (3,), np.float32)
    np.multiply(z, rays[None, 0, :, 0], out=points[..., 0])
    np.multiply(z, rays[:, :1, 1], out=points[..., 1])
    points[..., 2] = z
    return points


def points_to_depth(points: np.ndarray) -> np.ndarray:
    """Depth image of an organized cloud: float32 (H, W) metres, 0 where there is no return."""
    check_points(points)
    z = points[..., 2].copy()
    z[~(z > 0)] = 0.0
    return z


def fit_intrinsics(points: np.ndarray) -> Intrinsics:
    """Recover pinhole intrinsics from an organized cloud by least squares on x/z and y/z.

    For a cloud made by back-projection, u = fx·x/z + cx exactly, so two line fits give
    (fx, cx) and (fy, cy). Useful for PCD files, which do not store intrinsics.
    """
    check_points(points)
    h, w = points.shape[:2]
    valid = np.isfinite(points).all(axis=2) & (points[..., 2] > 0)
    if valid.sum() < 10:
        raise InputError(f"expected at least 10 valid points to fit intrinsics, got {valid.sum()}")
    vv, uu = np.nonzero(valid)
    p = points[valid].astype(np.float64)
    fx, cx = np.polyfit(p[:, 0] / p[:, 2], uu.astype(np.float64), 1)
    fy, cy = np.polyfit(p[:, 1] / p[:, 2], vv.astype(np.float64), 1)
    return Intrinsics(float(fx), float(fy), float(cx), float(cy), w, h)
