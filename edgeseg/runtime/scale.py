"""The scale stage: bring a frame to the pixel scale the net was trained at.

A net trained on 320x180 frames of a camera with fx = 180 px has learnt objects of that many
pixels per metre; fed a 960x540 frame of the same camera (fx = 540 px) it sees everything 3x
larger and loses a third of its mIU. The stage resizes the frame by s = fx_train / fx_frame
(both from intrinsics: the model file's ``train_camera`` and the frame's), so a 640x360 or
960x540 camera works with a 320x180 model. The cloud is resampled at pixel centres (nearest,
exact), which for an integer factor keeps exactly the rays a camera of the smaller size would
have measured; colour is area-averaged. The resampling itself lives in
``edgeseg.preprocess.resample``, shared with training (``data.resampled_sources``).
"""

from __future__ import annotations

import numpy as np

from edgeseg.errors import InputError
from edgeseg.frame import Frame
from edgeseg.geometry.camera import Intrinsics
from edgeseg.preprocess.resample import resize_frame, scaled_size
from edgeseg.runtime.model_file import TrainCamera

__all__ = ["estimate_intrinsics", "frame_intrinsics", "model_scale_size", "resize_frame"]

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


def model_scale_size(size: tuple[int, int], intrinsics: Intrinsics, camera: TrainCamera,
                     zoom: float = 1.0) -> tuple[int, int]:
    """(height, width) of a frame of ``size`` resampled to ``zoom`` times the training
    camera's pixel scale."""
    return scaled_size(size, intrinsics, camera.fx, camera.fy, zoom)
