"""Surface normals of an organized cloud by box-filtered neighbour differences.

The integral-image method of PCL (Holzer et al. 2012, "average 3D gradient"): smooth the
cloud with a NaN-aware box filter (OpenCV's box filter is a running-sum filter, O(1) per
pixel whatever the window), take the differences of the smoothed points ``r`` pixels to the
right/left and below/above, and cross them. Where the depth jumps between those neighbours
(an object edge) there is no normal, as with PCL's ``max_depth_change_factor``.

``step_px`` > 1 runs the method on every ``step_px``-th pixel (window scaled down to match)
and upsamples the result bilinearly: the smoothing window already spans ~9 px, so the
normals barely change while the work drops by ``step_px``². Arrays are channel-planar (three
contiguous (H, W) planes) because strided (H, W, 3) slices make the element-wise math slow.
"""

from __future__ import annotations

import cv2
import numpy as np

from edgeseg.geometry.camera import check_points


def _gradients(points: np.ndarray, window_px: int, max_depth_change: float, step_px: int = 1
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unnormalised normals (nx, ny, nz), float32 (H, W) planes; NaN = no normal.

    ``step_px``: the pixel pitch of ``points`` in full-resolution pixels (for the edge test).
    """
    h, w = points.shape[:2]
    r = window_px // 2
    planes = cv2.split(np.ascontiguousarray(points))
    valid = np.isfinite(planes[2])
    count = cv2.boxFilter(valid.view(np.uint8), cv2.CV_32F, (window_px, window_px),
                          normalize=False, borderType=cv2.BORDER_CONSTANT)
    # Holes take the mean of their valid neighbours so they do not poison the differences
    # of the pixels around them; callers drop the normals of holes themselves at the end.
    count[count < 0.5] = np.nan
    smooth = []
    for plane in planes:
        cv2.patchNaNs(plane, 0.0)
        total = cv2.boxFilter(plane, -1, (window_px, window_px), normalize=False,
                              borderType=cv2.BORDER_CONSTANT)
        smooth.append(cv2.divide(total, count))
    sx, sy, sz = smooth
    inner = (slice(r, h - r), slice(r, w - r))
    # Differences over 2r pixels, cropped to the interior where both neighbours exist.
    ax, ay, az = (p[r:h - r, 2 * r:] - p[r:h - r, :w - 2 * r] for p in smooth)
    bx, by, bz = (p[2 * r:, r:w - r] - p[:h - 2 * r, r:w - r] for p in smooth)
    out = [np.full((h, w), np.nan, np.float32) for _ in range(3)]
    # n = b × a (vertical × horizontal difference): for x right, y down this faces the camera
    # on every visible surface (the projection keeps the orientation of what it sees).
    np.subtract(by * az, bz * ay, out=out[0][inner])
    np.subtract(bz * ax, bx * az, out=out[1][inner])
    np.subtract(bx * ay, by * ax, out=out[2][inner])
    limit = np.float32(max_depth_change * 2 * r * step_px) * sz[inner]
    with np.errstate(invalid="ignore"):
        edge = (np.abs(az) > limit) | (np.abs(bz) > limit)
    for plane in out:
        plane[inner][edge] = np.nan
    return out[0], out[1], out[2]


def _strided(points: np.ndarray, window_px: int, step_px: int) -> tuple[np.ndarray, int]:
    """The cloud on a step_px-coarser grid (block means) and the matching window.

    Averaging, not decimating: each coarse point keeps the noise reduction of the step_px²
    points it replaces. A block with any hole becomes a hole (NaN propagates through the
    area filter); the NaN-aware box filter that follows simply has one sample less there.
    """
    if step_px == 1:
        return points, window_px
    h, w = points.shape[:2]
    hs, ws = h // step_px, w // step_px
    crop = points[:hs * step_px, :ws * step_px]
    small = cv2.resize(crop, (ws, hs), interpolation=cv2.INTER_AREA)
    return small, max(3, (window_px // step_px) | 1)


def upsample_grid(image: np.ndarray, shape: tuple[int, int], step_px: int,
                  interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
    """Bring an image on the step_px-coarser block grid back to ``shape`` (H, W).

    Coarse pixel k is the mean of full pixels k·step … k·step + step - 1, so its centre is
    at k·step + (step - 1) / 2: an affine warp with that offset (BORDER_REPLICATE at edges).
    """
    if step_px == 1:
        return image
    h, w = shape
    shift = (step_px - 1) / 2.0
    m = np.array([[1.0 / step_px, 0, -shift / step_px], [0, 1.0 / step_px, -shift / step_px]],
                 np.float32)
    return cv2.warpAffine(image, m, (w, h), flags=interpolation | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REPLICATE)


def estimate_normals(points: np.ndarray, window_px: int = 9, max_depth_change: float = 0.05,
                     step_px: int = 1) -> np.ndarray:
    """Unit surface normals, float32 (H, W, 3), camera frame, pointing towards the camera.

    points: float32 (H, W, 3), metres, NaN = no return.
    window_px: odd box side; neighbours are taken ``window_px // 2`` pixels away, so a
        border of that width has no normals.
    max_depth_change: relative depth change per pixel of offset above which the
        neighbours straddle an edge (|Δz| > factor · z · 2r); those pixels get NaN.
    step_px: compute on every step-th pixel and upsample (1 = full resolution).
    """
    check_points(points)
    small, window = _strided(points, window_px, step_px)
    nx, ny, nz = _gradients(small, window, max_depth_change, step_px)
    length = cv2.magnitude(cv2.magnitude(nx, ny), nz)
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = cv2.merge([nx / length, ny / length, nz / length])
    if step_px > 1:
        unit = upsample_grid(unit, points.shape[:2], step_px)
        length = np.linalg.norm(unit, axis=2, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            unit = unit / length
    unit[np.isnan(points[..., 2])] = np.nan  # no return, no normal
    return unit


def coarse_surface_angle_deg(points: np.ndarray, up: np.ndarray, window_px: int = 9,
                             max_depth_change: float = 0.05, step_px: int = 1) -> np.ndarray:
    """The angle channel on the step_px-coarser block grid, float32 (H // step, W // step) °.

    NaN where there is no normal (depth edges, blocks without returns). Computed as
    atan2(|n × g|, n · g) on unnormalised normals: no normalisation and no slow arccos.
    """
    check_points(points)
    g = np.asarray(up, np.float64)
    g = (g / np.linalg.norm(g)).astype(np.float32)
    small, window = _strided(points, window_px, step_px)
    nx, ny, nz = _gradients(small, window, max_depth_change, step_px)
    along = nx * g[0] + ny * g[1] + nz * g[2]
    length_sq = nx * nx + ny * ny + nz * nz
    across = np.sqrt(np.maximum(length_sq - along * along, 0, dtype=np.float32))
    undefined = np.isnan(along)
    cv2.patchNaNs(along, 0.0)
    cv2.patchNaNs(across, 0.0)
    angle = cv2.phase(along, across, angleInDegrees=True)
    angle[undefined] = np.nan
    return angle


def surface_angle_deg(points: np.ndarray, up: np.ndarray, window_px: int = 9,
                      max_depth_change: float = 0.05, step_px: int = 1) -> np.ndarray:
    """Angle between the camera-facing surface normal and ``up``, float32 (H, W) degrees.

    Equals ``arccos(estimate_normals(points) · up)``; NaN where there is no normal.
    """
    angle = coarse_surface_angle_deg(points, up, window_px, max_depth_change, step_px)
    angle = upsample_grid(angle, points.shape[:2], step_px)
    angle[np.isnan(points[..., 2])] = np.nan  # no return, no normal
    return angle
