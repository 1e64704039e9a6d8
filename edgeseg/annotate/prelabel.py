"""``edgeseg prelabel``: a model's labels of a dataset folder's frames as editable annotations.

Output folder::

    OUT/images/<name>.png   the frames' colour images (what the annotation tool shows)
    OUT/masks/<name>.png    the model's labels, uint8 class indices (255 = unlabelled)
    OUT/<format files>      annotations.xml (cvat), annotations.json (coco), images/<name>.json
                            (labelme), tasks.json + label_config.xml (label-studio)
    OUT/prelabel.yaml       the frames folder, model, format, classes, and per frame the
                            uncertainty and the ground plane the model used

``edgeseg import-labels OUT --format …`` finds the frames again through ``prelabel.yaml``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from edgeseg.annotate.annotations import PrelabelImage
from edgeseg.annotate.formats import check_format, write_annotations
from edgeseg.annotate.uncertainty import open_segmenter, uncertainty
from edgeseg.atomic import atomic_write_bytes, atomic_write_png, atomic_write_text
from edgeseg.data.format import read_dataset_info
from edgeseg.data.reader import DatasetReader
from edgeseg.errors import InputError
from edgeseg.reports.progress import progress as progress_bar

MANIFEST = "prelabel.yaml"
IMAGES_DIR, MASKS_DIR = "images", "masks"


@dataclass(frozen=True)
class PrelabelSummary:
    """Frames pre-labelled, the files written, seconds taken."""

    frames: int
    files: tuple[Path, ...]
    seconds: float


def check_frame_files(frames: Path, split: str | None) -> None:
    """Every frame's colour and depth image exists: else an ``InputError`` naming the first
    missing file (before any work)."""
    info = read_dataset_info(frames)
    for record in info.frames_in(split):
        for role, rel in (("colour", record.rgb), ("depth", record.depth)):
            if not (info.root / rel).is_file():
                raise InputError(f"{info.root / rel}: expected the {role} image of frame "
                                 f"{record.name}, got no such file")


def prelabel_frames(frames: Path, model: Path, fmt: str, out: Path, *, split: str | None = None,
                    threads: int | None = None, image_url_prefix: str | None = None,
                    ground_profile: str | None = None, progress: bool = False) -> PrelabelSummary:
    """Segment every frame of ``frames`` (a dataset folder; ``split`` None = all) with the
    ONNX ``model`` and write the results to ``out`` (an existing, writable folder) in
    format ``fmt``. The model's classes are mapped by name to the frames' classes; pixels of
    a class the frames do not have are left unlabelled."""
    check_format(fmt)
    check_frame_files(frames, split)
    segmenter = open_segmenter(model, threads, ground_profile)
    reader = DatasetReader(frames, split=split, validate=False)
    info = reader.info
    # The model's classes by name onto the frames' (a robot's own class list may differ):
    # what the model knows but the frames do not is left unlabelled for the annotator.
    to_frames = np.full(256, info.ignore_index, np.uint8)
    for index, name in enumerate(segmenter.class_names):
        if name in info.class_names:
            to_frames[index] = info.class_names.index(name)
    if not any(name in info.class_names for name in segmenter.class_names):
        raise InputError(f"--model: expected a model sharing class names with the frames "
                         f"{list(info.class_names)}, got {list(segmenter.class_names)}")
    start = time.perf_counter()
    images: list[PrelabelImage] = []
    entries = []
    written: list[Path] = []
    for index in progress_bar(range(len(reader)), enabled=progress, desc="prelabel", unit="frame"):
        record = reader.records[index]
        result = segmenter(reader[index])
        assert result.probabilities is not None
        labels = to_frames[result.labels]
        image_rel = f"{IMAGES_DIR}/{record.name}{Path(record.rgb).suffix.lower()}"
        mask_rel = f"{MASKS_DIR}/{record.name}.png"
        written.append(atomic_write_bytes(out / image_rel, (info.root / record.rgb).read_bytes()))
        written.append(atomic_write_png(out / mask_rel, labels))
        images.append(PrelabelImage(record.name, image_rel, labels))
        score = uncertainty(result.probabilities)
        entries.append({"name": record.name, "image": image_rel, "mask": mask_rel,
                        "mean_entropy": round(score.mean_entropy, 6),
                        "mean_margin": round(score.mean_margin, 6),
                        # The plane the labels were made with: import-labels records it for
                        # frames without one, so training and eval see the same heights.
                        "ground_plane": [float(v) for v in result.plane.coefficients],
                        "class_pixels": np.bincount(labels.reshape(-1),
                                                    minlength=info.num_classes)[
                                                        : info.num_classes].tolist()})
    written += write_annotations(fmt, out, images, info.class_names, info.class_colours,
                                 info.ignore_index, image_url_prefix=image_url_prefix)
    manifest = {"format": fmt, "frames": str(Path(frames).resolve()), "split": split,
                "model": str(model), "classes": list(info.class_names),
                "ignore_index": info.ignore_index, "images": entries}
    written.append(atomic_write_text(out / MANIFEST, yaml.safe_dump(manifest, sort_keys=False)))
    return PrelabelSummary(len(images), tuple(written), time.perf_counter() - start)


def read_manifest(export: Path) -> tuple[Path | None, dict[str, list[float]]]:
    """The frames folder a ``prelabel`` output names in its ``prelabel.yaml`` and the ground
    plane of each frame (None and {} without one)."""
    folder = export if export.is_dir() else export.parent
    path = folder / MANIFEST
    if not path.is_file():
        return None, {}
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise InputError(f"{path}: expected the YAML prelabel wrote, got {err}") from None
    if not isinstance(data, dict) or not isinstance(data.get("frames"), str):
        raise InputError(f"{path}: expected frames: <folder>, got {data!r:.80}")
    planes = {str(e["name"]): e["ground_plane"] for e in data.get("images") or []
              if isinstance(e, dict) and "name" in e and e.get("ground_plane") is not None}
    return Path(data["frames"]), planes
