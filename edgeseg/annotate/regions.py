"""Label images ↔ ordered polygons, losslessly.

Annotation tools edit polygons, and most of their formats have no holes. So a label image
becomes a list of ``Shape``s in drawing order: one polygon per connected region (its outer
boundary through the centres of its edge pixels), the largest first, each painted over the
ones before. A region inside another's hole is smaller than it, so it is painted later and
fills the hole back in (with ``inset`` the outline runs a quarter pixel outside the edge
pixels' centres, for tools that fill the pixels whose centres lie inside a polygon);
unlabelled pixels (``ignore_index``) inside a region are shapes of the pseudo-class
``UNLABELLED``. ``labels_to_shapes`` checks its answer by painting it
(``shapes_to_labels``, the one rasteriser every importer uses) and appends correction shapes
until the picture is exact, so masks → shapes → masks gives back the same image for any input.

Coordinates here: x right, y down, pixels; the pixel at column c, row r has its centre at
(c, r). Formats convert on the way out and in (``+0.5`` where a format's origin is the
top-left pixel's corner: CVAT, COCO, Label Studio).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from edgeseg.errors import InputError

UNLABELLED = "unlabelled"  # the pseudo-class of ignore pixels inside other regions
_SHIFT = 4  # cv2.fillPoly fractional bits: vertices to 1/16 px (edited polygons are not integral)
_MAX_CORRECTION_ROUNDS = 8


@dataclass(frozen=True)
class Shape:
    """One polygon of one class. label: a class name or ``UNLABELLED``; points: float64
    (N, 2) x, y pixel-centre coordinates (N ≥ 1; polygons with repeated vertices paint a
    dot or a line)."""

    label: str
    points: np.ndarray


def paint_shape(canvas: np.ndarray, points: np.ndarray, value: int) -> None:
    """Fill the polygon ``points`` (float (N, 2) pixel centres) with ``value``, in place.

    The polygon includes its boundary pixels (the inverse of tracing a region's edge pixels),
    vertices rounded to 1/16 px; parts outside the canvas are clipped."""
    vertices = np.round(np.asarray(points, np.float64) * (1 << _SHIFT)).astype(np.int32)
    cv2.fillPoly(canvas, [vertices.reshape(-1, 1, 2)], int(value), cv2.LINE_8, _SHIFT)


def shapes_to_labels(shapes: Sequence[Shape], size: tuple[int, int], value_of: Mapping[str, int],
                     ignore_index: int) -> np.ndarray:
    """uint8 (H, W) labels of ``size`` (H, W): ``ignore_index`` painted over by each shape in
    order with ``value_of[shape.label]`` (a ``KeyError`` for a name not in it: callers check)."""
    canvas = np.full(size, ignore_index, np.uint8)
    for shape in shapes:
        paint_shape(canvas, shape.points, value_of[shape.label])
    return canvas


def _outer_contours(mask: np.ndarray, inset: bool) -> list[np.ndarray]:
    """Outer boundaries (float (N, 2), pixel centres) of the 8-connected regions of a binary
    mask, islands in holes included (RETR_CCOMP's top level): through the centres of the edge
    pixels, or with ``inset`` a quarter pixel outside them (traced on the mask at twice the
    size, whose edge pixels' centres sit at ±0.25)."""
    image = mask.astype(np.uint8)
    if inset:
        image = cv2.resize(image, None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST)
    contours, hierarchy = cv2.findContours(image, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if hierarchy is None:
        return []
    found = [c.reshape(-1, 2).astype(np.float64) for c, h in zip(contours, hierarchy[0])
             if h[3] == -1]
    return [(c - 0.5) / 2.0 for c in found] if inset else found


def _polygon(contour: np.ndarray) -> np.ndarray:
    """float64 (N ≥ 3, 2) vertices: CVAT, LabelMe and Datumaro refuse polygons of fewer than
    three points, so a one-pixel region or a one-pixel-wide line repeats its vertices."""
    points = np.asarray(contour, np.float64)
    if len(points) == 1:
        return np.repeat(points, 3, axis=0)
    if len(points) == 2:
        return np.concatenate([points, points[:1]])
    return points


def _painted_area(points: np.ndarray, size: tuple[int, int]) -> int:
    canvas = np.zeros(size, np.uint8)
    paint_shape(canvas, points, 1)
    return int(np.count_nonzero(canvas))


def _region_shapes(labels: np.ndarray, where: np.ndarray, names: Mapping[int, str],
                   inset: bool) -> list[Shape]:
    """Shapes of the regions of every value inside ``where``, largest painted area first."""
    found = []
    for value in np.unique(labels[where]):
        for contour in _outer_contours(where & (labels == value), inset):
            points = _polygon(contour)
            found.append((_painted_area(points, labels.shape), Shape(names[int(value)], points)))
    found.sort(key=lambda item: -item[0])
    return [shape for _, shape in found]


def labels_to_shapes(labels: np.ndarray, class_names: Sequence[str],
                     ignore_index: int = 255, *, inset: bool = False) -> list[Shape]:
    """Ordered shapes whose ``shapes_to_labels`` is exactly ``labels``.

    labels: uint8 (H, W) class indices into ``class_names``, ``ignore_index`` = unlabelled.
    A value that is neither is an ``InputError``.
    inset: polygons a quarter pixel outside the edge pixels' centres instead of through
    them. Tools that fill the pixels whose centres lie inside a polygon (CVAT, Datumaro,
    pycocotools, Label Studio's converters) then paint exactly the region; tools that also
    draw the outline (LabelMe's PIL fill) want polygons through the centres (the default).
    """
    if not (isinstance(labels, np.ndarray) and labels.dtype == np.uint8 and labels.ndim == 2):
        raise InputError(f"labels: expected uint8 (H, W), got {getattr(labels, 'dtype', None)} "
                         f"{getattr(labels, 'shape', None)}")
    if UNLABELLED in class_names:
        raise InputError(f"classes: expected no class named {UNLABELLED!r} (it marks unlabelled "
                         "pixels in annotation files), got one")
    names = {i: n for i, n in enumerate(class_names)}
    names[ignore_index] = UNLABELLED
    bad = sorted(set(np.unique(labels).tolist()) - set(names))
    if bad:
        raise InputError(f"labels: expected values 0..{len(class_names) - 1} or {ignore_index}, "
                         f"got {bad}")
    value_of = {n: i for i, n in names.items()}
    # Unlabelled pixels need no shape where nothing is painted over them anyway.
    shapes = _region_shapes(labels, labels != ignore_index, names, inset)
    for _ in range(_MAX_CORRECTION_ROUNDS):
        wrong = shapes_to_labels(shapes, labels.shape, value_of, ignore_index) != labels
        if not wrong.any():
            return shapes
        shapes += _region_shapes(labels, wrong, names, inset)
    wrong = shapes_to_labels(shapes, labels.shape, value_of, ignore_index) != labels
    half = 0.25 if inset else 0.0
    for y, x in zip(*np.nonzero(wrong)):  # the last resort: one dot per pixel
        square = np.array([[-half, -half], [half, -half], [half, half], [-half, half]]) + [x, y]
        shapes.append(Shape(names[int(labels[y, x])], square))
    return shapes
