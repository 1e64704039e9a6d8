"""RANSAC ground-plane fit guided by the camera-mount prior (thesis § 4.1, "height over ground").

The largest plane in a warehouse image is often a rack front or a back wall, so the fit does
not simply take the biggest consensus set: every hypothesis must agree with the mount prior
(normal within ``max_tilt_deg`` of ``expected_normal``, camera height within
``camera_height_range_m``) to compete, and the refined plane is validated again.

Vectorised: all hypotheses are scored at once on a seeded subsample of the valid points,
then the winner is refined by least squares on its inliers over the whole cloud.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from edgeseg.config.schema import GroundConfig
from edgeseg.errors import InputError, PlaneNotFoundError
from edgeseg.geometry.camera import check_points
from edgeseg.geometry.plane import GroundPlane

REFINE_POINTS = 65536  # grid points the fit works on (RANSAC sample and refinement)


@dataclass(frozen=True)
class PlaneFit:
    """Result of a fit. ``inlier_mask``: bool (H, W), points within the threshold of ``plane``;
    ``inlier_count`` / ``valid_count`` over the searched region; ``rms_m`` of the inliers'
    distances, estimated on the fit's point grid."""

    plane: GroundPlane
    inlier_mask: np.ndarray
    inlier_count: int
    valid_count: int
    rms_m: float

    @property
    def inlier_fraction(self) -> float:
        """Inliers over valid points of the searched region."""
        return self.inlier_count / max(self.valid_count, 1)


def _region_slices(shape: tuple[int, int], region: tuple[float, float, float, float] | None
                   ) -> tuple[slice, slice]:
    h, w = shape
    if region is None:
        return slice(0, h), slice(0, w)
    x0, y0, x1, y1 = region
    return (slice(int(round(y0 * h)), max(int(round(y1 * h)), int(round(y0 * h)) + 1)),
            slice(int(round(x0 * w)), max(int(round(x1 * w)), int(round(x0 * w)) + 1)))


def _least_squares_plane(points: np.ndarray) -> np.ndarray:
    """Plane [a, b, c, d] through (N, 3) points minimising weighted orthogonal distances.

    Depth-camera noise grows with range (σ ∝ z² for ToF and structured light), so each point
    is weighted by 1/z²: near points, which are measured best, pull hardest (float64).
    """
    weights = 1.0 / np.square(points[:, 2])
    weights /= weights.sum()
    centroid = weights @ points
    centred = points - centroid
    _, vectors = np.linalg.eigh((centred * weights[:, None]).T @ centred)
    normal = vectors[:, 0]
    return np.array([*normal, -float(normal @ centroid)])


def _prior_ok(normals: np.ndarray, offsets: np.ndarray, config: GroundConfig) -> np.ndarray:
    expected = np.asarray(config.expected_normal, np.float64)
    expected = expected / np.linalg.norm(expected)
    lo, hi = config.camera_height_range_m
    return ((normals @ expected >= np.cos(np.radians(config.max_tilt_deg)))
            & (offsets >= lo) & (offsets <= hi))


