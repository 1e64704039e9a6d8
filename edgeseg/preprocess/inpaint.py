"""Hole filling: Navier–Stokes inpainting on a downsampled image (thesis § 4.1, fig. 4.2).

The expensive inpainting runs on a ``scale``-times image (0.25 in the thesis) with radius 3;
the result is upsampled and used only at the holes of the full-resolution image, so every
valid value stays bit-identical.
"""

from __future__ import annotations

import cv2
import numpy as np

from edgeseg.errors import InputError, describe_array


def inpaint_holes(image: np.ndarray, scale: float = 0.25, radius_px: float = 3.0,
                  holes: np.ndarray | None = None) -> np.ndarray:
    """Fill the holes of a float32 (H, W) or (H, W, C) image; valid pixels are unchanged.

    holes: bool mask of the image's shape, or (H, W) shared by all channels; default
        ``isnan(image)``. A caller may mark more pixels as holes (their values are then
        replaced) but every NaN must be marked.
    Each channel is inpainted on its own (thesis: "processes each color channel
    separately"); resampling runs on all channels at once. Returns a new array without NaN.
    Raises ``InputError`` when a channel has no valid value at all.
    """
    if not isinstance(image, np.ndarray) or image.ndim not in (2, 3) or image.dtype != np.float32:
        raise InputError(f"expected a float32 image (H, W) or (H, W, C) with NaN holes, got "
                         f"{describe_array(image)}")
    if not 0 < scale <= 1:
        raise InputError(f"scale: expected a value in (0, 1], got {scale}")
    if holes is None:
        holes = np.isnan(image)
    elif holes.shape not in (image.shape, image.shape[:2]) or holes.dtype != np.bool_:
        raise InputError(f"holes: expected a bool mask of shape {image.shape} or "
                         f"{image.shape[:2]}, got {describe_array(holes)}")
    if not holes.any():
        return image.copy()
    h, w = image.shape[:2]
    size = (max(1, int(round(w * scale))), max(1, int(round(h * scale))))
    measured = np.logical_not(holes)
    # The output doubles as the zero-filled source: copying the measured pixels into a zeroed
    # array (one pass; faster than a fresh masked copy) leaves the holes at zero until the
    # end, when they are overwritten.
    out = np.zeros_like(image)
    cv2.copyTo(image, measured.view(np.uint8), out)
    # NaN-aware area downsampling: each small pixel is the mean of its valid pixels only.
    total = cv2.resize(out, size, interpolation=cv2.INTER_AREA)
    weight = cv2.resize(measured.astype(np.float32), size, interpolation=cv2.INTER_AREA)
    if total.ndim == 2:
        total = total[..., None]
    if weight.ndim == 2:
        weight = weight[..., None]  # one mask shared by every channel
    filled_small = []
    for c in range(total.shape[2]):
        channel_weight = weight[..., min(c, weight.shape[2] - 1)]
        empty = channel_weight < 1e-6
        if empty.all():
            raise InputError(f"expected channel {c} to have some valid values to inpaint from, "
                             "got only holes")
        small = total[..., c] / np.maximum(channel_weight, np.float32(1e-6))
        if empty.any():
            small = cv2.inpaint(small, empty.view(np.uint8), float(radius_px), cv2.INPAINT_NS)
        filled_small.append(small)
    small_image = filled_small[0] if image.ndim == 2 else cv2.merge(filled_small)
    filled = cv2.resize(small_image, (w, h), interpolation=cv2.INTER_LINEAR)
    # Only hole pixels are written: every valid value stays bit-identical. (A 2-D mask
    # applies to all channels of a multi-channel image.)
    cv2.copyTo(filled.reshape(image.shape), holes.view(np.uint8), out)
    return out
