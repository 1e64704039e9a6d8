"""The annotation formats by name: ``write_annotations`` / ``read_annotations``."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from edgeseg.annotate.annotations import FORMATS, LabelledImage, PrelabelImage
from edgeseg.annotate.coco import read_coco, write_coco
from edgeseg.annotate.cvat import read_cvat, write_cvat
from edgeseg.annotate.label_studio import read_label_studio, write_label_studio
from edgeseg.annotate.labelme import read_labelme, write_labelme
from edgeseg.errors import InputError


def check_format(name: str) -> str:
    """``name`` when it is one of ``FORMATS``, else an ``InputError`` naming ``--format``."""
    if name not in FORMATS:
        raise InputError(f"--format: expected one of {', '.join(FORMATS)}, got {name!r}")
    return name


def write_annotations(fmt: str, out: Path, images: Sequence[PrelabelImage],
                      class_names: Sequence[str], colours: Sequence[tuple[int, int, int]],
                      ignore_index: int, *, image_url_prefix: str | None = None) -> list[Path]:
    """Write ``images``' labels in format ``fmt`` into the folder ``out``; the files written.
    image_url_prefix: Label Studio only (see ``edgeseg.annotate.label_studio``)."""
    check_format(fmt)
    if fmt == "cvat":
        return write_cvat(out, images, class_names, colours, ignore_index)
    if fmt == "coco":
        return write_coco(out, images, class_names, colours, ignore_index)
    if fmt == "labelme":
        return write_labelme(out, images, class_names, colours, ignore_index)
    if image_url_prefix is None:
        return write_label_studio(out, images, class_names, colours, ignore_index)
    return write_label_studio(out, images, class_names, colours, ignore_index,
                              image_url_prefix=image_url_prefix)


def read_annotations(fmt: str, path: Path) -> list[LabelledImage]:
    """The images of an export in format ``fmt`` (a file, or the folder ``prelabel`` wrote)."""
    check_format(fmt)
    if not path.exists():
        raise InputError(f"{path}: expected an annotation export (file or folder), got none")
    if fmt == "cvat":
        return read_cvat(path)
    if fmt == "coco":
        return read_coco(path)
    if fmt == "labelme":
        return read_labelme(path)
    return read_label_studio(path)
