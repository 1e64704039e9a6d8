"""16-bit depth PNGs: raw integer units × ``depth_scale_m`` = metres; 0 = no return."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from edgeseg.atomic import atomic_write
from edgeseg.errors import InputError, describe_array

MAX_RAW = 65535  # the largest 16-bit raw value


def read_depth_png(path: str | Path, depth_scale_m: float,
                   max_valid_raw: int | None = None) -> np.ndarray:
    """Read a 16-bit depth PNG as float32 (H, W) metres along the optical axis, NaN = no return.

    depth_scale_m: metres per raw unit (0.001 for millimetres, 0.0001 for ESANet's 0.1 mm).
    max_valid_raw: raw values above this are invalid too (e.g. 65534 when 65535 = saturated).
    """
    if not (np.isfinite(depth_scale_m) and depth_scale_m > 0):
        raise InputError(f"depth_scale_m: expected a positive finite scale, got {depth_scale_m}")
    if max_valid_raw is not None and not 1 <= max_valid_raw <= MAX_RAW:
        raise InputError(f"max_valid_raw: expected a raw depth value in 1..{MAX_RAW} (0 is 'no "
                         f"return' already), got {max_valid_raw}")
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise InputError(f"{path}: expected a readable PNG depth image, got an unreadable file")
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise InputError(f"{path}: expected a 16-bit single-channel depth PNG, got "
                         f"{describe_array(raw)}")
    invalid = raw == 0
    if max_valid_raw is not None:
        invalid |= raw > max_valid_raw
    depth = raw.astype(np.float32) * np.float32(depth_scale_m)
    depth[invalid] = np.nan
    return depth


def write_depth_png(path: str | Path, depth_m: np.ndarray, depth_scale_m: float = 0.001) -> Path:
    """Write float depth (H, W) metres as 16-bit PNG (raw = round(depth / scale), 0 = no return).

    Values that do not fit 16 bit are an ``InputError`` rather than a silent wrap-around.
    """
    depth = np.asarray(depth_m, dtype=np.float64)
    if depth.ndim != 2:
        raise InputError(f"depth: expected (H, W), got {describe_array(depth)}")
    raw = np.where(np.isfinite(depth) & (depth > 0), np.round(depth / depth_scale_m), 0)
    if raw.max(initial=0) > 65535:
        raise InputError(f"depth: expected values up to {65535 * depth_scale_m:.3f} m at scale "
                         f"{depth_scale_m}, got {np.nanmax(depth):.3f} m")
    image = raw.astype(np.uint16)

    def write(tmp: Path) -> None:
        if not cv2.imwrite(str(tmp), image):
            raise OSError(f"could not write {path}")

    return atomic_write(path, write)
