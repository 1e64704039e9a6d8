"""CVAT for images 1.1 (``annotations.xml``): CVAT's native export, uploadable as annotations
to a task made of the same images ("Upload annotations" → "CVAT 1.1").

Written: one ``<polygon>`` per region with its class as ``label`` and its drawing order as
``z_order``; points ``x,y;…`` with CVAT's origin at the top-left pixel's corner (pixel
centres at +0.5). Read back: ``<polygon>``, ``<box>`` and ``<mask>`` (CVAT's brush masks,
RLE in their bounding box) in ``z_order``, file order within one level.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path, PurePosixPath

import numpy as np

from edgeseg.annotate.annotations import (
    LabelledImage,
    Layer,
    PrelabelImage,
    frame_name,
    hex_colour,
    rounded,
)
from edgeseg.annotate.regions import UNLABELLED, Shape, labels_to_shapes
from edgeseg.atomic import atomic_write_bytes
from edgeseg.config.loader import read_utf8
from edgeseg.errors import InputError

FILE_NAME = "annotations.xml"
_PIXEL_ORIGIN = 0.5  # CVAT's (0, 0) is the top-left corner of the image


def write_cvat(out: Path, images: Sequence[PrelabelImage], class_names: Sequence[str],
               colours: Sequence[tuple[int, int, int]], ignore_index: int) -> list[Path]:
    """Write ``out/annotations.xml``; returns the files written."""
    root = ET.Element("annotations")
    ET.SubElement(root, "version").text = "1.1"
    task = ET.SubElement(ET.SubElement(root, "meta"), "task")
    ET.SubElement(task, "name").text = "edgeseg prelabel"
    ET.SubElement(task, "size").text = str(len(images))
    labels = ET.SubElement(task, "labels")
    for name, colour in [*zip(class_names, colours), (UNLABELLED, (255, 255, 255))]:
        label = ET.SubElement(labels, "label")
        ET.SubElement(label, "name").text = name
        ET.SubElement(label, "color").text = hex_colour(colour)
        ET.SubElement(label, "type").text = "polygon"
        ET.SubElement(label, "attributes")
    for index, image in enumerate(images):
        h, w = image.labels.shape
        # The task's image names: a task made from images/* knows them by file name.
        node = ET.SubElement(root, "image", id=str(index), name=PurePosixPath(image.image).name,
                             width=str(w), height=str(h))
        for z, shape in enumerate(labels_to_shapes(image.labels, class_names, ignore_index, inset=True)):
            points = ";".join(f"{rounded(x + _PIXEL_ORIGIN)},{rounded(y + _PIXEL_ORIGIN)}"
                              for x, y in shape.points)
            ET.SubElement(node, "polygon", label=shape.label, source="auto", occluded="0",
                          points=points, z_order=str(z))
    ET.indent(root)
    text = ET.tostring(root, encoding="utf-8", xml_declaration=True) + b"\n"
    return [atomic_write_bytes(out / FILE_NAME, text)]


def _points(text: str, where: str) -> np.ndarray:
    try:
        pairs = [tuple(float(v) for v in p.split(",")) for p in text.strip().split(";") if p]
        points = np.array(pairs, np.float64).reshape(-1, 2)
    except ValueError:
        raise InputError(f"{where}: expected points 'x,y;x,y;…', got {text[:60]!r}") from None
    if not len(points) or not np.isfinite(points).all():
        raise InputError(f"{where}: expected finite points 'x,y;x,y;…', got {text[:60]!r}")
    return points - _PIXEL_ORIGIN


def _mask(node: ET.Element, size: tuple[int, int], where: str) -> np.ndarray:
    """A CVAT brush mask: run lengths (background first) over its box, row by row."""
    try:
        counts = [int(v) for v in node.get("rle", "").split(",") if v.strip()]
        left, top = int(node.get("left", "")), int(node.get("top", ""))
        width, height = int(node.get("width", "")), int(node.get("height", ""))
    except ValueError:
        raise InputError(f"{where}: expected a mask with rle, left, top, width, height, got "
                         f"{dict(node.attrib)}") from None
    if sum(counts) != width * height or min(counts, default=0) < 0:
        raise InputError(f"{where}: expected run lengths summing to {width}x{height}, got "
                         f"{sum(counts)}")
    box = np.repeat(np.arange(len(counts)) % 2 == 1, counts).reshape(height, width)
    mask = np.zeros(size, bool)
    if top < 0 or left < 0 or top + height > size[0] or left + width > size[1]:
        raise InputError(f"{where}: expected a mask inside the {size[1]}x{size[0]} image, got "
                         f"box {left},{top} {width}x{height}")
    mask[top:top + height, left:left + width] = box
    return mask


def read_cvat(path: Path) -> list[LabelledImage]:
    """The images of a CVAT for images 1.1 XML file (or of ``annotations.xml`` in a folder)."""
    path = path / FILE_NAME if path.is_dir() else path
    if not path.is_file():
        raise InputError(f"{path}: expected a CVAT for images 1.1 XML file, got none")
    try:
        root = ET.fromstring(read_utf8(path, InputError))
    except ET.ParseError as err:
        raise InputError(f"{path}: expected valid XML (CVAT for images 1.1), got {err}") from None
    if root.tag != "annotations":
        raise InputError(f"{path}: expected a CVAT for images 1.1 file (<annotations>), got "
                         f"<{root.tag}>")
    found = []
    for node in root.iter("image"):
        name = node.get("name")
        try:
            size = (int(node.get("height", "")), int(node.get("width", "")))
        except ValueError:
            raise InputError(f"{path}: <image name={name!r}>: expected width and height, got "
                             f"{dict(node.attrib)}") from None
        where = f"{path}: image {name}"
        layers: list[tuple[int, int, Layer]] = []
        for order, shape in enumerate(node):
            label = shape.get("label")
            if shape.tag not in ("polygon", "box", "mask") or label is None:
                if shape.tag in ("polygon", "box", "mask"):
                    raise InputError(f"{where}: expected a label on every {shape.tag}, got none")
                continue  # tags, points, polylines carry no area
            z = int(shape.get("z_order", "0") or 0)
            if shape.tag == "polygon":
                layer = Layer(label, Shape(label, _points(shape.get("points", ""), where)))
            elif shape.tag == "box":
                try:
                    x0, y0, x1, y1 = (float(shape.get(k, "")) for k in ("xtl", "ytl", "xbr", "ybr"))
                except ValueError:
                    raise InputError(f"{where}: expected a box with xtl, ytl, xbr, ybr, got "
                                     f"{dict(shape.attrib)}") from None
                # The pixels whose centres lie inside the box, as a polygon through them.
                cx0, cy0 = np.ceil(x0 - _PIXEL_ORIGIN), np.ceil(y0 - _PIXEL_ORIGIN)
                cx1, cy1 = np.floor(x1 - _PIXEL_ORIGIN), np.floor(y1 - _PIXEL_ORIGIN)
                corners = np.array([[cx0, cy0], [cx1, cy0], [cx1, cy1], [cx0, cy1]], np.float64)
                layer = Layer(label, Shape(label, corners))
            else:
                layer = Layer(label, mask=_mask(shape, size, where))
            layers.append((z, order, layer))
        found.append(LabelledImage(frame_name(name or ""), str(path), size,
                                   tuple(layer for _, _, layer in sorted(layers, key=lambda t: t[:2]))))
    return found
