"""Objects: connected regions of pallet, person and forklift with their 3D position.

The reason the thesis fuses depth and semantics: a robot needs *where* the person is, not
only *that* one is. Each 8-connected region of an object class becomes a ``DetectedObject``
with statistics of its valid 3D points (NaN depth is skipped):

- camera frame (x right, y down, z forward, metres): centroid, extent (2nd–98th percentile
  range per axis), the nearest point and its Euclidean distance;
- ground frame (origin: the camera's foot point on the floor; x forward = the optical axis
  projected onto the floor, y left, z up, metres): centroid, extent, the point nearest in the
  floor plane and that horizontal distance, i.e. how far the robot would drive to reach it.

Use ``SegmentationResult.objects()``; ``find_objects`` is the function behind it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from edgeseg.errors import InputError, describe_array
from edgeseg.geometry.plane import GroundPlane

OBJECT_CLASSES = ("pallet", "person", "forklift")


@dataclass(frozen=True)
class DetectedObject:
    """One connected region of an object class.

    class_name / class_index: its label. pixels: region size at the label image's size.
    bbox_px: (x, y, width, height) in pixels. valid_points: pixels with a finite 3D point.
    centroid_m, extent_m, nearest_point_m: camera frame, metres; distance_m = |nearest_point|.
    ground_*: the same in the ground frame (None without a plane); ground_distance_m is the
    horizontal distance of the point nearest in the floor plane.
    """

    class_name: str
    class_index: int
    pixels: int
    bbox_px: tuple[int, int, int, int]
    valid_points: int
    centroid_m: tuple[float, float, float]
    extent_m: tuple[float, float, float]
    nearest_point_m: tuple[float, float, float]
    distance_m: float
    ground_centroid_m: tuple[float, float, float] | None
    ground_extent_m: tuple[float, float, float] | None
    ground_nearest_point_m: tuple[float, float, float] | None
    ground_distance_m: float | None

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON data."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


def ground_frame(plane: GroundPlane) -> tuple[np.ndarray, np.ndarray]:
    """(R (3, 3), origin (3,)): p_ground = R @ (p_camera − origin). Rows of R: forward, left, up."""
    up = np.asarray(plane.normal, np.float64)
    origin = -plane.offset_m * up  # the camera's foot point on the floor
    optical = np.array([0.0, 0.0, 1.0])
    forward = optical - (optical @ up) * up
    if np.linalg.norm(forward) < 1e-6:  # looking straight down: take image-up as forward
        forward = np.array([0.0, -1.0, 0.0]) - (np.array([0.0, -1.0, 0.0]) @ up) * up
    forward /= np.linalg.norm(forward)
    left = np.cross(up, forward)
    return np.stack([forward, left, up]), origin


def _triple(values: np.ndarray) -> tuple[float, float, float]:
    return float(values[0]), float(values[1]), float(values[2])


def _percentiles_2_98(planar: np.ndarray) -> np.ndarray:
    """(2, 3) float64: the 2nd and 98th percentiles of each row of ``planar`` (3, n), as
    ``np.percentile(planar.astype(np.float64), [2, 98], axis=1)`` (method "linear") to
    rounding (1e-13 relative, tested). The rows are sorted in their own dtype (numpy's
    vectorised sort of 3 x 44,000 float32 took 0.3 ms where np.percentile's partition at four
    positions took 1.9) and the two order statistics either side of each percentile
    interpolated linearly in float64, at numpy's virtual index."""
    ordered = np.sort(planar, axis=1)
    n = ordered.shape[1]
    out = np.empty((2, 3))
    for row, q in enumerate((0.02, 0.98)):
        virtual = n * q + (1.0 - q) - 1.0  # numpy's _compute_virtual_index, alpha = beta = 1
        below = min(max(int(np.floor(virtual)), 0), n - 1)
        above = min(below + 1, n - 1)
        gamma = virtual - below if 0 <= virtual < n - 1 else 0.0
        a = ordered[:, below].astype(np.float64)
        b = ordered[:, above].astype(np.float64)
        out[row] = a + (b - a) * gamma
    return out


