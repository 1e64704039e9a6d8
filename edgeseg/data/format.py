"""The dataset folder format: ``rgb/``, ``depth/``, ``label/`` PNGs and ``dataset.yaml``.

Layout (``edgeseg synth`` writes it; any folder in this shape can be read)::

    DIR/dataset.yaml     classes, colours, intrinsics, depth scale, splits, frames
    DIR/rgb/<name>.png   8-bit RGB (JPEG also accepted when reading)
    DIR/depth/<name>.png 16-bit, raw x depth_scale_m = metres along the optical axis, 0 = none
    DIR/label/<name>.png 8-bit class index per pixel, 255 = ignore

``dataset.yaml`` keys (only ``classes`` is required; everything else has a default):

- ``format: edgeseg-rgbd``, ``format_version: 1``
- ``classes``: a list of names, or ``{names: [...], ignore_index: 255, colours: [[r,g,b],...]}``
- ``depth_scale_m`` (default 0.001), ``intrinsics: {fx, fy, cx, cy[, width, height]}``
- ``frames``: a list of ``{name, rgb, depth, label, split, ground_plane: [a,b,c,d] | null,
  timestamp_s: float | null, intrinsics: {...} | null, class_pixels: [n0, n1, ...],
  sequence: str | null}`` (``sequence``: the recording a frame came from, which splits keep
  together; ``edgeseg.data.splits``); when
  missing, frames are the stems found in ``rgb/`` (matched to ``depth/`` and ``label/``).
- ``splits``: ``{train: [names], val: [...], test: [...]}`` (overrides per-frame ``split``)
- written by the generator only: ``generator`` (name, version, seed, …), ``scene`` (the
  resolved scene YAML), ``class_pixels`` / ``class_frequencies`` per split.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from edgeseg.atomic import atomic_write_text
from edgeseg.config.loader import read_utf8
from edgeseg.errors import EdgesegError, InputError
from edgeseg.geometry.camera import Intrinsics

# The class palette lives with the other pictures (the runtime colours its results with it).
from edgeseg.reports.visualize import CLASS_COLOURS_RGB, IGNORE_COLOUR_RGB, default_colours  # noqa: F401

FORMAT_NAME = "edgeseg-rgbd"
FORMAT_VERSION = 1
DATASET_FILE = "dataset.yaml"
RGB_DIR, DEPTH_DIR, LABEL_DIR = "rgb", "depth", "label"
RGB_SUFFIXES = (".png", ".jpg", ".jpeg")

@dataclass(frozen=True)
class FrameRecord:
    """One frame's entry: file paths relative to the dataset root and per-frame metadata."""

    name: str
    rgb: str
    depth: str
    label: str
    split: str | None = None
    ground_plane: tuple[float, float, float, float] | None = None
    timestamp_s: float | None = None
    intrinsics: dict[str, float] | None = None
    class_pixels: tuple[int, ...] | None = None
    sequence: str | None = None


@dataclass(frozen=True)
class DatasetInfo:
    """What ``dataset.yaml`` says about a folder (paths resolved against ``root``)."""

    root: Path
    class_names: tuple[str, ...]
    class_colours: tuple[tuple[int, int, int], ...]
    ignore_index: int
    depth_scale_m: float
    intrinsics: dict[str, float] | None
    frames: tuple[FrameRecord, ...]
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def num_classes(self) -> int:
        """Number of classes."""
        return len(self.class_names)

    def split_names(self) -> list[str]:
        """Names of the splits present, in first-seen order."""
        seen: dict[str, None] = {}
        for f in self.frames:
            if f.split is not None:
                seen.setdefault(f.split, None)
        return list(seen)

    def frames_in(self, split: str | None) -> tuple[FrameRecord, ...]:
        """Frames of ``split`` (None or ``"all"`` = every frame, for folders without splits
        such as ``edgeseg extract``'s); an unknown split is an ``InputError``."""
        if split is None or (split == "all" and "all" not in self.split_names()):
            return self.frames
        chosen = tuple(f for f in self.frames if f.split == split)
        if not chosen:
            raise InputError(f"{self.root}: expected frames in split {split!r}, got none "
                             f"(splits: {self.split_names() or 'none'})")
        return chosen


def _intrinsics_from(data: Any, where: str) -> dict[str, float] | None:
    if data is None:
        return None
    keys = ("fx", "fy", "cx", "cy")
    if not isinstance(data, dict) or any(k not in data for k in keys):
        raise InputError(f"{where}: expected a mapping {{fx, fy, cx, cy[, width, height]}}, got "
                         f"{data!r}")
    return {k: float(v) for k, v in data.items()}


def resolve_intrinsics(data: dict[str, float], width: int, height: int, where: str) -> Intrinsics:
    """Intrinsics for an image of ``width`` x ``height``; a stated size must match it."""
    stated = (data.get("width"), data.get("height"))
    if stated != (None, None) and (int(stated[0]), int(stated[1])) != (width, height):
        raise InputError(f"{where}: expected intrinsics for the image size {width}x{height}, got "
                         f"{int(stated[0])}x{int(stated[1])}")
    return Intrinsics(data["fx"], data["fy"], data["cx"], data["cy"], width, height)


