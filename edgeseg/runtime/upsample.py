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
cell) so that each operation runs over long contiguous lines of cells. A cell's labels are
visited in ascending order: a running total adds each label's weights and the label's vote
is the total's increase (the prefix sums of a sort by label, without the sort), a running
compare keeps the winner. Most boundary cells hold two labels, so after two labels only the
few cells with a third go on. Any other factor takes the same path with one pixel per group.
"""

from __future__ import annotations

import cv2
import numpy as np

from edgeseg.errors import InputError, describe_array
from edgeseg.runtime.workspace import Workspace

SIGMA_CELLS = 1.0  # spatial σ in cells (measured: 1.0 beat 0.6 and 0.4 on mIU)
_NEAREST_BONUS = np.float32(1e-30)  # all colours far off: the nearest label wins
_LOG_WEIGHT_FLOOR = np.float32(-80.0)  # exp() stays a normal float32
_NO_LABEL = 256  # above every uint8 label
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
    if (rgb.shape != (big_h, big_w, 3) or rgb_small.shape != (h, w, 3)
            or rgb.dtype != np.uint8 or rgb_small.dtype != np.uint8):
        raise InputError(f"rgb: expected uint8 ({big_h}, {big_w}, 3) and ({h}, {w}, 3) images, got "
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
    # continuous cell coordinates (pixel-centre convention) and the vote centre
    cy = ((ys + 0.5) * (h / big_h) - 0.5).astype(np.float32).T  # (fy, G)
    cx = ((xs + 0.5) * (w / big_w) - 0.5).astype(np.float32).T  # (fx, G)
    iy, ix = np.rint(cy[0]).astype(np.intp), np.rint(cx[0]).astype(np.intp)
    # (3, G) neighbour rows / columns, clamped at the border; neighbour n = 3·row + column
    rows_q = np.stack([np.maximum(iy - 1, 0), iy, np.minimum(iy + 1, h - 1)])
    cols_q = np.stack([np.maximum(ix - 1, 0), ix, np.minimum(ix + 1, w - 1)])
    neighbours = (rows_q[:, None, :] * w + cols_q[None]).reshape(9, g)
    neighbour_labels = labels.ravel()[neighbours]  # (9, G)
    weights = _weights(rgb, rgb_small, at, neighbours, rows_q, cols_q, cy, cx, sigma_color)
    winners = _vote_runs(weights.reshape(9, fy * fx, g), neighbour_labels, nearest_labels)
    return winners.reshape(fy, fx, g)


def _weights(rgb: np.ndarray, rgb_small: np.ndarray, at: np.ndarray, neighbours: np.ndarray,
             rows_q: np.ndarray, cols_q: np.ndarray, cy: np.ndarray, cx: np.ndarray,
             sigma_color: float) -> np.ndarray:
    """(9, fy, fx, G) float32 joint-bilateral weights exp(max(−d_s²/2σ_s² − d_c²/2σ_c², −80))
    of the 9 neighbours (n = 3·row + column) for every pixel of every group."""
    fy, fx, g = at.shape
    ws = _WORKSPACE
    inv_space = -0.5 / SIGMA_CELLS**2
    space_y = (inv_space * (rows_q[:, None, :] - cy[None]) ** 2).astype(np.float32)  # (3, fy, G)
    space_x = (inv_space * (cols_q[:, None, :] - cx[None]) ** 2).astype(np.float32)  # (3, fx, G)
    log_w = ws.array("log_weight", (9, fy, fx, g))
    np.add(space_y[:, None, :, None], space_x[None, :, None], out=log_w.reshape(3, 3, fy, fx, g))
    distance = ws.array("distance", (9, fy, fx, g))
    diff = ws.array("difference", (9, fy, fx, g))
    colour = ws.array("colour", (fy, fx, g))
    # The pixels' colours in one gather of 32-bit RGBA words (a third of the time of three
    # byte gathers, measured); the cells' from contiguous planes.
    words = ws.array("rgba", rgb.shape[:2] + (4,), np.uint8)
    cv2.cvtColor(rgb, cv2.COLOR_RGB2RGBA, dst=words)
    pixels = ws.array("pixels", (fy, fx, g), np.uint32)
    np.take(words.view(np.uint32).reshape(-1), at, out=pixels)
    pixel_bytes = pixels.view(np.uint8).reshape(fy, fx, g, 4)
    planes = cv2.split(rgb_small)
    # squares and sums by OpenCV on (9·fy·fx, G) views: the same float32 products and sums as
    # numpy's, about 4 % of the stage faster (measured)
    distance_2d, diff_2d = distance.reshape(-1, g), diff.reshape(-1, g)
    for k in range(3):
        np.copyto(colour, pixel_bytes[..., k])
        cell_colour = planes[k].ravel()[neighbours].astype(np.float32)  # (9, G)
        np.subtract(colour[None], cell_colour[:, None, None], out=diff if k else distance)
        if k:
            cv2.multiply(diff_2d, diff_2d, dst=diff_2d)
            cv2.add(distance_2d, diff_2d, dst=distance_2d)
        else:
            cv2.multiply(distance_2d, distance_2d, dst=distance_2d)
    distance *= np.float32(-0.5 / sigma_color**2)
    log_w += distance
    flat = log_w.reshape(9, -1)
    cv2.max(flat, float(_LOG_WEIGHT_FLOOR), dst=flat)  # np.maximum: 8x the time (measured)
    cv2.exp(flat, flat)
    return log_w


def _vote_runs(weights: np.ndarray, neighbour_labels: np.ndarray,
               nearest_labels: np.ndarray) -> np.ndarray:
    """The winners of the vote: weights (9, P, G) float32 of the 9 neighbours for the P pixels
    of each of G groups, neighbour_labels (9, G) uint8, nearest_labels (G,) → uint8 (P, G), a
    workspace view.

    The labels of a group are taken in ascending order ("runs"). A running total adds each
    run's weights in neighbour order and the run's vote is the total's increase: the prefix
    sums over the neighbours sorted by (label, neighbour), bit for bit, without the sort (the
    other neighbours add an exact 0). Most boundary cells hold two labels, so after two runs
    only the few groups with a third label go on, as copies of their columns."""
    ws = _WORKSPACE
    _, pixels, g = weights.shape
    labels = neighbour_labels.astype(np.int16)
    run_label = labels.min(axis=0)  # (G,) the first run
    term = ws.array("term", weights.shape)
    upto = _run_total(weights, labels == run_label, None, term, ws.array("upto", (pixels, g)))
    best = ws.array("best", (pixels, g))
    np.add(upto, _NEAREST_BONUS * (run_label == nearest_labels), out=best)
    winners = ws.array("winners", (pixels, g), np.uint8)
    np.copyto(winners, run_label.astype(np.uint8))
    out_winners = winners  # every group; ``winners`` becomes a copy of the columns ``live``
    live = np.arange(g)
    vote = ws.array("vote", (pixels, g))
    spare = ws.array("previous", (pixels, g))
    above = _next_label(labels, run_label)
    while True:
        keep = np.flatnonzero(above < _NO_LABEL)
        if keep.size == 0:
            break
        if keep.size < above.size:  # groups without a further label are decided
            if winners is not out_winners:
                out_winners[:, live] = winners
            live = live[keep]
            weights, labels, nearest_labels = weights[:, :, keep], labels[:, keep], nearest_labels[keep]
            upto, best, winners, above = upto[:, keep], best[:, keep], winners[:, keep], above[keep]
            term, vote, spare = np.empty_like(weights), np.empty_like(upto), np.empty_like(upto)
        run_label = above
        previous = upto
        upto = _run_total(weights, labels == run_label, previous, term, spare)
        spare = previous
        np.subtract(upto, previous, out=vote)
        vote += _NEAREST_BONUS * (run_label == nearest_labels)
        better = vote > best  # strict: ties go to the lower label, as argmax's do
        above = _next_label(labels, run_label)
        # Masked copies (np.copyto where=) took 30x the time of these two equivalents: best
        # becomes vote where vote > best, i.e. their maximum; and since runs ascend, every
        # winner so far is below run_label, so max(winners, better·run_label) sets it exactly
        # where better.
        if (above < _NO_LABEL).any():  # the best vote is read again only by a further run
            np.maximum(best, vote, out=best)
        np.maximum(winners, better * run_label.astype(np.uint8), out=winners)
    if winners is not out_winners:
        out_winners[:, live] = winners
    return out_winners


def _next_label(labels: np.ndarray, run_label: np.ndarray) -> np.ndarray:
    """(G,) int16: the smallest of a group's labels (9, G) above run_label, else _NO_LABEL."""
    return np.where(labels > run_label, labels, _NO_LABEL).min(axis=0)


def _run_total(weights: np.ndarray, in_run: np.ndarray, start: np.ndarray | None,
               term: np.ndarray, out: np.ndarray) -> np.ndarray:
    """out (P, G) = start + the weights (9, P, G) of the neighbours with in_run (9, G), added
    one neighbour after the other (start None: from the first); term: (9, P, G) scratch."""
    # a float32 mask: numpy's float32 x bool multiply casts through a buffer (measured slower)
    np.multiply(weights, in_run.astype(np.float32)[:, None], out=term)
    if start is None:
        np.copyto(out, term[0])
    else:
        np.add(start, term[0], out=out)
    for n in range(1, 9):
        out += term[n]
    return out
