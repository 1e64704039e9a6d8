"""The scale stage: bring a frame to the pixel scale the net was trained at.

A net trained on 320x180 frames of a camera with fx = 180 px has learnt objects of that many
pixels per metre; fed a 960x540 frame of the same camera (fx = 540 px) it sees everything 3x
larger and loses a third of its mIU. The stage resizes the frame by s = fx_train / fx_frame
(both from intrinsics: the model file's ``train_camera`` and the frame's), so a 640x360 or
960x540 camera works with a 320x180 model. The cloud is resampled at pixel centres (nearest,
exact), which for an integer factor keeps exactly the rays a camera of the smaller size would
have measured; colour is area-averaged. The resampling itself lives in
``edgeseg.preprocess.resample``, shared with training (``data.resampled_sources``).

Bounds (docs/runtime.md "Frame sizes the scale stage accepts"): a scale factor outside
[1/32, 8] is an ``InputError`` (the intrinsics are wrong, or the camera has under an eighth of
the training camera's pixels per radian: nothing left to enlarge); and the frame at the model's
scale never exceeds ``MAX_AREA_FACTOR`` x the training frame's pixels (x zoom²). A frame that
would (a very wide lens, a small frame enlarged) is resampled to that area instead, keeping its
aspect, and the result carries a warning. The bound also caps what the engine allocates for
any frame (its arena grows to the largest input it has run).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from edgeseg.errors import InputError
from edgeseg.frame import Frame
from edgeseg.geometry.camera import Intrinsics
from edgeseg.preprocess.resample import resize_frame
from edgeseg.runtime.model_file import TrainCamera

__all__ = ["estimate_intrinsics", "frame_intrinsics", "model_scale_size", "resize_frame"]

# Scales this close to 1 are not worth a resize (the net is not that scale-sensitive).
SCALE_TOLERANCE = 0.03
# Beyond these the intrinsics are wrong rather than the camera unusual (8x: a 40x22 frame of
# a 320x180 model's field of view; the net would see 64 copies of every pixel).
MIN_SCALE, MAX_SCALE = 1.0 / 32, 8.0
# The model-scale frame is at most this many training frames' area (x zoom²): 640x360 for a
# 320x180 model, a field of view of 2x the training camera's tangent each way (121° for its
# 83°). Wider is resampled to this area (a warning in the result).
MAX_AREA_FACTOR = 4.0
MIN_FIT_POINTS = 10


def estimate_intrinsics(points: np.ndarray, step: int = 8) -> Intrinsics:
    """Pinhole intrinsics of an organized cloud from a ``step``-strided pixel grid (u = fx·x/z
    + cx by least squares); cheap enough to run per frame (about 1/64 of the pixels)."""
    h, w = points.shape[:2]
    for stride in (step, 1):
        grid = points[::stride, ::stride]
        valid = np.isfinite(grid).all(axis=2) & (grid[..., 2] > 0)
        if valid.sum() >= MIN_FIT_POINTS:
            break
    else:
        raise InputError(f"expected at least {MIN_FIT_POINTS} valid points to estimate the "
                         f"camera's focal length (or intrinsics with the frame), got {valid.sum()}")
    vv, uu = np.nonzero(valid)
    p = grid[valid].astype(np.float64)
    a = np.stack([p[:, 0] / p[:, 2], np.ones(len(p))], 1)
    b = np.stack([p[:, 1] / p[:, 2], np.ones(len(p))], 1)
    (fx, cx), *_ = np.linalg.lstsq(a, uu * float(stride), rcond=None)
    (fy, cy), *_ = np.linalg.lstsq(b, vv * float(stride), rcond=None)
    if not (np.isfinite([fx, fy]).all() and fx > 0 and fy > 0):
        raise InputError(f"expected a cloud from a pinhole camera (positive focal lengths), got "
                         f"fx={fx:.3g}, fy={fy:.3g}; pass the intrinsics with the frame")
    return Intrinsics(float(fx), float(fy), float(cx), float(cy), w, h)


def frame_intrinsics(frame: Frame, fallback: Intrinsics | None) -> Intrinsics:
    """The frame's intrinsics, else ``fallback`` scaled to the frame, else estimated."""
    if frame.intrinsics is not None:
        return frame.intrinsics
    h, w = frame.size
    if fallback is not None:
        if (fallback.height, fallback.width) == (h, w):
            return fallback
        if abs(fallback.width / fallback.height - w / h) < 0.01:
            return fallback.scaled(w, h)
    return estimate_intrinsics(frame.points)


