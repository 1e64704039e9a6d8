"""What the annotation formats exchange: images to pre-label out, labelled layers back in."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from edgeseg.annotate.regions import Shape
from edgeseg.config.loader import read_utf8
from edgeseg.errors import InputError

FORMATS = ("cvat", "coco", "labelme", "label-studio")


@dataclass(frozen=True)
class PrelabelImage:
    """One frame to write: ``name`` (the dataset frame), ``image`` (its colour image's path
    relative to the export folder, "/" separated) and ``labels`` uint8 (H, W) class indices
    (``ignore_index`` = unlabelled)."""

    name: str
    image: str
    labels: np.ndarray


@dataclass(frozen=True)
class Layer:
    """One painted layer of an imported image: a class name (or ``UNLABELLED``) and either
    a polygon (``shape``) or a bool (H, W) ``mask``."""

    label: str
    shape: Shape | None = None
    mask: np.ndarray | None = None


@dataclass(frozen=True)
class LabelledImage:
    """One image of an export: the frame ``name``, the file it was read from, its size
    (H, W) when the file states one, and its layers in painting order (none = unlabelled)."""

    name: str
    source: str
    size: tuple[int, int] | None
    layers: tuple[Layer, ...]


def frame_name(file_name: str) -> str:
    """The frame an image file belongs to: its stem (``images/000003.png`` → ``000003``)."""
    return Path(str(file_name).replace("\\", "/").split("?")[-1].split("=")[-1]).stem


def read_json(path: Path) -> Any:
    """A JSON file, or an ``InputError`` naming it."""
    if not path.is_file():
        raise InputError(f"{path}: expected an annotation file, got none")
    try:
        return json.loads(read_utf8(path, InputError))
    except json.JSONDecodeError as err:
        raise InputError(f"{path}: expected valid JSON, got {err.msg} at line {err.lineno} "
                         f"column {err.colno}") from None


def dump_json(data: Any) -> str:
    """Deterministic JSON text (two-space indent, key order kept, trailing newline)."""
    return json.dumps(data, indent=2, ensure_ascii=False) + "\n"


def hex_colour(rgb: tuple[int, int, int]) -> str:
    """``(255, 160, 0)`` → ``"#ffa000"``."""
    return "#" + "".join(f"{int(c):02x}" for c in rgb)


def rounded(value: float) -> float:
    """Coordinates to 1/1000 px in files (exact for the half-pixel grid, short text)."""
    return round(float(value), 3)