def fit_ground_plane(points: np.ndarray, config: GroundConfig = GroundConfig(),
                     region: tuple[float, float, float, float] | None = None) -> PlaneFit:
    """Fit the floor plane of an organized cloud.

    points: float32 (H, W, 3), camera frame, metres, NaN = no return.
    region: (x0, y0, x1, y1) image fractions to search (overrides ``config.region``); the
        inlier mask still covers the whole image.
    Raises ``InputError`` for an all-NaN cloud and ``PlaneNotFoundError`` when no plane with
    enough support matches the mount prior.
    """
    check_points(points)
    rows, cols = _region_slices(points.shape[:2], region if region is not None else config.region)
    region_points = points[rows, cols]
    # contract: an organized cloud marks "no return" with NaN in all of x, y, z.
    n_valid = int(np.count_nonzero(np.isfinite(region_points[..., 2])))
    if n_valid == 0:
        raise InputError("expected a cloud with valid (non-NaN) points in the search region, "
                         "got only NaN")
    need = max(config.min_inliers, int(np.ceil(config.min_inlier_fraction * n_valid)))
    if n_valid < need:
        raise PlaneNotFoundError(f"expected at least {need} valid points to fit the ground plane, "
                                 f"got {n_valid}")
    # Fit on a regular pixel grid of at most ~65k points: the least-squares error (σ/√N) is
    # far below the threshold already, the cost stays O(1) in the image size, and reading a
    # strided grid is cache-friendly where random gathers from 500k points are not.
    h, w = region_points.shape[:2]
    step = max(1, int(np.ceil(np.sqrt(h * w / REFINE_POINTS))))
    grid = region_points[::step, ::step].reshape(-1, 3)
    grid = grid[np.isfinite(grid[:, 2])].astype(np.float64)
    if grid.shape[0] < 3:
        grid = region_points.reshape(-1, 3)
        grid = grid[np.isfinite(grid[:, 2])].astype(np.float64)
    rng = np.random.default_rng(config.seed)
    m = min(config.ransac_sample_points, grid.shape[0])
    sample = grid[rng.integers(0, grid.shape[0], size=m)]

    # All hypotheses at once: (K, 3) normals from random triples, oriented camera-side.
    triples = sample[rng.integers(0, m, size=(config.ransac_iterations, 3))]
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    norms = np.linalg.norm(normals, axis=1)
    keep = norms > 1e-9
    normals = normals[keep] / norms[keep, None]
    offsets = -np.einsum("kj,kj->k", normals, triples[keep, 0])
    flip = offsets < 0
    normals[flip] *= -1
    offsets[flip] *= -1
    admissible = _prior_ok(normals, offsets, config)
    if not admissible.any():
        raise PlaneNotFoundError(_prior_message(normals, offsets, config, sample))
    normals, offsets = normals[admissible], offsets[admissible]
    distances = np.abs(sample.astype(np.float32) @ normals.T.astype(np.float32)
                       + offsets.astype(np.float32))
    scores = (distances < config.ransac_threshold_m).sum(axis=0)
    best = int(np.argmax(scores))
    coef = np.array([*normals[best], offsets[best]])

    for _ in range(config.refine_iterations):
        inliers = np.abs(grid @ coef[:3] + coef[3]) < config.ransac_threshold_m
        if inliers.sum() < 3:
            break
        coef = _least_squares_plane(grid[inliers])
    plane = GroundPlane.from_coefficients(coef)
    if not _prior_ok(np.asarray([plane.normal]), np.asarray([plane.offset_m]), config)[0]:
        raise PlaneNotFoundError(
            f"expected the refined plane to match the mount prior: within {config.max_tilt_deg}° of "
            f"{list(config.expected_normal)} at camera height {list(config.camera_height_range_m)} "
            f"m, got {plane.tilt_deg(config.expected_normal):.1f}° at {plane.offset_m:.2f} m")
    height = plane.height_of(points)
    mask = np.abs(height) < config.ransac_threshold_m  # NaN compares False
    count = int(np.count_nonzero(mask[rows, cols]))
    if count < need:
        raise PlaneNotFoundError(f"expected a ground plane matching the mount prior supported by "
                                 f"at least {need} points ({config.min_inlier_fraction:.0%} of "
                                 f"{n_valid} valid), got {count} within "
                                 f"{config.ransac_threshold_m} m")
    residual = grid @ np.asarray(plane.normal) + plane.offset_m
    rms = float(np.sqrt(np.mean(np.square(residual[np.abs(residual) < config.ransac_threshold_m]))))
    return PlaneFit(plane, mask, count, int(n_valid), rms)


def _prior_message(normals: np.ndarray, offsets: np.ndarray, config: GroundConfig,
                   sample: np.ndarray) -> str:
    """Describe the best unconstrained plane so the user can see how the prior disagrees."""
    if normals.size == 0:
        return "expected non-degenerate point triples for RANSAC, got only collinear points"
    distances = np.abs(sample @ normals.T + offsets)
    best = int(np.argmax((distances < config.ransac_threshold_m).sum(axis=0)))
    plane = GroundPlane.from_coefficients([*normals[best], offsets[best]])
    return (f"expected a plane within {config.max_tilt_deg}° of {list(config.expected_normal)} "
            f"at camera height {list(config.camera_height_range_m)} m (the mount prior), got "
            f"none; the largest plane is {plane.tilt_deg(config.expected_normal):.1f}° off at "
            f"{plane.offset_m:.2f} m (adjust ground.expected_normal / camera_height_range_m?)")


class GroundPlaneTracker:
    """A static plane per sequence with optional re-estimation (thesis § 4.1).

    The first frame is fitted; later frames reuse the plane, re-fitting every
    ``reestimate_every_frames`` frames and when the cached plane's inlier fraction falls
    below ``reestimate_below_inlier_fraction`` (e.g. after the camera was bumped).
    """

    def __init__(self, config: GroundConfig, plane: GroundPlane | None = None) -> None:
        self.config = config
        self.plane = plane
        self.frames_since_fit = 0
        self.fit_count = 0
        self.last_fit: PlaneFit | None = None

    def _needs_fit(self, points: np.ndarray) -> bool:
        cfg = self.config
        if self.plane is None:
            return True
        if cfg.reestimate_every_frames and self.frames_since_fit >= cfg.reestimate_every_frames:
            return True
        if cfg.reestimate_below_inlier_fraction > 0:
            height = self.plane.height_of(points)
            valid = np.isfinite(height)
            support = np.count_nonzero(np.abs(height[valid]) < cfg.ransac_threshold_m)
            return support < cfg.reestimate_below_inlier_fraction * max(valid.sum(), 1)
        return False

    def update(self, points: np.ndarray) -> tuple[GroundPlane, bool]:
        """Return the plane for this frame and whether it was freshly fitted."""
        fitted = self._needs_fit(points)
        if fitted:
            self.last_fit = fit_ground_plane(points, self.config)
            self.plane = self.last_fit.plane
            self.frames_since_fit = 0
            self.fit_count += 1
        self.frames_since_fit += 1
        assert self.plane is not None  # contract: set by the fit above or the constructor
        return self.plane, fitted
