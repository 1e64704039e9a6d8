"""Read a dataset folder (see ``edgeseg.data.format``) as ``Frame``s, validated up front.

``validate_dataset`` checks every frame before anything trains on it and reports problems
per file — missing files, unreadable or wrong-type images (RGB must be 8-bit colour, depth
16-bit single-channel, labels 8-bit single-channel), RGB/depth/label/intrinsics sizes that
differ, label values outside the class list — instead of a crash mid-training. It also
counts each frame's class pixels (used by balancing and cut-and-paste donor choice).
Image headers are read from the PNG's IHDR chunk; only labels are decoded in full.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from edgeseg.data.format import DatasetInfo, FrameRecord, read_dataset_info, resolve_intrinsics
from edgeseg.errors import InputError
from edgeseg.frame import Frame
from edgeseg.geometry.camera import depth_to_points
from edgeseg.geometry.plane import GroundPlane
from edgeseg.io.depth_png import read_depth_png
from edgeseg.io.frames import read_rgb
from edgeseg.reports.progress import progress as progress_bar

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# PNG colour types: 0 gray, 2 RGB, 3 palette, 4 gray+alpha, 6 RGBA.
_PNG_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}


@dataclass(frozen=True)
class ImageHeader:
    """Size and sample layout of an image file."""

    width: int
    height: int
    bit_depth: int
    channels: int
    palette: bool = False


def read_image_header(path: Path) -> ImageHeader:
    """Width, height, bit depth and channels: from the IHDR chunk for PNGs, else by decoding."""
    with open(path, "rb") as f:
        head = f.read(26)
    if head[:8] == _PNG_SIGNATURE and head[12:16] == b"IHDR":
        width, height = struct.unpack(">II", head[16:24])
        bit_depth, colour_type = head[24], head[25]
        return ImageHeader(width, height, bit_depth, _PNG_CHANNELS.get(colour_type, 0),
                           palette=colour_type == 3)
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputError(f"{path}: expected a readable image, got an unreadable file")
    return ImageHeader(image.shape[1], image.shape[0], image.dtype.itemsize * 8,
                       1 if image.ndim == 2 else image.shape[2])


@dataclass(frozen=True)
class FileProblem:
    """One thing wrong with one file of one frame."""

    frame: str
    path: str
    message: str

    def __str__(self) -> str:
        return f"{self.frame}: {self.path}: {self.message}"


@dataclass(frozen=True)
class ValidationReport:
    """Result of ``validate_dataset``: problems per file, class pixels per good frame."""

    root: Path
    frames_checked: int
    problems: tuple[FileProblem, ...]
    class_pixels: dict[str, np.ndarray]

    @property
    def ok(self) -> bool:
        """True when no problem was found."""
        return not self.problems

    def summary(self, max_lines: int = 30) -> str:
        """A multi-line report: one line per problem (up to ``max_lines``)."""
        bad = len({p.frame for p in self.problems})
        lines = [f"{self.root}: {len(self.problems)} problem(s) in {bad} of "
                 f"{self.frames_checked} frame(s):"]
        lines += [f"  {p}" for p in self.problems[:max_lines]]
        if len(self.problems) > max_lines:
            lines.append(f"  … and {len(self.problems) - max_lines} more")
        return "\n".join(lines)

    def raise_if_problems(self) -> None:
        """``InputError`` with the summary when anything is wrong."""
        if self.problems:
            raise InputError("expected a consistent dataset, got:\n" + self.summary())


def _check_frame(info: DatasetInfo, record: FrameRecord
                 ) -> tuple[list[FileProblem], np.ndarray | None]:
    problems: list[FileProblem] = []

    def problem(path: str, message: str) -> None:
        problems.append(FileProblem(record.name, path, message))

    headers: dict[str, ImageHeader] = {}
    for role, rel, bits, channels in (("rgb", record.rgb, 8, (3, 4)),
                                      ("depth", record.depth, 16, (1,)),
                                      ("label", record.label, 8, (1,))):
        path = info.root / rel
        if not path.is_file():
            problem(rel, "missing")
            continue
        try:
            header = read_image_header(path)
        except (InputError, OSError) as err:
            problem(rel, f"unreadable ({err})")
            continue
        if header.palette and role == "label":
            problem(rel, "expected an 8-bit single-channel label PNG of class indices, got a "
                         "palette PNG (convert it to indices)")
        elif header.bit_depth != bits or header.channels not in channels:
            want = f"{bits}-bit {'colour' if role == 'rgb' else 'single-channel'}"
            problem(rel, f"expected a {want} {role} image, got {header.bit_depth}-bit with "
                         f"{header.channels} channel(s)")
        headers[role] = header
    sizes = {role: (h.width, h.height) for role, h in headers.items()}
    if len(set(sizes.values())) > 1:
        text = ", ".join(f"{role} {w}x{h}" for role, (w, h) in sizes.items())
        problem(record.name, f"expected RGB, depth and label of one size, got {text}")
    intrinsics = record.intrinsics or info.intrinsics
    if intrinsics is None:
        problem("dataset.yaml", "expected intrinsics (dataset or frame), got none")
    elif "depth" in sizes:
        try:
            resolve_intrinsics(intrinsics, *sizes["depth"], where="intrinsics")
        except InputError as err:
            problem(record.depth, str(err))
    counts = None
    if "label" in headers and not any(p.path == record.label for p in problems):
        labels = cv2.imread(str(info.root / record.label), cv2.IMREAD_UNCHANGED)
        if labels is None or labels.ndim != 2 or labels.dtype != np.uint8:
            problem(record.label, "expected a decodable 8-bit single-channel label PNG")
        else:
            all_counts = np.bincount(labels.reshape(-1), minlength=256)
            bad = [v for v in np.flatnonzero(all_counts)
                   if v >= info.num_classes and v != info.ignore_index]
            if bad:
                problem(record.label, f"expected label values 0..{info.num_classes - 1} or "
                                      f"{info.ignore_index} ({', '.join(info.class_names)}), got "
                                      f"{[int(v) for v in bad]}")
            counts = all_counts[: info.num_classes].astype(np.int64)
    if record.ground_plane is not None:
        try:
            GroundPlane.from_coefficients(record.ground_plane)
        except InputError as err:
            problem("dataset.yaml", f"ground_plane: {err}")
    return problems, counts


def validate_dataset(root: str | Path | DatasetInfo, split: str | None = None,
                     progress: bool = False) -> ValidationReport:
    """Check every frame of ``split`` (None = all); see the module docstring."""
    info = root if isinstance(root, DatasetInfo) else read_dataset_info(root)
    records = info.frames_in(split)
    problems: list[FileProblem] = []
    names = [r.name for r in records]
    for dup in sorted({n for n in names if names.count(n) > 1}):
        problems.append(FileProblem(dup, "dataset.yaml", "frame name listed more than once"))
    pixels: dict[str, np.ndarray] = {}
    for record in progress_bar(records, enabled=progress, desc="validate", unit="frame"):
        found, counts = _check_frame(info, record)
        problems += found
        if counts is not None:
            pixels[record.name] = counts
    return ValidationReport(info.root, len(records), tuple(problems), pixels)


class DatasetReader:
    """Frames of one split of a dataset folder, as ``Frame`` (points from depth + intrinsics).

    root: the folder, or its ``DatasetInfo`` when already read (a 1,400-frame dataset.yaml
    takes a second to parse; training opens three readers on one folder).
    validate: run ``validate_dataset`` first and raise ``InputError`` listing every bad file.
    depth_scale_m: override the folder's ``depth_scale_m``.
    """

    def __init__(self, root: str | Path | DatasetInfo, *, split: str | None = None,
                 validate: bool = True, depth_scale_m: float | None = None) -> None:
        self.info = root if isinstance(root, DatasetInfo) else read_dataset_info(root)
        self.split = split
        self.records = self.info.frames_in(split)
        self.depth_scale_m = depth_scale_m or self.info.depth_scale_m
        self.report: ValidationReport | None = None
        if validate:
            self.report = validate_dataset(self.info, split)
            self.report.raise_if_problems()

    def __len__(self) -> int:
        return len(self.records)

    def class_pixels(self) -> np.ndarray:
        """Class pixel counts per frame, int64 (F, C): from dataset.yaml or the validation."""
        rows = []
        for record in self.records:
            if record.class_pixels is not None and len(record.class_pixels) == self.info.num_classes:
                rows.append(np.asarray(record.class_pixels, np.int64))
            elif self.report is not None and record.name in self.report.class_pixels:
                rows.append(self.report.class_pixels[record.name])
            else:
                labels = cv2.imread(str(self.info.root / record.label), cv2.IMREAD_UNCHANGED)
                counts = np.bincount(labels.reshape(-1), minlength=256)[: self.info.num_classes]
                rows.append(counts.astype(np.int64))
        return np.stack(rows)

    def __getitem__(self, index: int) -> Frame:
        if not -len(self) <= index < len(self):
            raise IndexError(f"frame index {index} out of range for {len(self)} frames")
        record = self.records[index]
        root = self.info.root
        depth = read_depth_png(root / record.depth, self.depth_scale_m)
        h, w = depth.shape
        intrinsics_data = record.intrinsics or self.info.intrinsics
        if intrinsics_data is None:
            raise InputError(f"{record.name}: expected intrinsics in dataset.yaml, got none")
        intrinsics = resolve_intrinsics(intrinsics_data, w, h, where=f"{record.name}: intrinsics")
        labels = cv2.imread(str(root / record.label), cv2.IMREAD_UNCHANGED)
        if labels is None or labels.ndim != 2 or labels.dtype != np.uint8:
            raise InputError(f"{record.label}: expected an 8-bit single-channel label PNG")
        plane = None if record.ground_plane is None else GroundPlane.from_coefficients(
            record.ground_plane)
        return Frame(points=depth_to_points(depth, intrinsics), rgb=read_rgb(root / record.rgb),
                     labels=labels, intrinsics=intrinsics, ground_plane=plane,
                     timestamp_s=record.timestamp_s, name=record.name)
