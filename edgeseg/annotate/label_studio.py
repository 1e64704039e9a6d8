"""Label Studio: ``tasks.json`` with the pre-labels as predictions, the labelling config
``label_config.xml``, and the reader of Label Studio's JSON export.

Written: one task per image, ``data.image`` = ``image_url_prefix`` + the image's path in
the export folder (default ``/data/local-files/?d=``: Label Studio's local-file serving with
``LABEL_STUDIO_LOCAL_FILES_DOCUMENT_ROOT`` = the export folder), ``data.frame`` = the frame
name, and one prediction of ``polygonlabels`` regions in drawing order. Label Studio stores
points in percent of the image size (origin at the top-left pixel's corner). Read back: per
task the last annotation that was not cancelled (``polygonlabels`` and ``rectanglelabels``);
a task with predictions only is unlabelled.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from edgeseg.annotate.annotations import (
    LabelledImage,
    Layer,
    PrelabelImage,
    dump_json,
    frame_name,
    hex_colour,
    read_json,
)
from edgeseg.annotate.regions import UNLABELLED, Shape, labels_to_shapes
from edgeseg.atomic import atomic_write_text
from edgeseg.errors import InputError

TASKS_FILE, CONFIG_FILE = "tasks.json", "label_config.xml"
DEFAULT_IMAGE_URL_PREFIX = "/data/local-files/?d="
FROM_NAME, TO_NAME = "label", "image"
_PIXEL_ORIGIN = 0.5
_UPLOAD_PREFIX = re.compile(r"^[0-9a-f]{8}-")  # Label Studio renames uploaded files so


def label_config(class_names: Sequence[str], colours: Sequence[tuple[int, int, int]]) -> str:
    """The labelling interface: polygons of the classes (and ``unlabelled``) on the image."""
    labels = "\n".join(f"    <Label value={quoteattr(n)} background={quoteattr(hex_colour(c))}/>"
                       for n, c in [*zip(class_names, colours), (UNLABELLED, (255, 255, 255))])
    return (f'<View>\n  <Image name="{TO_NAME}" value="$image" zoom="true"/>\n'
            f'  <PolygonLabels name="{FROM_NAME}" toName="{TO_NAME}" strokeWidth="1" '
            f'opacity="0.5">\n{labels}\n  </PolygonLabels>\n</View>\n')


def prediction_result(labels: np.ndarray, class_names: Sequence[str],
                      ignore_index: int) -> list[dict[str, Any]]:
    """A Label Studio ``result`` list: one ``polygonlabels`` region per shape, in order."""
    h, w = labels.shape
    result = []
    for i, shape in enumerate(labels_to_shapes(labels, class_names, ignore_index, inset=True)):
        points = [[(x + _PIXEL_ORIGIN) * 100.0 / w, (y + _PIXEL_ORIGIN) * 100.0 / h]
                  for x, y in shape.points]
        result.append({"id": f"r{i}", "from_name": FROM_NAME, "to_name": TO_NAME,
                       "type": "polygonlabels", "original_width": w, "original_height": h,
                       "image_rotation": 0,
                       "value": {"points": points, "polygonlabels": [shape.label], "closed": True}})
    return result


def write_label_studio(out: Path, images: Sequence[PrelabelImage], class_names: Sequence[str],
                       colours: Sequence[tuple[int, int, int]], ignore_index: int, *,
                       image_url_prefix: str = DEFAULT_IMAGE_URL_PREFIX,
                       model_version: str = "edgeseg") -> list[Path]:
    """Write ``tasks.json`` and ``label_config.xml``; returns the files written."""
    tasks = [{"data": {"image": image_url_prefix + image.image, "frame": image.name},
              "predictions": [{"model_version": model_version,
                               "result": prediction_result(image.labels, class_names,
                                                           ignore_index)}]}
             for image in images]
    return [atomic_write_text(out / TASKS_FILE, dump_json(tasks)),
            atomic_write_text(out / CONFIG_FILE, label_config(class_names, colours))]


def _layer(region: Any, where: str) -> tuple[Layer | None, tuple[int, int] | None]:
    if not isinstance(region, dict) or not isinstance(region.get("value"), dict):
        raise InputError(f"{where}: expected a region object with a value, got {region!r:.80}")
    kind, value = region.get("type"), region["value"]
    if kind not in ("polygonlabels", "rectanglelabels"):
        if kind == "brushlabels":
            raise InputError(f"{where}: expected polygon or rectangle regions, got brush labels "
                             "(redraw them as polygons, or export the project as COCO)")
        return None, None  # choices, text areas, …: no pixels
    try:
        w, h = int(region["original_width"]), int(region["original_height"])
        names = value[kind]
        if kind == "polygonlabels":
            percent = np.array(value["points"], np.float64).reshape(-1, 2)
        else:
            x, y = float(value["x"]), float(value["y"])
            x1, y1 = x + float(value["width"]), y + float(value["height"])
            percent = np.array([[x, y], [x1, y], [x1, y1], [x, y1]])
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(f"{where}: expected a {kind} region with original_width, "
                         f"original_height and points, got {type(err).__name__}: {err}") from None
    if not (isinstance(names, list) and len(names) == 1 and isinstance(names[0], str)):
        raise InputError(f"{where}: expected one label per region, got {names!r}")
    if not len(percent) or not np.isfinite(percent).all():
        raise InputError(f"{where}: expected finite points, got none or NaN")
    points = percent * [w / 100.0, h / 100.0] - _PIXEL_ORIGIN
    if kind == "rectanglelabels":
        # The pixels whose centres are inside the rectangle.
        lo, hi = np.ceil(points.min(0) - 1e-9), np.floor(points.max(0) + 1e-9)
        points = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    return Layer(names[0], Shape(names[0], points)), (h, w)


def read_label_studio(path: Path) -> list[LabelledImage]:
    """The tasks of a Label Studio JSON export (a list of tasks), or of ``tasks.json`` in a
    folder (pre-labels only: every task unlabelled)."""
    path = path / TASKS_FILE if path.is_dir() else path
    tasks = read_json(path)
    if not isinstance(tasks, list):
        raise InputError(f"{path}: expected a Label Studio JSON export (a list of tasks), got "
                         f"{type(tasks).__name__}")
    found = []
    for t, task in enumerate(tasks):
        where = f"{path}: task {t}"
        if not isinstance(task, dict) or not isinstance(task.get("data"), dict):
            raise InputError(f"{where}: expected a task object with data, got {task!r:.80}")
        data = task["data"]
        name = data.get("frame") or _UPLOAD_PREFIX.sub("", Path(frame_name(str(data.get("image",
                                                                                   "")))).name)
        done = [a for a in task.get("annotations") or []
                if isinstance(a, dict) and not a.get("was_cancelled")]
        layers, size = [], None
        if done:
            for r, region in enumerate(done[-1].get("result") or []):
                layer, region_size = _layer(region, f"{where} ({name}): result[{r}]")
                if layer is not None:
                    if size is not None and region_size != size:
                        raise InputError(f"{where} ({name}): expected one image size in every "
                                         f"region, got {size} and {region_size}")
                    layers.append(layer)
                    size = region_size
        found.append(LabelledImage(str(name), str(path), size, tuple(layers)))
    return found
