"""COCO (``annotations.json``): images, categories and one annotation per region.

Written: each region as a compressed RLE mask (pycocotools, the reference encoder: exact,
holes included; CVAT's "COCO 1.0" import and most COCO tools read it), ``iscrowd`` 0, with
``area`` and ``bbox`` from pycocotools. Read back: RLE (compressed or not) through
pycocotools, and polygons (``[[x, y, x, y, …], …]``, origin at the top-left pixel's corner)
through ``edgeseg.annotate.regions``; annotations are painted in file order.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from edgeseg.annotate.annotations import (
    LabelledImage,
    Layer,
    PrelabelImage,
    dump_json,
    frame_name,
    read_json,
)
from edgeseg.annotate.regions import Shape
from edgeseg.atomic import atomic_write_text
from edgeseg.errors import InputError

FILE_NAME = "annotations.json"
_PIXEL_ORIGIN = 0.5


def _mask_api() -> Any:
    try:
        import pycocotools.mask as mask_api
    except ImportError:
        raise InputError("--format coco: expected pycocotools (pip install 'edgeseg[annotate]'), "
                         "got none installed") from None
    return mask_api


def write_coco(out: Path, images: Sequence[PrelabelImage], class_names: Sequence[str],
               colours: Sequence[tuple[int, int, int]], ignore_index: int) -> list[Path]:
    """Write ``out/annotations.json``; returns the files written."""
    import cv2

    mask_api = _mask_api()
    categories = [{"id": i + 1, "name": n, "supercategory": "", "color": list(c)}
                  for i, (n, c) in enumerate(zip(class_names, colours))]
    image_entries, annotations = [], []
    for image_id, image in enumerate(images, start=1):
        h, w = image.labels.shape
        # file_name relative to the images folder, as COCO tools (and CVAT) expect.
        image_entries.append({"id": image_id, "file_name": PurePosixPath(image.image).name,
                              "width": w, "height": h})
        for value in range(len(class_names)):
            count, components = cv2.connectedComponents((image.labels == value).astype(np.uint8),
                                                        connectivity=8)
            for component in range(1, count):
                rle = mask_api.encode(np.asfortranarray(components == component, np.uint8))
                annotations.append({
                    "id": len(annotations) + 1, "image_id": image_id, "category_id": value + 1,
                    "segmentation": {"size": [h, w], "counts": rle["counts"].decode("ascii")},
                    "area": int(mask_api.area(rle)),
                    "bbox": [float(v) for v in mask_api.toBbox(rle)], "iscrowd": 0})
    data = {"info": {"description": "edgeseg prelabel"}, "licenses": [], "images": image_entries,
            "annotations": annotations, "categories": categories}
    return [atomic_write_text(out / FILE_NAME, dump_json(data))]


def _decode(segmentation: Any, size: tuple[int, int], where: str) -> Layer | list[np.ndarray]:
    """An annotation's segmentation: a bool mask (RLE) or polygons (lists of x, y)."""
    if isinstance(segmentation, dict):
        stated = segmentation.get("size")
        if not (isinstance(stated, list) and len(stated) == 2) or \
                (int(stated[0]), int(stated[1])) != size:
            raise InputError(f"{where}: expected an RLE mask of the image's size {size[1]}x"
                             f"{size[0]}, got size {stated!r}")
        mask_api = _mask_api()
        counts = segmentation.get("counts")
        try:
            if isinstance(counts, list):
                rle = mask_api.frPyObjects({"size": list(size), "counts": counts}, *size)
            else:
                rle = {"size": list(size), "counts": str(counts).encode("ascii")}
            with warnings.catch_warnings():  # pycocotools 2.0.11 on numpy 2: np.array(copy=False)
                warnings.simplefilter("ignore", DeprecationWarning)
                return mask_api.decode(rle).astype(bool)
        except (TypeError, ValueError, UnicodeEncodeError) as err:
            raise InputError(f"{where}: expected RLE counts, got {err}") from None
    if isinstance(segmentation, list):
        rings = []
        for ring in segmentation:
            try:
                points = np.array(ring, np.float64).reshape(-1, 2)
            except (TypeError, ValueError):
                raise InputError(f"{where}: expected polygons [[x, y, x, y, …]], got "
                                 f"{ring!r:.60}") from None
            if not len(points) or not np.isfinite(points).all():
                raise InputError(f"{where}: expected finite polygon coordinates, got none or NaN")
            rings.append(points - _PIXEL_ORIGIN)
        return rings
    raise InputError(f"{where}: expected an RLE object or a list of polygons, got "
                     f"{type(segmentation).__name__}")


def read_coco(path: Path) -> list[LabelledImage]:
    """The images of a COCO JSON file (or of ``annotations.json`` in a folder)."""
    path = path / FILE_NAME if path.is_dir() else path
    data = read_json(path)
    if not isinstance(data, dict) or not all(isinstance(data.get(k), list)
                                             for k in ("images", "annotations", "categories")):
        raise InputError(f"{path}: expected a COCO file (images, annotations, categories lists), "
                         f"got {sorted(data) if isinstance(data, dict) else type(data).__name__}")
    try:
        names = {int(c["id"]): str(c["name"]) for c in data["categories"]}
        images = {int(i["id"]): (str(i["file_name"]), (int(i["height"]), int(i["width"])))
                  for i in data["images"]}
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(f"{path}: expected categories with id and name and images with id, "
                         f"file_name, width, height, got {type(err).__name__}: {err}") from None
    layers: dict[int, list[Layer]] = {image_id: [] for image_id in images}
    for i, ann in enumerate(data["annotations"]):
        where = f"{path}: annotations[{i}]"
        if not isinstance(ann, dict) or ann.get("image_id") not in images:
            raise InputError(f"{where}: expected an image_id of an image in the file, got "
                             f"{ann.get('image_id') if isinstance(ann, dict) else ann!r}")
        if ann.get("category_id") not in names:
            raise InputError(f"{where}: expected a category_id of the file's categories "
                             f"{sorted(names)}, got {ann.get('category_id')!r}")
        label = names[ann["category_id"]]
        decoded = _decode(ann.get("segmentation"), images[ann["image_id"]][1], where)
        if isinstance(decoded, np.ndarray):
            layers[ann["image_id"]].append(Layer(label, mask=decoded))
        else:
            layers[ann["image_id"]] += [Layer(label, Shape(label, ring)) for ring in decoded]
    return [LabelledImage(frame_name(file_name), str(path), size, tuple(layers[image_id]))
            for image_id, (file_name, size) in images.items()]
