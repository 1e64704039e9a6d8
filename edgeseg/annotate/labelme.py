"""LabelMe: one JSON per image, beside it (``images/000003.json`` for ``images/000003.png``),
so ``labelme images/`` opens the pre-labels for editing and saves them in place.

Written: a ``polygon`` shape per region, in drawing order, points in LabelMe's pixel
coordinates (pixel centres at integers, as its ``shape_to_mask`` draws them). Read back:
``polygon`` and ``rectangle`` shapes in file order; ``imageHeight``/``imageWidth`` give the size.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path, PurePosixPath

import numpy as np

from edgeseg.annotate.annotations import (
    LabelledImage,
    Layer,
    PrelabelImage,
    dump_json,
    frame_name,
    read_json,
    rounded,
)
from edgeseg.annotate.regions import Shape, labels_to_shapes
from edgeseg.atomic import atomic_write_text
from edgeseg.errors import InputError

LABELME_VERSION = "5.4.1"  # the file layout written (LabelMe ≥ 4 reads it)


def write_labelme(out: Path, images: Sequence[PrelabelImage], class_names: Sequence[str],
                  colours: Sequence[tuple[int, int, int]], ignore_index: int) -> list[Path]:
    """One ``<image stem>.json`` beside each image; returns the files written."""
    written = []
    for image in images:
        h, w = image.labels.shape
        relative = PurePosixPath(image.image)
        shapes = [{"label": s.label, "points": [[rounded(x), rounded(y)] for x, y in s.points],
                   "group_id": None, "description": "", "shape_type": "polygon", "flags": {}}
                  for s in labels_to_shapes(image.labels, class_names, ignore_index)]
        data = {"version": LABELME_VERSION, "flags": {}, "shapes": shapes,
                "imagePath": relative.name, "imageData": None, "imageHeight": h, "imageWidth": w}
        written.append(atomic_write_text(out / relative.with_suffix(".json"), dump_json(data)))
    return written


def _read_one(path: Path) -> LabelledImage:
    data = read_json(path)
    if not isinstance(data, dict) or not isinstance(data.get("shapes"), list):
        raise InputError(f"{path}: expected a LabelMe file (an object with shapes: [...]), got "
                         f"{type(data).__name__}")
    try:
        size = (int(data["imageHeight"]), int(data["imageWidth"]))
    except (KeyError, TypeError, ValueError):
        raise InputError(f"{path}: expected imageHeight and imageWidth, got "
                         f"{data.get('imageHeight')!r}, {data.get('imageWidth')!r}") from None
    layers = []
    for i, shape in enumerate(data["shapes"]):
        where = f"{path}: shapes[{i}]"
        if not isinstance(shape, dict) or not isinstance(shape.get("label"), str):
            raise InputError(f"{where}: expected an object with a label, got {shape!r:.80}")
        kind = shape.get("shape_type") or "polygon"
        try:
            points = np.array(shape.get("points"), np.float64).reshape(-1, 2)
        except (TypeError, ValueError):
            raise InputError(f"{where}: expected points [[x, y], …], got "
                             f"{shape.get('points')!r:.80}") from None
        if not len(points) or not np.isfinite(points).all():
            raise InputError(f"{where}: expected finite points [[x, y], …], got none or NaN")
        if kind == "rectangle" and len(points) == 2:
            (x0, y0), (x1, y1) = np.sort(points, axis=0)
            points = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        elif kind != "polygon":
            raise InputError(f"{where}: expected a polygon or rectangle shape, got {kind!r}")
        layers.append(Layer(shape["label"], Shape(shape["label"], points)))
    name = frame_name(str(data.get("imagePath") or path.stem))
    return LabelledImage(name, str(path), size, tuple(layers))


def read_labelme(path: Path) -> list[LabelledImage]:
    """The images of a LabelMe JSON file, or of every ``*.json`` under a folder."""
    if path.is_dir():
        files = sorted(p for p in path.rglob("*.json") if not p.name.startswith("."))
        if not files:
            raise InputError(f"{path}: expected LabelMe JSON files, got none")
        return [_read_one(p) for p in files]
    return [_read_one(path)]
