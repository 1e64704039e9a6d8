"""Regenerate the pictures in docs/real-data.md: ``python docs/make_real_data_images.py``.

Draws one frame of a CVAT pre-label file (the model's regions as the annotator receives
them: class colours and the editable polygon outlines) and the same frame of the dataset
``edgeseg import-labels`` wrote from the corrected file, enlarged ``--zoom`` times (nearest)
so that single pixels stay visible.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from edgeseg.annotate.cvat import read_cvat
from edgeseg.annotate.importer import paint_image
from edgeseg.annotate.regions import UNLABELLED
from edgeseg.atomic import atomic_write_png
from edgeseg.data.format import read_dataset_info
from edgeseg.io.frames import read_rgb
from edgeseg.reports.visualize import IGNORE_COLOUR_RGB


def _overlay(rgb: np.ndarray, labels: np.ndarray, colours, ignore: int, alpha: float = 0.5):
    lut = np.array([*colours, *[IGNORE_COLOUR_RGB] * (256 - len(colours))], np.float32)
    lut[ignore] = IGNORE_COLOUR_RGB
    return (rgb * (1 - alpha) + lut[labels] * alpha).astype(np.uint8)


def draw(image_rgb: np.ndarray, labels: np.ndarray, polygons, colours, ignore: int,
         zoom: int) -> np.ndarray:
    """The overlay of ``labels`` on ``image_rgb`` at ``zoom``x, with ``polygons`` (float
    (N, 2) pixel centres) outlined in white."""
    big = cv2.resize(_overlay(image_rgb, labels, colours, ignore), None, fx=zoom, fy=zoom,
                     interpolation=cv2.INTER_NEAREST)
    for points in polygons:
        vertices = np.round((points + 0.5) * zoom).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(big, [vertices], True, (255, 255, 255), 1, cv2.LINE_AA)
    return big


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--prelabel-xml", type=Path, default=Path("/tmp/i24-doc/prelabel.xml"),
                        help="the CVAT file edgeseg prelabel wrote (before correction)")
    parser.add_argument("--dataset", type=Path, default=Path("/tmp/i24-doc/real"),
                        help="the dataset edgeseg import-labels wrote")
    parser.add_argument("--frame", default="000000")
    parser.add_argument("--zoom", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "images")
    args = parser.parse_args()

    info = read_dataset_info(args.dataset)
    record = next(r for r in info.frames if r.name == args.frame)
    rgb = read_rgb(info.root / record.rgb)
    value_of = {n: i for i, n in enumerate(info.class_names)}
    value_of[UNLABELLED] = info.ignore_index
    pre = next(i for i in read_cvat(args.prelabel_xml) if i.name == args.frame)
    labels = paint_image(pre, rgb.shape[:2], value_of, info.ignore_index)
    polygons = [layer.shape.points for layer in pre.layers if layer.shape is not None]
    atomic_write_png(args.out / "real_data_prelabel.png",
                     draw(rgb, labels, polygons, info.class_colours, info.ignore_index, args.zoom))
    corrected = cv2.imread(str(info.root / record.label), cv2.IMREAD_UNCHANGED)
    contours = []
    for value in np.unique(corrected):
        found, _ = cv2.findContours((corrected == value).astype(np.uint8), cv2.RETR_CCOMP,
                                    cv2.CHAIN_APPROX_SIMPLE)
        contours += [c.reshape(-1, 2).astype(np.float64) for c in found]
    atomic_write_png(args.out / "real_data_corrected.png",
                     draw(rgb, corrected, contours, info.class_colours, info.ignore_index,
                          args.zoom))


if __name__ == "__main__":
    main()