def _label_type(height: int, width: int) -> int:
    """cv2.CV_16U where a (height, width) mask cannot need more than 65,534 labels besides
    the background (OpenCV's limit for 16-bit labels), else cv2.CV_32S. Any two pixels of a
    2x2 block touch, so each block meets at most one component, and OpenCV's block-based
    labelling opens at most one provisional label per block: ceil(h/2)·ceil(w/2) bounds both.
    16-bit labels halve the memory the labelling and its statistics pass through (about 2x
    faster measured, the same labels)."""
    blocks = ((height + 1) // 2) * ((width + 1) // 2)
    return cv2.CV_16U if blocks < np.iinfo(np.uint16).max else cv2.CV_32S


def find_objects(labels: np.ndarray, points: np.ndarray, class_names: Sequence[str], *,
                 plane: GroundPlane | None = None, classes: Sequence[str] = OBJECT_CLASSES,
                 min_pixels: int = 50, min_points: int = 10) -> list[DetectedObject]:
    """Connected regions of ``classes`` in ``labels`` (uint8 (H, W)) with statistics of their
    points (float32 (H, W, 3), camera frame, metres, NaN = no return), nearest first.

    Regions smaller than ``min_pixels`` or with fewer than ``min_points`` valid points are
    dropped (speckle and far-away fragments); unknown class names are ignored.
    """
    if not (isinstance(labels, np.ndarray) and labels.dtype == np.uint8 and labels.ndim == 2):
        raise InputError(f"labels: expected uint8 (H, W), got {describe_array(labels)}")
    if not isinstance(points, np.ndarray) or points.shape != labels.shape + (3,):
        raise InputError(f"points: expected {labels.shape + (3,)} to match the labels, got "
                         f"{describe_array(points)}")
    rotation, origin = ground_frame(plane) if plane is not None else (None, None)
    width = labels.shape[1]
    flat_points = np.ascontiguousarray(points, np.float32).reshape(-1)
    found = []
    for name in classes:
        if name not in class_names:
            continue
        index = list(class_names).index(name)
        # Connected components on the class's bounding box only (an absent class costs two
        # cheap passes): on a 960x540 frame, labelling with stats was most of objects().
        mask = cv2.compare(labels, index, cv2.CMP_EQ)
        x0, y0, box_w, box_h = cv2.boundingRect(mask)
        if box_w == 0:
            continue
        count, components, stats, _ = cv2.connectedComponentsWithStats(
            mask[y0:y0 + box_h, x0:x0 + box_w], connectivity=8, ltype=_label_type(box_h, box_w))
        for component in range(1, count):
            x, y, w, h, area = (int(v) for v in stats[component])
            if area < min_pixels:
                continue
            rows, cols = np.nonzero(components[y:y + h, x:x + w] == component)
            x, y = x + x0, y + y0
            # The region's points as planar (3, n) float32, one gather per coordinate:
            # numpy gathers, reduces and sorts along contiguous rows several times faster than
            # along the short axis of (n, 3), and a boolean gather of (n, 3) rows is slow.
            at = (rows + y) * width + (cols + x)
            at *= 3
            planar32 = np.empty((3, at.size), np.float32)
            for axis in range(3):
                np.take(flat_points, at + axis if axis else at, out=planar32[axis])
            # x + y + z is finite iff all three are (|coordinates| far below 1e38 m).
            finite = np.isfinite(planar32[0] + planar32[1] + planar32[2])
            if not finite.all():
                planar32 = planar32[:, finite]
            if planar32.shape[1] < min_points:
                continue
            # the order statistics from the float32 values themselves, the rest in float64
            planar = planar32.astype(np.float64)
            lo, hi = _percentiles_2_98(planar32)
            squared = planar[0] * planar[0]
            squared += planar[1] * planar[1]
            squared += planar[2] * planar[2]
            k = int(np.argmin(squared))
            centroid = planar.mean(axis=1)
            nearest, distance = planar[:, k], float(np.sqrt(squared[k]))
            ground = (None, None, None, None)
            if rotation is not None:
                g = rotation @ (planar - origin[:, None])  # (3, n): forward, left, up
                glo, ghi = _percentiles_2_98(g)
                horizontal = g[0] * g[0]  # squared: the order of np.hypot without n roots
                horizontal += g[1] * g[1]
                k = int(np.argmin(horizontal))
                # the ground frame is affine in the camera's: its centroid is the image of theirs
                ground = (_triple(rotation @ (centroid - origin)), _triple(ghi - glo),
                          _triple(g[:, k]), float(np.hypot(g[0, k], g[1, k])))
            found.append(DetectedObject(name, index, area, (x, y, w, h), planar.shape[1],
                                        _triple(centroid), _triple(hi - lo),
                                        _triple(nearest), distance, *ground))
    found.sort(key=lambda o: o.distance_m)
    return found
