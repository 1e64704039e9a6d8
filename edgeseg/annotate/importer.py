"""``edgeseg import-labels``: a corrected annotation export → a dataset folder to train on.

Each image of the export is matched by name to a frame of the frames folder it was made
from (``prelabel.yaml`` names it, or ``frames``), its layers are painted in order (class
names mapped by name to the frames' classes, ``unlabelled`` = ignore), and the frame's
colour and depth images, intrinsics, timestamp, ground plane (else the one the pre-labels
were made with, from ``prelabel.yaml``) and sequence are carried over.
Images without any label are listed and skipped. Everything is read and checked before the
first file is written — an unknown class name, an image of no frame, a missing file, a
corrupt file or a mask of the wrong size is one ``InputError`` naming the file, and nothing
is written; ``dataset.yaml`` is written last, so a folder without it is no dataset.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edgeseg.annotate.annotations import LabelledImage, Layer
from edgeseg.annotate.formats import read_annotations
from edgeseg.annotate.prelabel import read_manifest
from edgeseg.annotate.regions import UNLABELLED, paint_shape
from edgeseg.atomic import atomic_write_bytes
from edgeseg.data.format import (
    DEPTH_DIR,
    FORMAT_NAME,
    FORMAT_VERSION,
    LABEL_DIR,
    RGB_DIR,
    DatasetInfo,
    FrameRecord,
    read_dataset_info,
    write_dataset_yaml,
)
from edgeseg.data.reader import read_image_header
from edgeseg.data.splits import assign_sequence_splits
from edgeseg.errors import InputError

DEFAULT_SEQUENCE = "frames"  # the sequence of frames whose folder names none


@dataclass(frozen=True)
class ImportSummary:
    """Frames written (dataset order), frames skipped for want of a label, frames per split."""

    imported: tuple[str, ...]
    unlabelled: tuple[str, ...]
    split_counts: dict[str, int]
    out: Path


def _frame_size(info: DatasetInfo, record: FrameRecord) -> tuple[int, int]:
    for role, rel in (("colour", record.rgb), ("depth", record.depth)):
        if not (info.root / rel).is_file():
            raise InputError(f"{info.root / rel}: expected the {role} image of frame "
                             f"{record.name}, got no such file")
    try:
        header = read_image_header(info.root / record.rgb)
    except OSError as err:
        raise InputError(f"{info.root / record.rgb}: expected a readable image, got "
                         f"{err.strerror or err}") from None
    return header.height, header.width


def paint_image(image: LabelledImage, size: tuple[int, int], value_of: Mapping[str, int],
                ignore_index: int) -> np.ndarray:
    """uint8 (H, W) labels of one imported image: its layers painted in order over
    ``ignore_index``; a mask of another size is an ``InputError`` naming the file."""
    canvas = np.full(size, ignore_index, np.uint8)
    for layer in image.layers:
        value = value_of[layer.label]
        if layer.mask is not None:
            if layer.mask.shape != size:
                raise InputError(f"{image.source}: image {image.name}: expected masks of the frame's "
                                 f"size {size[1]}x{size[0]}, got {layer.mask.shape[1]}x"
                                 f"{layer.mask.shape[0]}")
            canvas[layer.mask] = value
        elif layer.shape is not None:
            paint_shape(canvas, layer.shape.points, value)
    return canvas


def _renamed(layer: Layer, rename: Mapping[str, str]) -> Layer:
    label = rename.get(layer.label, layer.label)
    shape = None if layer.shape is None else replace(layer.shape, label=label)
    return replace(layer, label=label, shape=shape)


def _check_names(images: list[LabelledImage], class_names: tuple[str, ...]) -> None:
    known = set(class_names) | {UNLABELLED}
    for image in images:
        unknown = sorted({layer.label for layer in image.layers} - known)
        if unknown:
            hint = [n for n in class_names if n.lower() in {u.lower() for u in unknown}]
            raise InputError(
                f"{image.source}: expected class names from {list(class_names)} (or "
                f"{UNLABELLED!r}), got {unknown} (image {image.name})"
                + (f"; names differ in case from {hint}" if hint else "")
                + "; map them with --rename THEIRS=OURS")


@dataclass(frozen=True)
class ImportPlan:
    """A checked import, ready to write: the frames folder, the encoded label PNG of each
    labelled frame, the frames without a label, what ``dataset.yaml`` records, and the
    ground planes the pre-labels were made with (for frames that have none)."""

    info: DatasetInfo
    encoded: dict[str, bytes]
    unlabelled: tuple[str, ...]
    export: Path
    fmt: str
    splits: tuple[tuple[str, float], ...]
    seed: int
    planes: dict[str, list[float]]


def import_labels(export: Path, fmt: str, out: Path, *, frames: Path | None = None,
                  splits: tuple[tuple[str, float], ...] = (("train", 0.8), ("val", 0.1),
                                                            ("test", 0.1)),
                  seed: int = 0, rename: Mapping[str, str] | None = None) -> ImportSummary:
    """``write_import(plan_import(…), out)``: the export ``export`` (format ``fmt``) as a
    dataset folder ``out`` (existing and empty: the caller checks it)."""
    return write_import(plan_import(export, fmt, frames=frames, splits=splits, seed=seed,
                                    rename=rename), out)


def plan_import(export: Path, fmt: str, *, frames: Path | None = None,
                splits: tuple[tuple[str, float], ...] = (("train", 0.8), ("val", 0.1),
                                                          ("test", 0.1)),
                seed: int = 0, rename: Mapping[str, str] | None = None) -> ImportPlan:
    """Read and check everything an import needs, writing nothing; see the module docstring."""
    named, planes = read_manifest(export)
    frames = frames if frames is not None else named
    if frames is None:
        raise InputError(f"--frames: expected the frames folder {export} was made from (its "
                         "prelabel.yaml names it when it is a prelabel folder), got none")
    info = read_dataset_info(frames)
    by_name = {r.name: r for r in info.frames}
    images = read_annotations(fmt, export)
    if rename:
        images = [replace(i, layers=tuple(_renamed(layer, rename) for layer in i.layers))
                  for i in images]
    seen: dict[str, str] = {}
    for image in images:
        if image.name not in by_name:
            raise InputError(f"{image.source}: expected images of the frames in {info.root}, got "
                             f"{image.name!r}, which is none of them")
        if image.name in seen:
            raise InputError(f"{image.source}: expected each frame once, got {image.name!r} twice")
        seen[image.name] = image.source
    _check_names(images, info.class_names)
    value_of = {n: i for i, n in enumerate(info.class_names)}
    value_of[UNLABELLED] = info.ignore_index
    encoded: dict[str, bytes] = {}
    unlabelled = []
    for image in images:
        record = by_name[image.name]
        size = _frame_size(info, record)
        if image.size is not None and image.size != size:
            raise InputError(f"{image.source}: image {image.name}: expected the frame's size "
                             f"{size[1]}x{size[0]}, got {image.size[1]}x{image.size[0]}")
        if not image.layers:
            unlabelled.append(image.name)
            continue
        ok, png = cv2.imencode(".png", paint_image(image, size, value_of, info.ignore_index))
        assert ok
        encoded[image.name] = png.tobytes()
    if not encoded:
        hint = ("; tasks.json holds the pre-labels as predictions: import the project's JSON "
                "export" if fmt == "label-studio" else "")
        raise InputError(f"{export}: expected at least one labelled image, got none "
                         f"({len(unlabelled)} without labels{hint})")
    return ImportPlan(info, encoded, tuple(unlabelled), export, fmt, splits, seed, planes)


def write_import(plan: ImportPlan, out: Path) -> ImportSummary:
    """Write a checked import into the folder ``out``; ``dataset.yaml`` last."""
    info, encoded, splits, seed = plan.info, plan.encoded, plan.splits, plan.seed
    chosen = [r for r in info.frames if r.name in encoded]  # the frames' own (time) order
    split_of = assign_sequence_splits([r.sequence or DEFAULT_SEQUENCE for r in chosen], splits, seed)
    entries: list[dict[str, Any]] = []
    for record, split in zip(chosen, split_of):
        rgb = f"{RGB_DIR}/{record.name}{Path(record.rgb).suffix.lower()}"
        depth = f"{DEPTH_DIR}/{record.name}.png"
        label = f"{LABEL_DIR}/{record.name}.png"
        atomic_write_bytes(out / rgb, (info.root / record.rgb).read_bytes())
        atomic_write_bytes(out / depth, (info.root / record.depth).read_bytes())
        atomic_write_bytes(out / label, encoded[record.name])
        entries.append({"name": record.name, "rgb": rgb, "depth": depth, "label": label,
                        "split": split, "sequence": record.sequence or DEFAULT_SEQUENCE,
                        "ground_plane": plan.planes.get(record.name) if record.ground_plane is None
                        else list(record.ground_plane),
                        "timestamp_s": record.timestamp_s,
                        "intrinsics": record.intrinsics or info.intrinsics})
    data = {"format": FORMAT_NAME, "format_version": FORMAT_VERSION,
            "source": {"annotations": str(plan.export), "annotation_format": plan.fmt,
                       "frames": str(info.root), "unlabelled": list(plan.unlabelled),
                       "splits": [[n, f] for n, f in splits], "seed": seed},
            "classes": {"names": list(info.class_names), "ignore_index": info.ignore_index,
                        "colours": [list(c) for c in info.class_colours]},
            "depth_scale_m": info.depth_scale_m, "frames": entries}
    if info.intrinsics is not None:
        data["intrinsics"] = info.intrinsics
    write_dataset_yaml(out, data)
    counts: dict[str, int] = {}
    for split in split_of:
        counts[split] = counts.get(split, 0) + 1
    return ImportSummary(tuple(r.name for r in chosen), plan.unlabelled, counts, out)