def load_dataset_yaml(text: str) -> Any:
    """``yaml.safe_load`` of a dataset.yaml through libyaml's C parser where PyYAML was built
    with it (the same safe subset; a 1,400-frame file parses in about 0.3 s instead of 3.2 s,
    and a training run reads it three times), else the Python parser."""
    return yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))


def read_dataset_info(root: str | Path) -> DatasetInfo:
    """Parse ``root/dataset.yaml`` (any supported form) into a ``DatasetInfo``.

    Frames without a ``frames:`` list are discovered from ``rgb/``; their depth and label
    files are expected under the same stem (checked by the validator, not here).
    """
    try:
        return _read_dataset_info(Path(root))
    except EdgesegError:
        raise
    except (TypeError, ValueError, AttributeError, KeyError) as err:
        # A value of the wrong kind somewhere in the YAML (a list for a number, text for an
        # index, ...): the file is at fault, not the program.
        raise InputError(f"{Path(root) / DATASET_FILE}: expected the {FORMAT_NAME} format, got "
                         f"{type(err).__name__}: {err}") from None


def _read_dataset_info(root: Path) -> DatasetInfo:
    root = Path(root)
    path = root / DATASET_FILE
    if not path.is_file():
        raise InputError(f"{root}: expected a dataset folder with {DATASET_FILE}, got none")
    text = read_utf8(path, InputError)
    try:
        data = load_dataset_yaml(text) or {}
    except yaml.YAMLError as err:
        raise InputError(f"{path}: not valid YAML ({err})") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: expected a mapping, got {type(data).__name__}")
    classes = data.get("classes")
    if isinstance(classes, list):
        classes = {"names": classes}
    if not isinstance(classes, dict) or not isinstance(classes.get("names"), list) \
            or len(classes["names"]) < 2:
        raise InputError(f"{path}: classes: expected a list of at least 2 class names, got "
                         f"{classes!r}")
    names = tuple(str(n) for n in classes["names"])
    ignore = int(classes.get("ignore_index", 255))
    colours = classes.get("colours") or default_colours(names)
    if len(colours) != len(names):
        raise InputError(f"{path}: classes.colours: expected {len(names)} colours, got "
                         f"{len(colours)}")
    scale = float(data.get("depth_scale_m", 0.001))
    if not scale > 0:
        raise InputError(f"{path}: depth_scale_m: expected a positive number, got {scale}")
    intrinsics = _intrinsics_from(data.get("intrinsics"), f"{path}: intrinsics")
    split_of: dict[str, str] = {}
    for split, members in (data.get("splits") or {}).items():
        for member in members or []:
            split_of[str(member)] = str(split)
    frames = []
    if data.get("frames") is not None:
        for i, entry in enumerate(data["frames"]):
            if not isinstance(entry, dict) or "name" not in entry:
                raise InputError(f"{path}: frames[{i}]: expected a mapping with a name, got "
                                 f"{entry!r}")
            name = str(entry["name"])
            plane = entry.get("ground_plane")
            pixels = entry.get("class_pixels")
            frames.append(FrameRecord(
                name=name, rgb=str(entry.get("rgb", f"{RGB_DIR}/{name}.png")),
                depth=str(entry.get("depth", f"{DEPTH_DIR}/{name}.png")),
                label=str(entry.get("label", f"{LABEL_DIR}/{name}.png")),
                split=split_of.get(name, entry.get("split")),
                ground_plane=None if plane is None else tuple(float(v) for v in plane),
                timestamp_s=None if entry.get("timestamp_s") is None else float(entry["timestamp_s"]),
                intrinsics=_intrinsics_from(entry.get("intrinsics"), f"{path}: frames[{i}]"),
                class_pixels=None if pixels is None else tuple(int(v) for v in pixels),
                sequence=None if entry.get("sequence") is None else str(entry["sequence"])))
    else:
        rgb_dir = root / RGB_DIR
        stems = sorted({p.stem for p in rgb_dir.iterdir() if p.suffix.lower() in RGB_SUFFIXES}) \
            if rgb_dir.is_dir() else []
        for stem in stems:
            rgb = next(f"{RGB_DIR}/{stem}{s}" for s in RGB_SUFFIXES
                       if (rgb_dir / f"{stem}{s}").is_file())
            frames.append(FrameRecord(name=stem, rgb=rgb, depth=f"{DEPTH_DIR}/{stem}.png",
                                      label=f"{LABEL_DIR}/{stem}.png", split=split_of.get(stem)))
    if not frames:
        raise InputError(f"{root}: expected at least one frame (a frames: list in {DATASET_FILE} "
                         f"or images in {RGB_DIR}/), got none")
    extra = {k: v for k, v in data.items()
             if k not in ("classes", "depth_scale_m", "intrinsics", "frames", "splits")}
    return DatasetInfo(root=root, class_names=names,
                       class_colours=tuple(tuple(int(c) for c in col) for col in colours),
                       ignore_index=ignore, depth_scale_m=scale, intrinsics=intrinsics,
                       frames=tuple(frames), extra=extra)


def write_dataset_yaml(root: str | Path, data: dict[str, Any]) -> Path:
    """Write ``dataset.yaml`` atomically, keys in the given order (deterministic text)."""
    text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)
    return atomic_write_text(Path(root) / DATASET_FILE, text)
