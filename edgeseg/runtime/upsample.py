"""The upsample stage: labels at the model's scale → labels at the input size, colour-guided.

Away from label boundaries every input pixel takes its cell's label (nearest). At the
boundaries (cells whose 3x3 neighbourhood holds more than one label) each input pixel votes
among the labels of the 3x3 neighbouring cells with joint-bilateral weights (Kopf et al.
2007): a spatial Gaussian in cell units times a colour Gaussian between the pixel's colour
and the cell's (area-averaged) colour, so an edge that falls inside a cell follows the image.
Only boundary pixels pay for the vote (about a tenth of a 960x540 frame): everywhere else the
vote has one label to choose from and nearest is its answer.

How it is fast: with an integer factor per axis (320x180 → 960x540: 3) the pixels of a
boundary cell form an fy x fx block that shares the cell's 3x3 neighbourhood, so the vote is
organised by cell ("group"): neighbour labels, colours and indices are looked up once per
cell, not per pixel, and every array is laid out (neighbour, sub-pixel row, sub-pixel column,
cell) so that each operation runs over long contiguous lines of cells. Within a cell the
neighbours are sorted by label, which makes each label's weights one run: a cumulative sum
over the neighbours and one difference per run give every label's vote, and a running compare
the winner. Any other factor takes the same path with one pixel per group.
"""

from __future__ import annotations

import cv2
import numpy as np

from edgeseg.errors import InputError, describe_array
from edgeseg.runtime.workspace import Workspace

SIGMA_CELLS = 1.0  # spatial σ in cells (measured: 1.0 beat 0.6 and 0.4 on mIU)
_NEAREST_BONUS = np.float32(1e-30)  # all colours far off: the nearest label wins
_LOG_WEIGHT_FLOOR = np.float32(-80.0)  # exp() stays a normal float32
_WORKSPACE = Workspace()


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
    fy, fx = big_h // h, big_w // w
    if (fy * h, fx * w) == (big_h, big_w):
        # integer factors: a group is a boundary cell and its fy x fx pixels, whose nearest
        # cell and vote centre are both that cell
        cells = np.flatnonzero(edge_small)
        if cells.size == 0:
            return nearest
        iy, ix = np.divmod(cells, w)
        ys = iy[:, None] * fy + np.arange(fy)
        xs = ix[:, None] * fx + np.arange(fx)
        at = _WORKSPACE.array("pixel_index", (fy, fx, cells.size), np.intp)
        np.add((ys.T * big_w)[:, None, :], xs.T[None], out=at)  # flat pixel indices
        nearest.reshape(-1)[at] = _vote(labels, rgb_small, rgb, at, ys, xs, labels.ravel()[cells],
                                        sigma_color)
        return nearest
    edge = cv2.resize(edge_small.view(np.uint8), (big_w, big_h),
                      interpolation=cv2.INTER_NEAREST_EXACT).view(bool)
    ys, xs = np.nonzero(edge)
    if ys.size == 0:
        return nearest
    at = (ys * big_w + xs)[None, None]
    nearest[ys, xs] = _vote(labels, rgb_small, rgb, at, ys[:, None], xs[:, None], nearest[ys, xs],
                            sigma_color)[0, 0]
    return nearest