@dataclass(frozen=True)
class ModelScale:
    """Where the scale stage takes a frame: ``size`` (height, width) at the model's scale,
    ``scale`` the factor applied (model px per frame px), ``wanted_scale`` the factor the
    intrinsics asked for (larger than ``scale`` only when the area cap applied)."""

    size: tuple[int, int]
    scale: float
    wanted_scale: float

    @property
    def capped(self) -> bool:
        """Whether the area cap made the frame smaller than the training pixel scale."""
        return self.scale < self.wanted_scale

    def warning(self, frame_size: tuple[int, int]) -> str:
        """One line for ``SegmentationResult.warnings`` ('' when not capped)."""
        if not self.capped:
            return ""
        (h, w), (mh, mw) = frame_size, self.size
        return (f"scale: {w}x{h} at the training pixel scale would be "
                f"{w * self.wanted_scale:.0f}x{h * self.wanted_scale:.0f}, over "
                f"{MAX_AREA_FACTOR:g}x the training frame's area; ran at {mw}x{mh} (scale "
                f"{self.scale:.3g} instead of {self.wanted_scale:.3g}: check the intrinsics)")


def max_model_pixels(camera: TrainCamera, zoom: float = 1.0) -> int:
    """The largest frame area, pixels, the scale stage hands the net (``MAX_AREA_FACTOR``)."""
    return int(MAX_AREA_FACTOR * camera.width * camera.height * zoom * zoom)


def plan_model_scale(size: tuple[int, int], intrinsics: Intrinsics, camera: TrainCamera,
                     zoom: float = 1.0) -> ModelScale:
    """Where a frame of ``size`` (height, width) goes at ``zoom`` times the training camera's
    pixel scale, within the bounds of the module docstring (``InputError`` outside them)."""
    h, w = size
    scale = 0.5 * (camera.fx / intrinsics.fx + camera.fy / intrinsics.fy)
    if not MIN_SCALE <= scale <= MAX_SCALE:
        raise InputError(f"expected a focal length within 1/{MAX_SCALE:g}x to {1 / MIN_SCALE:g}x of "
                         f"the training camera's fx = {camera.fx:.1f} px, got fx = "
                         f"{intrinsics.fx:.4g} px (wrong intrinsics? pass them with the frame or "
                         "RuntimeConfig(intrinsics=...))")
    wanted = scale * zoom
    if abs(wanted - 1.0) < SCALE_TOLERANCE:
        if h * w <= max_model_pixels(camera, zoom):
            return ModelScale((h, w), 1.0, 1.0)
        wanted = 1.0
    bound = max_model_pixels(camera, zoom)
    cap = (bound / (h * w)) ** 0.5
    if wanted <= cap:
        out = max(1, round(h * wanted)), max(1, round(w * wanted))
        if out[0] * out[1] <= bound:
            return ModelScale(out, wanted, wanted)
        return ModelScale((max(1, int(h * wanted)), max(1, int(w * wanted))), wanted, wanted)
    # Rounded down (the capped area never exceeds the bound), past float noise: 1080 x √(1/9)
    # is 359.99999999999994.
    return ModelScale((max(1, int(h * cap + 1e-6)), max(1, int(w * cap + 1e-6))), cap, wanted)


def model_scale_size(size: tuple[int, int], intrinsics: Intrinsics, camera: TrainCamera,
                     zoom: float = 1.0) -> tuple[int, int]:
    """(height, width) of a frame of ``size`` resampled to ``zoom`` times the training
    camera's pixel scale (``plan_model_scale(...).size``)."""
    return plan_model_scale(size, intrinsics, camera, zoom).size
