"""Floor markers as in thesis § 4.1: a white-outlined square with a code such as "Q63".

One drawing function serves both the scene generator (the marker's paint on the floor) and
the augmentation that pastes generated markers into frames, so both look alike.
"""

from __future__ import annotations

import string

import cv2
import numpy as np


def random_marker_code(rng: np.random.Generator) -> str:
    """A code like "Q63": one capital letter and two digits."""
    letter = string.ascii_uppercase[int(rng.integers(0, 26))]
    return f"{letter}{int(rng.integers(0, 100)):02d}"


def draw_marker_paint(code: str, size_px: int, *, filled: bool = False,
                      line_fraction: float = 0.08) -> np.ndarray:
    """Paint coverage of a square marker, float32 (size_px, size_px) in [0, 1] (1 = paint).

    Outline style (the thesis's): a white border ``line_fraction`` of the side wide and the
    code in white strokes; filled style: a white square with the code left unpainted.
    Anti-aliased, so edges blend with the floor when the caller mixes colours.
    """
    if size_px < 8:
        raise ValueError(f"expected a marker of at least 8 px, got {size_px}")
    canvas = np.zeros((size_px, size_px), np.uint8)
    line = max(1, int(round(size_px * line_fraction)))
    if filled:
        canvas[:] = 255
    else:
        half = line // 2
        cv2.rectangle(canvas, (half, half), (size_px - 1 - half, size_px - 1 - half), 255, line,
                      cv2.LINE_AA)
    font = cv2.FONT_HERSHEY_DUPLEX
    thickness = max(1, int(round(size_px * 0.05)))
    (tw, th), _ = cv2.getTextSize(code, font, 1.0, thickness)
    scale = 0.66 * (size_px - 2 * line) / max(tw, 1)
    thickness = max(1, int(round(thickness * scale)))
    (tw, th), _ = cv2.getTextSize(code, font, scale, thickness)
    origin = ((size_px - tw) // 2, (size_px + th) // 2)
    cv2.putText(canvas, code, origin, font, scale, 0 if filled else 255, thickness, cv2.LINE_AA)
    return canvas.astype(np.float32) / 255.0
