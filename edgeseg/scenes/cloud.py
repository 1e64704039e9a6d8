"""Analytic test scenes: a floor, a back wall and boxes, ray-cast exactly in numpy.

Not the training-data generator (that renders full warehouses with Open3D's ray caster);
this is the small, exact fixture the preprocessing is tested and benchmarked on, because its
ground truth (plane, heights, labels) is known in closed form.

World frame: X right, Y forward, Z up, floor at Z = 0, metres. The camera sits at
(0, 0, camera_height_m), looking along +Y, pitched down by ``pitch_deg``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from edgeseg.geometry.camera import Intrinsics
from edgeseg.geometry.plane import GroundPlane

FLOOR, WALL = 0, 1  # labels; boxes get 2, 3, …


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in the world frame: min and max corners (x, y, z), metres."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]


@dataclass(frozen=True)
class SyntheticCloud:
    """points float32 (H, W, 3) camera frame, NaN = hole; labels uint8 (H, W); the true plane."""

    points: np.ndarray
    labels: np.ndarray
    plane: GroundPlane
    clean_points: np.ndarray


def camera_rotation(pitch_deg: float) -> np.ndarray:
    """Camera→world rotation (3x3) for a camera looking along +Y pitched down by pitch_deg."""
    t = np.radians(pitch_deg)
    # columns: camera x (right), y (down), z (forward) expressed in world coordinates
    return np.array([[1.0, 0.0, 0.0],
                     [0.0, -np.sin(t), np.cos(t)],
                     [0.0, -np.cos(t), -np.sin(t)]])


def render_box_scene(intrinsics: Intrinsics, *, camera_height_m: float = 1.5,
                     pitch_deg: float = 15.0, wall_distance_m: float | None = 8.0,
                     boxes: tuple[Box, ...] = (), depth_noise_m: float = 0.0,
                     hole_fraction: float = 0.0, max_range_m: float = 12.0,
                     seed: int = 0) -> SyntheticCloud:
    """Ray-cast the scene into an organized cloud with optional noise and holes.

    depth_noise_m: standard deviation of depth noise at 1 m; grows with z² as for ToF/structured
        light sensors. hole_fraction: fraction of pixels without return (random pixels plus
        one rectangular blob). Returns clean and noisy clouds and the true plane.
    """
    rng = np.random.default_rng(seed)
    w, h = intrinsics.width, intrinsics.height
    u = (np.arange(w) - intrinsics.cx) / intrinsics.fx
    v = (np.arange(h) - intrinsics.cy) / intrinsics.fy
    rays_cam = np.stack(np.broadcast_arrays(u[None, :], v[:, None], np.ones((h, w))), axis=-1)
    rot = camera_rotation(pitch_deg)
    rays = rays_cam @ rot.T
    origin = np.array([0.0, 0.0, camera_height_m])
    depth = np.full((h, w), np.inf)
    labels = np.full((h, w), 255, np.uint8)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(rays[..., 2] < 0, -origin[2] / rays[..., 2], np.inf)
        _take(depth, labels, t_floor, FLOOR)
        if wall_distance_m is not None:
            t_wall = np.where(rays[..., 1] > 0, (wall_distance_m - origin[1]) / rays[..., 1], np.inf)
            _take(depth, labels, t_wall, WALL)
        for i, box in enumerate(boxes):
            lo = (np.asarray(box.lo) - origin) / rays
            hi = (np.asarray(box.hi) - origin) / rays
            t_near = np.minimum(lo, hi).max(axis=-1)
            t_far = np.maximum(lo, hi).min(axis=-1)
            hit = (t_near <= t_far) & (t_far > 0)
            _take(depth, labels, np.where(hit, np.maximum(t_near, 0), np.inf), 2 + i)
    # t is the ray parameter with rays_cam z = 1, so t is the depth z directly.
    z = np.where(depth <= max_range_m, depth, np.nan)
    labels[np.isnan(z)] = 255
    clean = (rays_cam * z[..., None]).astype(np.float32)
    noisy_z = z + rng.normal(0.0, 1.0, z.shape) * depth_noise_m * np.square(z)
    points = (rays_cam * noisy_z[..., None]).astype(np.float32)
    if hole_fraction > 0:
        drop = rng.random((h, w)) < hole_fraction / 2
        bh, bw = int(h * np.sqrt(hole_fraction / 2)), int(w * np.sqrt(hole_fraction / 2))
        y0, x0 = rng.integers(0, h - bh + 1), rng.integers(0, w - bw + 1)
        drop[y0:y0 + bh, x0:x0 + bw] = True
        points[drop] = np.nan
    normal_cam = rot.T @ np.array([0.0, 0.0, 1.0])
    plane = GroundPlane.from_coefficients([*normal_cam, camera_height_m])
    return SyntheticCloud(points, labels, plane, clean)


def _take(depth: np.ndarray, labels: np.ndarray, t: np.ndarray, label: int) -> None:
    closer = (t > 0) & (t < depth)
    depth[closer] = t[closer]
    labels[closer] = label


def warehouse_boxes() -> tuple[Box, ...]:
    """A few pallet-sized and person-sized boxes in front of the camera."""
    return (Box((-1.5, 3.0, 0.0), (-0.3, 3.8, 0.144)),
            Box((0.4, 4.0, 0.0), (1.2, 4.8, 1.2)),
            Box((-0.6, 5.5, 0.0), (-0.1, 5.9, 1.8)),
            Box((2.0, 2.5, 0.0), (3.0, 3.5, 0.7)))
