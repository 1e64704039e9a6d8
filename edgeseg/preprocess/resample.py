"""Frame resampling to another pixel scale: the one implementation of the runtime's scale stage.

The runtime brings a 640x360 or 960x540 frame to the pixel scale its net was trained at
(``edgeseg.runtime.scale``), and training resamples high-resolution frames the same way
(``data.resampled_sources``), so the net learns the colour statistics the runtime gives it:
area-averaged colour, nearest-at-pixel-centre points. Both call these functions; a parity test
holds the two paths to identical arrays.
"""

from __future__ import annotations

import cv2
import numpy as np

from edgeseg.errors import InputError
from edgeseg.frame import Frame
from edgeseg.geometry.camera import Intrinsics

# Scales this close to 1 are not worth a resize (the net is not that scale-sensitive).
SCALE_TOLERANCE = 0.03
# Beyond these the intrinsics are wrong rather than the camera unusual.
MIN_SCALE, MAX_SCALE = 1.0 / 32, 32.0
MAX_MODEL_PIXELS = 4096 * 4096


def scaled_size(size: tuple[int, int], intrinsics: Intrinsics, target_fx_px: float,
                target_fy_px: float, zoom: float = 1.0) -> tuple[int, int]:
    """(height, width) of a frame of ``size`` = (height, width) with ``intrinsics``, resampled
    to ``zoom`` times the pixel scale of a camera with focal lengths ``target_fx_px``,
    ``target_fy_px`` (pixels); ``size`` itself when the scale is within ``SCALE_TOLERANCE`` of 1."""
    h, w = size
    scale = 0.5 * (target_fx_px / intrinsics.fx + target_fy_px / intrinsics.fy)
    if not MIN_SCALE <= scale <= MAX_SCALE:
        raise InputError(f"expected a focal length within {MAX_SCALE:g}x of the training camera's "
                         f"fx = {target_fx_px:.1f} px, got fx = {intrinsics.fx:.4g} px (wrong "
                         "intrinsics? pass them with the frame or RuntimeConfig(intrinsics=...))")
    scale *= zoom
    if abs(scale - 1.0) < SCALE_TOLERANCE:
        return h, w
    out = max(1, int(round(h * scale))), max(1, int(round(w * scale)))
    if out[0] * out[1] > MAX_MODEL_PIXELS:
        raise InputError(f"expected at most {MAX_MODEL_PIXELS} pixels at the model's scale, got "
                         f"{out[1]}x{out[0]} from {w}x{h} (scale {scale:.3g})")
    return out


def area_shrink(image: np.ndarray, dsize: tuple[int, int]) -> np.ndarray:
    """``cv2.resize(image, dsize, interpolation=cv2.INTER_AREA)`` for a uint8 image made
    smaller, dsize = (width, height): the means of the pixel blocks, rounded.

    Where both sides shrink by the same odd integer f (960x540 → 320x180: 3), the f x f box
    mean starting at each block's first pixel, read at the block corners: the same values
    (a mean of f² integers is never half-way between two, so rounding cannot differ; tested
    against INTER_AREA), 2-2.5x faster, as OpenCV's area path for such factors is not
    vectorised. Any other factor goes to INTER_AREA itself."""
    h, w = image.shape[:2]
    f = h // dsize[1] if dsize[1] else 0
    if (image.dtype == np.uint8 and f >= 3 and f % 2 == 1 and h == f * dsize[1]
            and w == f * dsize[0]):
        box = cv2.blur(image, (f, f), anchor=(0, 0), borderType=cv2.BORDER_REPLICATE)
        return cv2.resize(box, dsize, interpolation=cv2.INTER_NEAREST)
    return cv2.resize(image, dsize, interpolation=cv2.INTER_AREA)


def resize_frame(frame: Frame, size: tuple[int, int], intrinsics: Intrinsics) -> Frame:
    """``frame`` resampled to (height, width) = ``size``: points and labels nearest at pixel
    centres (for an integer factor exactly the rays a camera of the smaller size would have
    measured, and their classes), rgb area-averaged (linear when enlarging), intrinsics
    scaled; the ground plane (camera frame, metres) is kept."""
    h, w = size
    if (h, w) == frame.size:
        return frame
    dsize = (w, h)
    points = cv2.resize(frame.points, dsize, interpolation=cv2.INTER_NEAREST_EXACT)
    shrink = h < frame.size[0]
    rgb = None if frame.rgb is None else (
        area_shrink(frame.rgb, dsize) if shrink
        else cv2.resize(frame.rgb, dsize, interpolation=cv2.INTER_LINEAR))
    labels = None if frame.labels is None else np.ascontiguousarray(
        cv2.resize(frame.labels, dsize, interpolation=cv2.INTER_NEAREST_EXACT))
    return Frame(points=points, rgb=rgb, labels=labels, intrinsics=intrinsics.scaled(w, h),
                 ground_plane=frame.ground_plane, timestamp_s=frame.timestamp_s, name=frame.name)