def _vote(labels: np.ndarray, rgb_small: np.ndarray, rgb: np.ndarray, at: np.ndarray,
          ys: np.ndarray, xs: np.ndarray, nearest_labels: np.ndarray,
          sigma_color: float) -> np.ndarray:
    """The joint-bilateral vote of G groups of fy x fx pixels that share a vote centre.

    at: intp (fy, fx, G) the pixels' flat indices in rgb (H, W, 3); ys (G, fy) / xs (G, fx)
    their rows and columns; nearest_labels (G,) uint8 the label their nearest cell gives them
    (it wins when every colour is far off). Returns uint8 (fy, fx, G) labels, a workspace view.
    """
    h, w = labels.shape
    big_h, big_w = rgb.shape[:2]
    fy, fx, g = at.shape
    ws = _WORKSPACE
    # continuous cell coordinates (pixel-centre convention) and the vote centre
    cy = ((ys + 0.5) * (h / big_h) - 0.5).astype(np.float32).T  # (fy, G)
    cx = ((xs + 0.5) * (w / big_w) - 0.5).astype(np.float32).T  # (fx, G)
    iy, ix = np.rint(cy[0]).astype(np.intp), np.rint(cx[0]).astype(np.intp)
    # (3, G) neighbour rows / columns, clamped at the border
    rows_q = np.stack([np.maximum(iy - 1, 0), iy, np.minimum(iy + 1, h - 1)])
    cols_q = np.stack([np.maximum(ix - 1, 0), ix, np.minimum(ix + 1, w - 1)])
    # The 9 neighbours sorted by label within each group (one integer sort of label·16 +
    # neighbour): each label's weights become one run. Arrays have the groups last (numpy is
    # slow on short inner axes); (G, 9) only for the sort.
    neighbours = (rows_q[:, None, :] * w + cols_q[None]).reshape(9, g)
    key = labels.ravel()[neighbours].astype(np.int16) * 16
    key += np.arange(9, dtype=np.int16)[:, None]
    key = np.sort(key.T, axis=1).T  # (9, G), ascending per group
    slot = (key & 15).astype(np.intp)  # row-major index in the 3x3 neighbourhood
    neighbour_labels = key >> 4
    neighbours = neighbours[slot, np.arange(g)]
    inv_space = -0.5 / SIGMA_CELLS**2
    space_y = (inv_space * (rows_q[:, None, :] - cy[None]) ** 2).astype(np.float32)  # (3, fy, G)
    space_x = (inv_space * (cols_q[:, None, :] - cx[None]) ** 2).astype(np.float32)
    log_w = ws.array("log_weight", (9, fy, fx, g))
    plane_y = np.arange(fy)[:, None] * g + np.arange(g)  # (fy, G) positions in a (fy, G) plane
    plane_x = np.arange(fx)[:, None] * g + np.arange(g)
    # the spatial term of each (sorted) neighbour: its row and column terms gathered for all
    # nine at once, then one broadcast sum (a loop over the neighbours was 1.07x slower)
    along_y = space_y.reshape(-1).take((slot // 3)[:, None] * (fy * g) + plane_y)  # (9, fy, G)
    along_x = space_x.reshape(-1).take((slot % 3)[:, None] * (fx * g) + plane_x)  # (9, fx, G)
    np.add(along_y[:, :, None], along_x[:, None], out=log_w)
    distance = ws.array("distance", (9, fy, fx, g))
    diff = ws.array("difference", (9, fy, fx, g))
    colour = ws.array("colour", (fy, fx, g))
    channel = ws.array("channel", (fy, fx, g), np.uint8)
    flat_rgb = rgb.reshape(-1)
    for k in range(3):
        np.take(flat_rgb, at * 3 + k, out=channel)
        np.copyto(colour, channel)
        cell_colour = rgb_small[..., k].ravel().astype(np.float32)[neighbours]  # (9, G)
        np.subtract(colour[None], cell_colour[:, None, None], out=diff if k else distance)
        if k:
            np.multiply(diff, diff, out=diff)
            distance += diff
        else:
            np.multiply(distance, distance, out=distance)
    distance *= np.float32(-0.5 / sigma_color**2)
    log_w += distance
    flat = log_w.reshape(9, -1)
    np.maximum(flat, _LOG_WEIGHT_FLOOR, out=flat)
    cv2.exp(flat, flat)
    for n in range(1, 9):  # prefix sums over the neighbours (np.cumsum on axis 0 is 20x slower)
        flat[n] += flat[n - 1]
    # the runs: their last neighbour, per group, padded with the last neighbour (empty runs)
    run_end = np.ones((9, g), bool)
    run_end[:-1] = neighbour_labels[1:] != neighbour_labels[:-1]
    rank = np.zeros((9, g), np.intp)
    for n in range(1, 9):
        np.add(rank[n - 1], run_end[n - 1], out=rank[n])
    runs = int(rank[-1].max()) + 1
    ends = np.full((runs, g), 8, np.intp)
    row, group = np.nonzero(run_end)
    ends[rank[row, group], group] = row
    # vote of run k = prefix at its end − prefix at the previous run's end
    stride = fy * fx * g
    index = ws.array("vote_index", (fy * fx, g), np.intp)
    columns = ws.array("columns", (fy * fx, g), np.intp)
    columns.reshape(-1)[:] = np.arange(stride)
    groups = np.arange(g)
    previous = ws.array("previous", (fy * fx, g))
    upto = ws.array("upto", (fy * fx, g))
    best = ws.array("best", (fy * fx, g))
    vote = ws.array("vote", (fy * fx, g))
    winners = ws.array("winners", (fy * fx, g), np.uint8)
    for k in range(runs):
        np.add(ends[k] * stride, columns, out=index)
        np.take(flat.reshape(-1), index, out=upto)
        run_label = neighbour_labels[ends[k], groups]
        bonus = _NEAREST_BONUS * (run_label == nearest_labels)  # (G,)
        if k == 0:
            np.add(upto, bonus, out=best)
            winners[:] = run_label.astype(np.uint8)
        else:
            np.subtract(upto, previous, out=vote)
            vote += bonus
            better = vote > best  # strict: ties go to the lower label, as argmax's do
            np.copyto(best, vote, where=better)
            np.copyto(winners, run_label.astype(np.uint8), where=better)
        previous, upto = upto, previous
    return winners.reshape(fy, fx, g)
