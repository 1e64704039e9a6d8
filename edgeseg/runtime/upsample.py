"""The upsample stage: labels at the model's scale → labels at the input size, colour-guided.

Away from label boundaries every input pixel takes its cell's label (nearest). At the
boundaries (cells whose 3x3 neighbourhood holds more than one label) each input pixel votes
among the labels of the 3x3 neighbouring cells with joint-bilateral weights (Kopf et al.
2007): a spatial Gaussian in cell units times a colour Gaussian between the pixel's colour
and the cell's (area-averaged) colour, so an edge that falls inside a cell follows the image.
Only boundary pixels pay for the vote (about a tenth of a 960x540 frame).
"""

from __future__ import annotations

import cv2
import numpy as np

from edgeseg.errors import InputError, describe_array

SIGMA_CELLS = 1.0  # spatial σ in cells (measured: 1.0 beat 0.6 and 0.4 on mIU)


def upsample_labels(labels: np.ndarray, size: tuple[int, int], *, rgb: np.ndarray | None = None,
                    rgb_small: np.ndarray | None = None, sigma_color: float = 13.0) -> np.ndarray:
    """uint8 (h, w) labels → uint8 (H, W) = ``size``.

    rgb: uint8 (H, W, 3) input image and rgb_small: uint8 (h, w, 3) the image the labels
    were computed on; both given → colour-guided at boundaries, else nearest.
    sigma_color: colour Gaussian σ in 8-bit units.
    """
    if not (isinstance(labels, np.ndarray) and labels.dtype == np.uint8 and labels.ndim == 2):
        raise InputError(f"labels: expected uint8 (h, w), got {describe_array(labels)}")
    big_h, big_w = size
    h, w = labels.shape
    if (h, w) == (big_h, big_w):
        return labels
    nearest = cv2.resize(labels, (big_w, big_h), interpolation=cv2.INTER_NEAREST_EXACT)
    if rgb is None or rgb_small is None:
        return nearest
    if rgb.shape != (big_h, big_w, 3) or rgb_small.shape != (h, w, 3):
        raise InputError(f"rgb: expected ({big_h}, {big_w}, 3) and ({h}, {w}, 3) images, got "
                         f"{describe_array(rgb)} and {describe_array(rgb_small)}")
    kernel = np.ones((3, 3), np.uint8)
    edge_small = cv2.dilate(labels, kernel) != cv2.erode(labels, kernel)
    ys, xs = _boundary_pixels(edge_small, (big_h, big_w))
    if ys.size == 0:
        return nearest
    # Continuous cell coordinates of each boundary pixel (pixel-centre convention).
    cy = ((ys + 0.5) * (h / big_h) - 0.5).astype(np.float32)
    cx = ((xs + 0.5) * (w / big_w) - 0.5).astype(np.float32)
    iy, ix = np.rint(cy).astype(np.intp), np.rint(cx).astype(np.intp)
    # Flat 1-D planes and take(): several times faster than (N, 3) fancy indexing.
    flat = (ys * big_w + xs) * 3
    colour = [rgb.reshape(-1).take(flat + k).astype(np.float32) for k in range(3)]
    cells = [rgb_small[..., k].astype(np.float32).ravel() for k in range(3)]
    cell_labels = labels.ravel()
    num_labels = int(labels.max()) + 1
    n = ys.size
    votes = np.zeros(n * num_labels, np.float32)
    row_base = np.arange(n) * num_labels
    votes[row_base + nearest[ys, xs]] = 1e-30  # all colours far off: keep the nearest label
    inv_color = np.float32(-0.5 / sigma_color**2)
    inv_space = np.float32(-0.5 / SIGMA_CELLS**2)
    # Neighbour rows / columns, clamped at the border (np.clip is several times slower).
    rows_q = (np.maximum(iy - 1, 0), iy, np.minimum(iy + 1, h - 1))
    cols_q = (np.maximum(ix - 1, 0), ix, np.minimum(ix + 1, w - 1))
    space_x = [(qx - cx) ** 2 for qx in cols_q]
    for qy in rows_q:
        space_y = (qy - cy) ** 2
        row_start = qy * w
        for qx, sx in zip(cols_q, space_x):
            q = row_start + qx
            d = colour[0] - cells[0].take(q)
            log_w = d * d
            for k in (1, 2):
                d = colour[k] - cells[k].take(q)
                log_w += d * d
            log_w *= inv_color
            log_w += inv_space * (space_y + sx)
            np.maximum(log_w, np.float32(-80.0), out=log_w)  # exp stays a normal float32
            np.exp(log_w, out=log_w)
            votes[row_base + cell_labels.take(q)] += log_w
    out = nearest.copy()
    out[ys, xs] = votes.reshape(n, num_labels).argmax(axis=1).astype(np.uint8)
    return out


def _boundary_pixels(edge_small: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(ys, xs) intp: the input pixels whose nearest cell is marked in ``edge_small`` (h, w)
    bool, row-major. An integer factor per axis lists them from the cells (the full-size
    mask and its nonzero() were most of the stage); any other factor goes through the mask."""
    big_h, big_w = size
    h, w = edge_small.shape
    fy, fx = big_h // h, big_w // w
    if (fy * h, fx * w) != (big_h, big_w):
        edge = cv2.resize(edge_small.view(np.uint8), (big_w, big_h),
                          interpolation=cv2.INTER_NEAREST_EXACT).view(bool)
        return np.nonzero(edge)
    # Pixel (y, x) has nearest cell (y // fy, x // fx): a cell's pixels form an fy x fx block.
    edge_rows = np.repeat(edge_small, fy, axis=0)  # (big_h, w): rows at full size, cells across
    ys, cell_x = np.nonzero(edge_rows)
    ys = np.repeat(ys, fx)
    xs = (np.repeat(cell_x, fx) * fx) + np.tile(np.arange(fx), cell_x.size)
    return ys, xs
