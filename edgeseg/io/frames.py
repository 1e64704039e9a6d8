"""Load a capture file (PCD, or depth PNG + intrinsics) as a ``Frame``."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from edgeseg.errors import InputError
from edgeseg.frame import Frame
from edgeseg.geometry.camera import Intrinsics, depth_to_points
from edgeseg.io.depth_png import read_depth_png
from edgeseg.io.pcd import read_pcd

DEPTH_SUFFIXES = (".png", ".tif", ".tiff")


def read_rgb(path: str | Path) -> np.ndarray:
    """Read a colour image as uint8 (H, W, 3) RGB."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise InputError(f"{path}: expected a readable colour image, got an unreadable file")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def load_frame(path: str | Path, *, intrinsics: Intrinsics | None = None,
               depth_scale_m: float = 0.001, max_valid_raw: int | None = None,
               rgb_path: str | Path | None = None) -> Frame:
    """Load ``path`` as a Frame: a ``.pcd`` organized cloud (with its colour if stored), or
    a 16-bit depth image back-projected with ``intrinsics`` (required then).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    rgb = read_rgb(rgb_path) if rgb_path is not None else None
    if suffix == ".pcd":
        cloud = read_pcd(path)
        if cloud.height == 1:
            raise InputError(f"{path}: expected an organized cloud (HEIGHT > 1), got an "
                             f"unorganized one with {cloud.width} points")
        if rgb is None and ("rgb" in cloud.fields or "rgba" in cloud.fields):
            rgb = cloud.rgb()
        return Frame(points=cloud.points(), rgb=rgb, intrinsics=intrinsics, name=path.stem)
    if suffix in DEPTH_SUFFIXES:
        if intrinsics is None:
            raise InputError(f"{path}: expected intrinsics (--intrinsics fx,fy,cx,cy) for a depth "
                             "image, got none")
        depth = read_depth_png(path, depth_scale_m, max_valid_raw)
        if depth.shape != (intrinsics.height, intrinsics.width):
            intrinsics = Intrinsics(intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy,
                                    depth.shape[1], depth.shape[0])
        return Frame(points=depth_to_points(depth, intrinsics), rgb=rgb, intrinsics=intrinsics,
                     name=path.stem)
    raise InputError(f"{path}: expected a .pcd cloud or a 16-bit depth image "
                     f"({', '.join(DEPTH_SUFFIXES)}), got {suffix or 'no suffix'}")
