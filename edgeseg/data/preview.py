"""Pictures of dataset frames: RGB, depth, labels and height over ground, side by side."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from edgeseg.frame import Frame
from edgeseg.reports.visualize import colorize, colorize_labels, side_by_side


def frame_preview(frame: Frame, colours: Sequence[Sequence[int]], *, max_depth_m: float = 5.0,
                  height_range_m: tuple[float, float] = (0.0, 5.0)) -> np.ndarray:
    """RGB | depth | labels | H (height over the frame's ground plane), uint8 RGB.

    Black in depth and H = no return. H here is the raw height for looking at, mapped over
    ``height_range_m`` as the thesis's 8-bit H channel is; the network's input comes from
    the shared preprocessing, not from this picture.
    """
    depth = frame.points[..., 2]
    missing = ~np.isfinite(depth)
    depth_u8 = np.clip(np.nan_to_num(depth) / max_depth_m * 255, 0, 255).astype(np.uint8)
    tiles = []
    captions = []
    if frame.rgb is not None:
        tiles.append(frame.rgb)
        captions.append("RGB")
    tiles.append(colorize(depth_u8, missing))
    captions.append(f"depth 0-{max_depth_m:g} m")
    if frame.labels is not None:
        tiles.append(colorize_labels(frame.labels, colours))
        captions.append("labels")
    if frame.ground_plane is not None:
        lo, hi = height_range_m
        height = frame.ground_plane.height_of(frame.points)
        h_u8 = np.clip((np.nan_to_num(height, nan=lo) - lo) / (hi - lo) * 255, 0, 255)
        tiles.append(colorize(h_u8.astype(np.uint8), missing))
        captions.append(f"H {lo:g}-{hi:g} m")
    return side_by_side(tiles, captions)
