"""Pictures people would rather look at: colourised encodings and side-by-side previews."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np


def colorize(values_u8: np.ndarray, missing: np.ndarray | None = None) -> np.ndarray:
    """Turbo-colourise an 8-bit (H, W) image to uint8 RGB (H, W, 3); ``missing`` pixels black."""
    rgb = cv2.cvtColor(cv2.applyColorMap(values_u8, cv2.COLORMAP_TURBO), cv2.COLOR_BGR2RGB)
    if missing is not None:
        rgb[missing] = 0
    return rgb


def colorize_labels(labels: np.ndarray, colours: Sequence[Sequence[int]],
                    ignore_index: int = 255) -> np.ndarray:
    """uint8 RGB (H, W, 3) of a label map (H, W) of class ids; ignored and unknown ids white."""
    palette = np.full((256, 3), 255, np.uint8)
    palette[: len(colours)] = np.asarray(colours, np.uint8)
    palette[ignore_index] = 255
    return palette[labels.astype(np.uint8, copy=False)]


def side_by_side(images: list[np.ndarray], labels: list[str] | None = None,
                 gap_px: int = 4) -> np.ndarray:
    """Concatenate uint8 RGB or gray images of one height horizontally, with optional captions."""
    tiles = []
    for i, image in enumerate(images):
        tile = image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)
        tile = np.ascontiguousarray(tile)
        if labels is not None:
            tile = tile.copy()
            scale = max(0.4, tile.shape[0] / 800)
            cv2.putText(tile, labels[i], (8, int(28 * scale) + 4), cv2.FONT_HERSHEY_SIMPLEX, scale,
                        (255, 255, 255), max(1, int(2 * scale)), cv2.LINE_AA)
        tiles.append(tile)
        if i < len(images) - 1:
            tiles.append(np.full((tile.shape[0], gap_px, 3), 255, np.uint8))
    return np.concatenate(tiles, axis=1)
